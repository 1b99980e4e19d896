"""The ``sim`` backend: the MuJoCo Go2W behind the robot interface, run as the motors run.

Unlike the training simulator (200 Hz physics, the motor law inside MuJoCo's actuators), this
backend steps the physics at 1 kHz (``physics_dt``) and evaluates the motor law of the latest
:class:`~atros_wbc.control.MotorCommand` at every physics step, in torque mode, as the motor
drivers do: the single-robot simulator's
:meth:`~atros_wbc.sim.single.SingleRobotSim.motor_step` on an evaluation scenario's world
(:class:`~atros_wbc.sim.world.ScenarioWorld`), as in evaluation. The controller sees the state
through sensor noise and a latency. Agreement with the training simulator under these
differences is the sim-to-sim check (``tests/deploy``, ``docs/deploy.md``).

A second motor law, ``motor_law="per_command"``, is what Unitree's own simulator
(``unitree_mujoco``'s ``simulate_python``) does, for the DDS bridge's conformance mode
(:mod:`atros_wbc.deploy.bridge`, ``--mode unitree-mujoco``): the law is evaluated once, when a
command is written, at the state of that moment, and its torque (clipped at
``torque_limit``, as MuJoCo clips ``ctrl`` at an actuator's ``ctrlrange``) is held over every
physics step until the next command. With ``start="dropped"`` and ``motors_off_at_start`` the
robot starts as that simulator's does: legs straight (every joint 0), the base
:data:`DROP_HEIGHT` over the ground, no torque until the first command.

Time is the simulation's: :meth:`SimRobot.step` advances it, and :class:`SimClock` lets the
deployment loop run in lockstep (deterministic, faster than real time). The sim-to-sim DDS
bridge (:mod:`atros_wbc.deploy.bridge`) steps it against the wall clock instead.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import mujoco
import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LYING_JOINT_POS, LowState, damping_command
from atros_wbc.robot.actuation import motor_law
from atros_wbc.robot.constants import LEG_IDS, LOWLEVEL_DT, NUM_JOINTS, TORQUE_LIMIT
from atros_wbc.robot.model import load_mujoco_model
from atros_wbc.robot.views import (
    base_ang_vel,
    base_lin_vel,
    base_pos,
    base_quat,
    joint_pos,
    joint_vel,
)
from atros_wbc.sim.scenarios import SCENARIO_NAMES, make_scenario
from atros_wbc.sim.single import SingleRobotSim
from atros_wbc.sim.world import ScenarioWorld

START_POSES: tuple[str, ...] = ("standing", "lying", "dropped")
"""``lying``: the power-on pose on the ground; ``standing``: the default pose on the ground;
``dropped``: unitree_mujoco's start, every joint 0 and the base :data:`DROP_HEIGHT` up."""
MOTOR_LAWS: tuple[str, ...] = ("every_step", "per_command")
"""``every_step``: the drivers' law at every physics step; ``per_command``: Unitree's
simulator's, evaluated once per written command and its torque held (module docstring)."""
DROP_HEIGHT = 0.6
"""Height [m] of the base over the ground at the ``dropped`` start (the ``base_link`` position
of unitree_mujoco's ``go2w.xml``)."""
PER_COMMAND_MAX_DT = 0.01
"""Largest physics step [s] of the ``per_command`` law (unitree_mujoco steps at 5 ms)."""
LYING_CLEARANCE = 0.002
"""Height [m] of the lowest wheel over the ground when the robot starts lying."""


@dataclass(frozen=True)
class SimRobotConfig:
    """The simulated robot. Noise is Gaussian (standard deviations, in the sensor's unit)."""

    scenario: str = "flat"  # an evaluation scenario (atros_wbc.sim.scenarios) as the world
    physics_dt: float = 0.001  # s: 1 kHz, the motor law at every step
    start: str = "lying"  # "lying" (power-on pose), "standing" (default), "dropped" (above)
    latency_s: float = 0.002  # s: state-to-command delay (DDS hop and driver cycle)
    motor_law: str = "every_step"  # or "per_command" (Unitree's simulator; module docstring)
    motors_off_at_start: bool = False  # zero torque until the first command (else damped)
    torque_limit: tuple[float, ...] | None = None  # N m, model order: per_command's clip
    # (None: TORQUE_LIMIT); the every_step law saturates at the torque-speed envelope instead
    noise: bool = True
    gyro_noise: float = 0.01  # rad/s
    accel_noise: float = 0.05  # m/s^2
    quat_noise: float = 0.002  # per component, renormalized
    joint_pos_noise: float = 0.0005  # rad (encoder)
    joint_vel_noise: float = 0.02  # rad/s
    torque_noise: float = 0.1  # N m
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIO_NAMES:
            raise ValueError(
                f"unknown scenario {self.scenario!r}; valid: {', '.join(SCENARIO_NAMES)}"
            )
        if self.start not in START_POSES:
            raise ValueError(f"unknown start pose {self.start!r}; valid: {', '.join(START_POSES)}")
        if self.motor_law not in MOTOR_LAWS:
            raise ValueError(
                f"unknown motor law {self.motor_law!r}; valid: {', '.join(MOTOR_LAWS)}"
            )
        max_dt = LOWLEVEL_DT if self.motor_law == "every_step" else PER_COMMAND_MAX_DT
        if not 0.0 < self.physics_dt <= max_dt:
            raise ValueError(
                f"physics_dt must be in (0, {max_dt:g}] s for the {self.motor_law} motor law, "
                f"got {self.physics_dt}"
            )
        if self.torque_limit is not None:
            if self.motor_law != "per_command":
                raise ValueError("torque_limit is the per_command law's clip only")
            limit = np.asarray(self.torque_limit, dtype=float)
            if limit.shape != (NUM_JOINTS,) or not np.all((limit > 0) & (limit <= TORQUE_LIMIT)):
                raise ValueError(
                    f"torque_limit must be {NUM_JOINTS} values in (0, TORQUE_LIMIT] N m, got "
                    f"{self.torque_limit}"
                )
        if self.latency_s < 0.0:
            raise ValueError(f"latency_s must be >= 0, got {self.latency_s}")


class SimRobot:
    """A simulated Go2W implementing :class:`~atros_wbc.deploy.interface.RobotInterface`.

    ``read()`` returns the (noisy) state sampled ``latency_s`` ago; ``write()`` replaces the
    command the motor law applies from the next physics step on (``per_command``: evaluates its
    law now and holds that torque); ``step(duration)`` advances the physics.
    ``applied_torque`` is the torque of the last physics step (model order).
    """

    def __init__(self, config: SimRobotConfig | None = None) -> None:
        self.config = cfg = config or SimRobotConfig()
        self.world = ScenarioWorld(make_scenario(cfg.scenario, seed=cfg.seed))
        self.model = self.world.model
        self.model.opt.timestep = cfg.physics_dt
        self.physics = SingleRobotSim(self.model, self.world.layout)
        self.data = self.physics.data
        self.rng = np.random.default_rng(cfg.seed)
        self.mass = self.world.mass
        self._imu_acc = self.model.sensor("imu_acc").adr[0]
        self.command: MotorCommand = damping_command()
        self.applied_torque = np.zeros(NUM_JOINTS)
        limit = TORQUE_LIMIT if cfg.torque_limit is None else cfg.torque_limit
        self.torque_limit = np.array(limit, dtype=float)  # N m (per_command's clip)
        self.held_torque = np.zeros(NUM_JOINTS)  # N m, per_command: the torque being held
        self.steps = 0
        delay = round(cfg.latency_s / cfg.physics_dt)
        self._samples: collections.deque[tuple[np.ndarray, ...]] = collections.deque(
            maxlen=delay + 1
        )
        self.reset()

    # --- the robot interface ----------------------------------------------------------------
    def read(self) -> LowState:
        """The state ``latency_s`` ago, with sensor noise (drawn per read)."""
        return self._sample(self._samples[0])

    def write(self, command: MotorCommand) -> None:
        self.command = MotorCommand(
            q=np.array(command.q, dtype=float),
            dq=np.array(command.dq, dtype=float),
            kp=np.array(command.kp, dtype=float),
            kd=np.array(command.kd, dtype=float),
            tau=np.array(command.tau, dtype=float),
        )
        if self.config.motor_law == "per_command":
            self.held_torque = self._per_command_torque(self.command)

    def close(self) -> None:
        pass

    # --- simulation ---------------------------------------------------------------------------
    @staticmethod
    def robot_mass() -> float:
        """The model's total mass [kg] (the cost of transport's mass on every backend)."""
        return float(mujoco.mj_getTotalmass(load_mujoco_model()))

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self) -> None:
        """Back to the start pose at t = 0, motors damped."""
        qpos = self.world.initial_qpos(self.rng)
        if self.config.start == "lying":
            joint_pos(qpos)[LEG_IDS] = LYING_JOINT_POS[LEG_IDS]
            qpos = self.world.rest_on_ground(qpos, LYING_CLEARANCE)
        elif self.config.start == "dropped":
            joint_pos(qpos)[:] = 0.0
            ground = self.world.scenario.terrain.height_at(*base_pos(qpos)[:2])
            base_pos(qpos)[2] = ground + DROP_HEIGHT
        self.physics.reset(qpos)
        off = self.config.motors_off_at_start
        self.command = MotorCommand() if off else damping_command()
        self.held_torque = np.zeros(NUM_JOINTS) if off else self._per_command_torque(self.command)
        self.steps = 0
        self._samples.clear()
        record = self._record()
        for _ in range(self._samples.maxlen or 1):
            self._samples.append(record)

    def step(self, duration: float) -> None:
        """Advance the physics by ``duration`` s (rounded to whole physics steps)."""
        physics, cmd = self.physics, self.command
        per_command = self.config.motor_law == "per_command"
        for _ in range(max(0, round(duration / self.config.physics_dt))):
            if per_command:  # torque mode: the held torque as it is
                physics.step(self.held_torque)
                self.applied_torque = self.data.actuator_force.copy()
            else:
                self.applied_torque = physics.motor_step(cmd)
            self.steps += 1
            self._samples.append(self._record())

    # --- internals ----------------------------------------------------------------------------
    def _per_command_torque(self, cmd: MotorCommand) -> np.ndarray:
        """The torque [N m] Unitree's simulator sets when ``cmd`` arrives: the law at the
        current joint state, clipped at :attr:`torque_limit` (no torque-speed envelope)."""
        d = self.data
        tau = motor_law(joint_pos(d.qpos), joint_vel(d.qvel), cmd.q, cmd.dq, cmd.kp, cmd.kd,
                        cmd.tau)  # fmt: skip
        return np.clip(tau, -self.torque_limit, self.torque_limit)

    def _record(self) -> tuple[np.ndarray, ...]:
        """The raw state after a physics step (noise and the LowState are made on read)."""
        d = self.data
        return (d.qpos.copy(), d.qvel.copy(), d.sensordata.copy(), self.applied_torque, d.time)

    def _sample(self, record: tuple[np.ndarray, ...]) -> LowState:
        cfg = self.config
        qpos, qvel, sensors, tau, stamp = record
        quat = base_quat(qpos).copy()
        gyro = base_ang_vel(qvel).copy()
        accel = sensors[self._imu_acc : self._imu_acc + 3].copy()
        q, dq, tau = joint_pos(qpos).copy(), joint_vel(qvel).copy(), np.array(tau)
        if cfg.noise:
            r = self.rng
            quat = quat + r.normal(0.0, cfg.quat_noise, 4)
            quat /= np.linalg.norm(quat)
            gyro += r.normal(0.0, cfg.gyro_noise, 3)
            accel += r.normal(0.0, cfg.accel_noise, 3)
            q += r.normal(0.0, cfg.joint_pos_noise, NUM_JOINTS)
            dq += r.normal(0.0, cfg.joint_vel_noise, NUM_JOINTS)
            tau += r.normal(0.0, cfg.torque_noise, NUM_JOINTS)
        return LowState(
            stamp=float(stamp),
            quat=quat,
            gyro=gyro,
            accel=accel,
            q=q,
            dq=dq,
            tau_est=tau,
            base_pos=base_pos(qpos).copy(),
            base_lin_vel=base_lin_vel(qvel).copy(),
            wheel_contact=self.world.layout.wheels_touching(sensors),
        )


class SimClock:
    """The deployment loop's clock in lockstep with a :class:`SimRobot`: waiting steps it."""

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot

    def now(self) -> float:
        return self.robot.time

    def sleep_until(self, t: float) -> None:
        self.robot.step(t - self.robot.time)
