"""The robot interface of deployment: one state sample in, one motor command out.

Every backend (:mod:`atros_wbc.deploy.sim` MuJoCo, :mod:`atros_wbc.deploy.unitree` DDS to a
Go2W or to the sim-to-sim bridge) implements :class:`RobotInterface`. Arrays here are in **model
joint order** (:mod:`atros_wbc.robot.constants`); a backend that talks to hardware reorders them
with :func:`~atros_wbc.robot.constants.to_hardware_order` / ``from_hardware_order``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.robot.constants import NUM_JOINTS, per_joint

DAMPING_KD: np.ndarray = per_joint(hip=2.0, thigh=2.0, calf=2.0, wheel=1.0)
"""Damping mode [N m s/rad]: kp = 0, targets 0, feed-forward 0 and this kd. The legs fold slowly
to the ground (about 0.1 m/s) instead of dropping; the wheels brake."""
LYING_JOINT_POS: np.ndarray = per_joint(hip=0.0, thigh=1.25, calf=-2.65, wheel=0.0)
"""Joint positions [rad] of the robot lying on its belly, legs folded: the power-on pose (the
``sim`` backend starts there) and the pose the loop's controlled ending lies down to."""


def damping_command() -> MotorCommand:
    """The command that leaves the motors damped (the safe state of every watchdog)."""
    return MotorCommand(kd=DAMPING_KD.copy())


@dataclass
class LowState:
    """One state sample of the robot (model joint order, SI units).

    ``stamp`` is the robot's own clock (simulation time, or the SDK's millisecond tick / 1000;
    0 from a sender that does not set the tick, such as Unitree's simulator). ``received`` is
    the host's clock (``time.perf_counter`` [s], the clock of
    :class:`~atros_wbc.deploy.loop.WallClock`) when the sample arrived, set by the DDS backend
    (``None`` in-process, where ``stamp`` is the loop's clock): the loop's stale-state watchdog
    measures a state's age with it where it is set, else by whether ``stamp`` advances. The
    ground-truth fields exist in simulation only (``None`` on hardware) and are used for
    logging, never by a controller.
    """

    stamp: float  # s, robot clock
    quat: np.ndarray  # (4,) w, x, y, z, base to world
    gyro: np.ndarray  # (3,) rad/s, base frame
    accel: np.ndarray  # (3,) m/s^2, base frame (specific force)
    q: np.ndarray  # (16,) rad
    dq: np.ndarray  # (16,) rad/s
    tau_est: np.ndarray  # (16,) N m, the drivers' torque estimate
    battery_voltage: float | None = None  # V
    battery_current: float | None = None  # A, positive when discharging
    base_pos: np.ndarray | None = None  # (3,) m, world (ground truth, simulation)
    base_lin_vel: np.ndarray | None = None  # (3,) m/s, world (ground truth, simulation)
    wheel_contact: np.ndarray | None = None  # (4,) bool (ground truth, simulation)
    received: float | None = None  # s, host clock (time.perf_counter) at arrival (DDS only)

    def robot_state(self) -> RobotState:
        """The controller's view (:class:`~atros_wbc.control.RobotState`)."""
        return RobotState(
            time=self.stamp,
            quat=self.quat,
            gyro=self.gyro,
            accel=self.accel,
            q=self.q,
            dq=self.dq,
            tau=self.tau_est,
            base_pos=self.base_pos,
            base_lin_vel=self.base_lin_vel,
        )

    def is_finite(self) -> bool:
        """All proprioceptive fields finite (what the controller reads)."""
        fields = (self.quat, self.gyro, self.accel, self.q, self.dq, self.tau_est)
        return bool(np.isfinite(self.stamp)) and all(np.all(np.isfinite(a)) for a in fields)

    def __post_init__(self) -> None:
        for name in ("q", "dq", "tau_est"):
            if np.shape(getattr(self, name)) != (NUM_JOINTS,):
                raise ValueError(
                    f"LowState.{name}: expected {NUM_JOINTS} joints, got shape "
                    f"{np.shape(getattr(self, name))}"
                )


class RobotInterface(Protocol):
    """A robot (simulated or real) seen by the deployment loop."""

    def read(self) -> LowState | None:
        """The newest state sample (``None`` before the first one arrives)."""
        ...

    def write(self, command: MotorCommand) -> None:
        """Send one motor command; the drivers apply its motor law until the next one."""
        ...

    def close(self) -> None:
        """Release the link (the motors keep the last command: send damping first)."""
        ...
