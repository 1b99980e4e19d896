"""Single-robot MuJoCo runs recorded at every physics step: open-loop control scripts and
closed-loop :class:`~atros_wbc.control.Controller` runs (motor law applied at the physics rate).

Used by the demo, the model's physical tests and the controllers' tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from atros_wbc.control import Controller, RobotState
from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.constants import BASE_BODY_NAME, NUM_JOINTS, STAND_KD, STAND_KP, WHEEL_IDS
from atros_wbc.robot.model import standing_qpos
from atros_wbc.sim.scene import flat_scene


@dataclass(frozen=True)
class Trace:
    """Per-step record, ``T`` physics steps. World frame unless stated; model joint order."""

    time: np.ndarray  # (T,) s
    base_pos: np.ndarray  # (T, 3) m
    base_quat: np.ndarray  # (T, 4) w, x, y, z
    base_lin_vel: np.ndarray  # (T, 3) m/s, world frame
    q: np.ndarray  # (T, 16) rad
    dq: np.ndarray  # (T, 16) rad/s
    tau: np.ndarray  # (T, 16) N m, actuator torque actually applied
    ctrl: np.ndarray  # (T, 16) actuator input


def simulate_open_loop(
    model: mujoco.MjModel,
    ctrl_at: Callable[[float], np.ndarray],
    duration: float,
    qpos0: np.ndarray | None = None,
    wrench_at: Callable[[float], np.ndarray] | None = None,
    data: mujoco.MjData | None = None,
) -> Trace:
    """Step ``model`` for ``duration`` s from ``qpos0`` (default: standing pose), applying
    ``ctrl_at(t)`` (actuator inputs) and ``wrench_at(t)`` (world-frame force and torque (6,) on
    the base, N and N m) before each step, and record the state after each step. Pass ``data``
    to continue from its state instead of ``qpos0``."""
    if data is None:
        data = mujoco.MjData(model)
        data.qpos[:] = standing_qpos(model) if qpos0 is None else qpos0
        mujoco.mj_forward(model, data)
    base = model.body(BASE_BODY_NAME).id
    steps = round(duration / model.opt.timestep)
    rec = {
        "time": np.empty(steps),
        "base_pos": np.empty((steps, 3)),
        "base_quat": np.empty((steps, 4)),
        "base_lin_vel": np.empty((steps, 3)),
        "q": np.empty((steps, NUM_JOINTS)),
        "dq": np.empty((steps, NUM_JOINTS)),
        "tau": np.empty((steps, NUM_JOINTS)),
        "ctrl": np.empty((steps, NUM_JOINTS)),
    }
    for k in range(steps):
        data.ctrl[:] = ctrl_at(data.time)
        if wrench_at is not None:
            data.xfrc_applied[base] = wrench_at(data.time)
        mujoco.mj_step(model, data)
        rec["time"][k] = data.time
        rec["base_pos"][k] = data.qpos[0:3]
        rec["base_quat"][k] = data.qpos[3:7]
        rec["base_lin_vel"][k] = data.qvel[0:3]
        rec["q"][k] = data.qpos[7:]
        rec["dq"][k] = data.qvel[6:]
        rec["tau"][k] = data.actuator_force
        rec["ctrl"][k] = data.ctrl
    return Trace(**rec)


def stand_then_roll(
    stand_s: float = 2.0, roll_s: float = 4.0, wheel_speed: float | np.ndarray = 5.0
) -> Trace:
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


def robot_state(model: mujoco.MjModel, data: mujoco.MjData) -> RobotState:
    """The :class:`RobotState` of a robot-first MuJoCo model (ground truth base pose/velocity).

    The gyro is the base angular velocity ``qvel[3:6]`` (the IMU site is aligned with the base,
    and MuJoCo's sensors are evaluated before integration, so they lag the state by one physics
    step); the accelerometer is the sensor's (one step behind).
    """
    return RobotState(
        time=data.time,
        quat=data.qpos[3:7].copy(),
        gyro=data.qvel[3:6].copy(),
        accel=data.sensor("imu_acc").data.copy(),
        q=data.qpos[7:].copy(),
        dq=data.qvel[6:].copy(),
        tau=data.actuator_force.copy(),
        base_pos=data.qpos[0:3].copy(),
        base_lin_vel=data.qvel[0:3].copy(),
    )


def run_controller(
    controller: Controller,
    model: mujoco.MjModel,
    command_at: Callable[[float], np.ndarray],
    duration: float,
    qpos0: np.ndarray | None = None,
    wrench_at: Callable[[float], np.ndarray] | None = None,
) -> Trace:
    """Run ``controller`` on ``model`` (actuators in ``"torque"`` mode) for ``duration`` s.

    ``controller.act`` is called every ``controller.control_dt`` with ``command_at(t)``; between
    calls the motor law of its last :class:`MotorCommand` is applied at every physics step, as
    the motor drivers do. ``trace.ctrl`` holds the applied torques.
    """
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model) if qpos0 is None else qpos0
    mujoco.mj_forward(model, data)
    controller.reset(robot_state(model, data))
    every = max(1, round(controller.control_dt / model.opt.timestep))
    state = {"step": 0, "cmd": None}

    def ctrl_at(t: float) -> np.ndarray:
        if state["step"] % every == 0:
            state["cmd"] = controller.act(robot_state(model, data), command_at(t))
        state["step"] += 1
        return state["cmd"].torque(data.qpos[7:], data.qvel[6:])

    return simulate_open_loop(model, ctrl_at, duration, wrench_at=wrench_at, data=data)
