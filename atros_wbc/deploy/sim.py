"""The ``sim`` backend: the MuJoCo Go2W behind the robot interface, run as the motors run.

Unlike the training simulator (200 Hz physics, the motor law inside MuJoCo's actuators), this
backend steps the physics at 1 kHz (``physics_dt``) and evaluates the motor law of the latest
:class:`~atros_wbc.control.MotorCommand` at every physics step, in torque mode, as the motor
drivers do (:func:`~atros_wbc.robot.actuation.motor_torque`). The controller sees the state
through sensor noise and a latency. Agreement with the training simulator under these
differences is the sim-to-sim check (``tests/deploy``, ``docs/deploy.md``).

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
from atros_wbc.deploy.interface import LowState, damping_command
from atros_wbc.evaluation import ScenarioWorld
from atros_wbc.robot.constants import (
    FLOATING_BASE_NV,
    LEG_IDS,
    LOWLEVEL_DT,
    NUM_JOINTS,
    WHEEL_BODY_NAMES,
    per_joint,
)
from atros_wbc.robot.model import load_mujoco_model
from atros_wbc.sim.scenarios import SCENARIO_NAMES, make_scenario

START_POSES: tuple[str, ...] = ("standing", "lying")
LYING_JOINT_POS: np.ndarray = per_joint(hip=0.0, thigh=1.25, calf=-2.65, wheel=0.0)
"""Joint positions [rad] of the robot lying on its belly, legs folded (the power-on pose)."""


@dataclass(frozen=True)
class SimRobotConfig:
    """The simulated robot. Noise is Gaussian (standard deviations, in the sensor's unit)."""

    scenario: str = "flat"  # an evaluation scenario (atros_wbc.sim.scenarios) as the world
    physics_dt: float = 0.001  # s: 1 kHz, the motor law at every step
    start: str = "lying"  # "lying" (power-on pose) or "standing" (default pose)
    latency_s: float = 0.002  # s: state-to-command delay (DDS hop and driver cycle)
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
        if not 0.0 < self.physics_dt <= LOWLEVEL_DT:
            raise ValueError(
                f"physics_dt must be in (0, 0.002] s (500 Hz or more), got {self.physics_dt}"
            )
        if self.latency_s < 0.0:
            raise ValueError(f"latency_s must be >= 0, got {self.latency_s}")


class SimRobot:
    """A simulated Go2W implementing :class:`~atros_wbc.deploy.interface.RobotInterface`.

    ``read()`` returns the (noisy) state sampled ``latency_s`` ago; ``write()`` replaces the
    command the motor law applies from the next physics step on; ``step(duration)`` advances
    the physics. ``applied_torque`` is the torque of the last physics step (model order).
    """

    def __init__(self, config: SimRobotConfig | None = None) -> None:
        self.config = cfg = config or SimRobotConfig()
        self.world = ScenarioWorld(make_scenario(cfg.scenario, seed=cfg.seed))
        self.model = self.world.model
        self.model.opt.timestep = cfg.physics_dt
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(cfg.seed)
        self.mass = self.world.mass
        self._imu_acc = self.model.sensor("imu_acc").adr[0]
        self.command: MotorCommand = damping_command()
        self.applied_torque = np.zeros(NUM_JOINTS)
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
        cfg, m, d = self.config, self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.world.initial_qpos(self.rng)
        if cfg.start == "lying":
            d.qpos[7 + LEG_IDS] = LYING_JOINT_POS[LEG_IDS]
            mujoco.mj_kinematics(m, d)
            lowest = min(d.geom(name).xpos[2] - m.geom(name).size[0] for name in WHEEL_BODY_NAMES)
            ground = self.world.scenario.terrain.height_at(*d.qpos[0:2])
            d.qpos[2] += ground - lowest + 0.002
        mujoco.mj_forward(m, d)
        self.command = damping_command()
        self.steps = 0
        self._samples.clear()
        record = self._record()
        for _ in range(self._samples.maxlen or 1):
            self._samples.append(record)

    def step(self, duration: float) -> None:
        """Advance the physics by ``duration`` s (rounded to whole physics steps)."""
        m, d, cmd = self.model, self.data, self.command
        for _ in range(max(0, round(duration / self.config.physics_dt))):
            tau = cmd.torque(d.qpos[7:], d.qvel[FLOATING_BASE_NV:])
            d.ctrl[:] = tau
            mujoco.mj_step(m, d)
            self.applied_torque = tau
            self.steps += 1
            self._samples.append(self._record())

    # --- internals ----------------------------------------------------------------------------
    def _record(self) -> tuple[np.ndarray, ...]:
        """The raw state after a physics step (noise and the LowState are made on read)."""
        d = self.data
        return (d.qpos.copy(), d.qvel.copy(), d.sensordata.copy(), self.applied_torque, d.time)

    def _sample(self, record: tuple[np.ndarray, ...]) -> LowState:
        cfg = self.config
        qpos, qvel, sensors, tau, stamp = record
        quat = qpos[3:7].copy()
        gyro = qvel[3:6].copy()
        accel = sensors[self._imu_acc : self._imu_acc + 3].copy()
        q, dq, tau = qpos[7:].copy(), qvel[FLOATING_BASE_NV:].copy(), np.array(tau)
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
            base_pos=qpos[0:3].copy(),
            base_lin_vel=qvel[0:3].copy(),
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
