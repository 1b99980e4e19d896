"""Robot profiles: what the deployment needs to know about the machine at the other end of DDS.

The ``go2w`` backend (:mod:`atros_wbc.deploy.backends`) talks to whatever publishes
``rt/lowstate`` and subscribes ``rt/lowcmd``: the Go2W itself, or a simulator that speaks its
topics. They differ in a few ways that matter to the deployment, and a
:class:`RobotProfile` names them in one place:

* ``go2w``: the robot. Every ``rt/lowstate`` carries the CRC32 of its contents and a
  millisecond ``tick``; the built-in motion service must be released before low-level control;
  the drivers' current limits are :data:`~atros_wbc.robot.constants.TORQUE_LIMIT` (the URDF's,
  docs/model.md); DDS domain 0; the network interface must be named.
* ``unitree-mujoco``: Unitree's own simulator (``unitreerobotics/unitree_mujoco``,
  ``simulate_python``, the ``go2w`` scene). It publishes ``rt/lowstate`` at 200 Hz (its 5 ms
  physics step) with ``crc = 0`` and ``tick = 0``, runs no motion service, and its
  ``go2w.xml`` clips the wheel motors at :data:`UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT` (15 N m, the
  actuators' ``ctrlrange``; hip and thigh 23.7, calf 45.43 as here). The profile turns the
  state CRC check and the motion-service release off and caps the commanded wheel torque at
  that 15 N m, in the loop's torque guard and in the safety filter alike, so that what the
  deployment commands is what that simulator applies. Domain 1 and interface ``lo`` are its
  ``config.py`` defaults.

Command-line flags (``experiments/deploy.py --crc``, ``--release-motion``) override a
profile's choice; :meth:`RobotProfile.with_overrides` applies them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from atros_wbc.robot.constants import TORQUE_LIMIT, WHEEL_MASK

UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT = 15.0
"""Wheel motor torque [N m] at which unitree_mujoco's ``go2w.xml`` clips (its wheel
actuators' ``ctrlrange``, shared/reference/go2w_model.md section 7). The project's physics and
policies keep the URDF's 23.7 N m (docs/model.md); this is the cap of the ``unitree-mujoco``
profile only."""

UNITREE_MUJOCO_STATE_RATE_HZ = 200.0
"""``rt/lowstate`` rate [Hz] of unitree_mujoco's ``simulate_python``: one state per 5 ms
physics step (``SIMULATE_DT``)."""


@dataclass(frozen=True)
class RobotProfile:
    """What the deployment assumes about the DDS peer (module docstring)."""

    name: str
    description: str
    check_crc: bool  # drop an rt/lowstate whose CRC is not that of its contents
    release_motion_service: bool  # release the built-in motion service before control
    torque_limit: tuple[float, ...]  # N m, model order: the current limits commanded within
    domain: int  # DDS domain id when none is given
    interface: str | None  # network interface when none is given (None: must be given)
    state_rate_hz: float  # Hz, the rt/lowstate rate the peer publishes (for messages)

    def __post_init__(self) -> None:
        limit = np.asarray(self.torque_limit, dtype=float)
        if limit.shape != TORQUE_LIMIT.shape or not np.all((limit > 0) & (limit <= TORQUE_LIMIT)):
            raise ValueError(
                f"profile {self.name!r}: torque_limit must be {TORQUE_LIMIT.size} values in "
                f"(0, TORQUE_LIMIT] N m, got {self.torque_limit}"
            )

    @property
    def tau_limit(self) -> np.ndarray:
        """:attr:`torque_limit` as a ``(16,)`` array [N m], model order."""
        return np.array(self.torque_limit, dtype=float)

    def safety_torque_limit(self, policy_limit: np.ndarray) -> np.ndarray:
        """The torque limits [N m] for a policy's safety filter: the policy's own (its
        ``policy.json``) capped by this profile's, joint by joint."""
        return np.minimum(np.asarray(policy_limit, dtype=float), self.tau_limit)

    def with_overrides(
        self, check_crc: bool | None = None, release_motion_service: bool | None = None
    ) -> RobotProfile:
        """This profile with the given choices replaced (``None``: the profile's)."""
        changes: dict[str, bool] = {}
        if check_crc is not None:
            changes["check_crc"] = check_crc
        if release_motion_service is not None:
            changes["release_motion_service"] = release_motion_service
        return replace(self, **changes)

    def summary(self) -> str:
        """One line: the profile's name and its choices."""
        capped = self.tau_limit < TORQUE_LIMIT
        limits = (
            "the motors' own"
            if not capped.any()
            else ", ".join(
                f"{kind} capped at {self.tau_limit[mask & capped].max():g} N m"
                for kind, mask in (("wheels", WHEEL_MASK), ("legs", ~WHEEL_MASK))
                if (mask & capped).any()
            )
        )
        return (
            f"robot profile {self.name}: state CRC {'checked' if self.check_crc else 'off'}, "
            f"motion service {'released' if self.release_motion_service else 'not released'}, "
            f"torque limits {limits}"
        )


def _capped_wheels(wheel_limit: float) -> tuple[float, ...]:
    limit = TORQUE_LIMIT.copy()
    limit[WHEEL_MASK] = np.minimum(limit[WHEEL_MASK], wheel_limit)
    return tuple(limit.tolist())


PROFILES: dict[str, RobotProfile] = {
    "go2w": RobotProfile(
        name="go2w",
        description="the Go2W robot (CRC and tick set, motion service to release)",
        check_crc=True,
        release_motion_service=True,
        torque_limit=tuple(TORQUE_LIMIT.tolist()),
        domain=0,
        interface=None,
        state_rate_hz=500.0,
    ),
    "unitree-mujoco": RobotProfile(
        name="unitree-mujoco",
        description="Unitree's simulator unitree_mujoco (crc 0, tick 0, no motion service, "
        "wheels clipped at 15 N m)",
        check_crc=False,
        release_motion_service=False,
        torque_limit=_capped_wheels(UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT),
        domain=1,
        interface="lo",
        state_rate_hz=UNITREE_MUJOCO_STATE_RATE_HZ,
    ),
}
"""The profiles by name (``experiments/deploy.py --robot``)."""


def get_profile(name: str) -> RobotProfile:
    """The profile ``name``; :class:`ValueError` naming the valid ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown robot profile {name!r}; valid: {', '.join(PROFILES)}") from None
