"""Single-robot MuJoCo runs recorded at every physics step: open-loop control scripts and
closed-loop :class:`~atros_wbc.control.Controller` runs (motor law applied at the physics rate),
both on the single-robot simulator (:mod:`atros_wbc.sim.single`) and logged as a
:class:`~atros_wbc.trajectory.TrajectoryLog`.

Used by the demo, the model's physical tests and the controllers' tests.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from atros_wbc.control import Controller
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.constants import NUM_JOINTS, STAND_KD, STAND_KP, WHEEL_IDS
from atros_wbc.robot.model import standing_qpos
from atros_wbc.sim.scene import flat_scene
from atros_wbc.sim.single import SingleRobotSim, robot_state, run_closed_loop
from atros_wbc.trajectory import TrajectoryLog

__all__ = ["robot_state", "run_controller", "simulate_open_loop", "stand_then_roll"]

NO_COMMAND = np.zeros(3)
"""The velocity command logged by open-loop runs (none is given)."""


def _start(model: mujoco.MjModel, qpos0: np.ndarray | None) -> SingleRobotSim:
    sim = SingleRobotSim(model)
    sim.reset(standing_qpos(model) if qpos0 is None else qpos0)
    return sim


def _meta(model: mujoco.MjModel) -> dict[str, float]:
    return {"mass": float(mujoco.mj_getTotalmass(model))}


def simulate_open_loop(
    model: mujoco.MjModel,
    ctrl_at: Callable[[float], np.ndarray],
    duration: float,
    qpos0: np.ndarray | None = None,
    wrench_at: Callable[[float], np.ndarray] | None = None,
) -> TrajectoryLog:
    """Step ``model`` for ``duration`` s from ``qpos0`` (default: standing pose), applying
    ``ctrl_at(t)`` (actuator inputs) and ``wrench_at(t)`` (world-frame force and torque (6,) on
    the base, N and N m) before each step, and record the state after each step (``tau``: the
    actuator torques, the command column zero)."""
    sim = _start(model, qpos0)
    recorder = TrajectoryRecorder()
    for _ in range(round(duration / sim.dt)):
        t = sim.data.time
        sim.step(ctrl_at(t), None if wrench_at is None else wrench_at(t))
        sim.record(recorder, NO_COMMAND)
    return recorder.log(_meta(model))


def stand_then_roll(
    stand_s: float = 2.0, roll_s: float = 4.0, wheel_speed: float | np.ndarray = 5.0
) -> TrajectoryLog:
    """The Go2W on flat ground holds its default pose with standing gains for ``stand_s`` s, then
    drives its wheels at ``wheel_speed`` rad/s (one for all, or one per wheel in model leg order:
    a difference skid-steers) with the legs still held, for ``roll_s`` s."""
    model = flat_scene("pd", kp=STAND_KP, kd=STAND_KD)
    standing = action_to_ctrl(np.zeros(NUM_JOINTS))
    rolling = standing.copy()
    rolling[WHEEL_IDS] = wheel_speed

    def ctrl_at(t: float) -> np.ndarray:
        return standing if t < stand_s else rolling

    return simulate_open_loop(model, ctrl_at, stand_s + roll_s)


def run_controller(
    controller: Controller,
    model: mujoco.MjModel,
    command_at: Callable[[float], np.ndarray],
    duration: float,
    qpos0: np.ndarray | None = None,
    wrench_at: Callable[[float], np.ndarray] | None = None,
) -> TrajectoryLog:
    """Run ``controller`` on ``model`` (actuators in ``"torque"`` mode) for ``duration`` s.

    ``controller.act`` is called every ``controller.control_dt`` with ``command_at(t)``; between
    calls the motor law of its last :class:`MotorCommand` is applied at every physics step, as
    the motor drivers do (:func:`~atros_wbc.sim.single.run_closed_loop`). ``log.tau`` holds the
    applied torques, ``log.command`` the commands.
    """
    sim = _start(model, qpos0)
    recorder = TrajectoryRecorder()
    steps = round(duration / sim.dt)

    def command(sim: SingleRobotSim) -> np.ndarray:
        return command_at(sim.data.time)

    run_closed_loop(sim, controller, steps, command, recorder, wrench_at=wrench_at)
    return recorder.log(_meta(model))
