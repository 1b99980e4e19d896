"""Go2W robot constants: the one place that spells joint names, orders, poses, limits and gains.

Two joint orders exist and both are defined here:

* **Model order** (MuJoCo ``qpos[7:]``/``qvel[6:]``, actuator order, Pinocchio joint order, the
  policy's joint observations and actions): legs FR, FL, RR, RL, each ``hip, thigh, calf, wheel``.
  This is the tree order of ``assets/go2w/go2w.xml``; the loader checks the file against it.
* **Hardware order** (Unitree SDK2 ``LowCmd.motor_cmd[0..15]``): legs FR, FL, RR, RL at 0-11 as
  ``hip, thigh, calf``, then the four wheels FR, FL, RR, RL at 12-15.

Units: radians, rad/s, N m, N m/rad, N m s/rad. Frames: x forward, y left, z up (base frame).
Every per-joint array below has shape ``(NUM_JOINTS,)`` in model order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------
ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets"
MODEL_PATH = ASSETS_DIR / "go2w" / "go2w.xml"
"""The robot-only MJCF, loaded by MuJoCo and by Pinocchio."""

# ---------------------------------------------------------------------------------------------
# Names and order
# ---------------------------------------------------------------------------------------------
LEGS: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Leg prefixes in model order (equal to the hardware order of the legs)."""
FRONT_LEGS: np.ndarray = np.array([leg.startswith("F") for leg in LEGS])
"""``(4,)`` bool in leg order: the front pair (FR, FL)."""
REAR_LEGS: np.ndarray = ~FRONT_LEGS
"""``(4,)`` bool in leg order: the rear pair (RR, RL)."""
LEG_JOINT_KINDS: tuple[str, ...] = ("hip", "thigh", "calf")
JOINT_KINDS: tuple[str, ...] = (*LEG_JOINT_KINDS, "wheel")

ACTUATOR_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS)
"""Actuator names in model order, e.g. ``FR_hip``; MJCF joint names add ``_joint``."""
JOINT_NAMES: tuple[str, ...] = tuple(f"{name}_joint" for name in ACTUATOR_NAMES)
WHEEL_BODY_NAMES: tuple[str, ...] = tuple(f"{leg}_wheel" for leg in LEGS)
"""Wheel bodies; each body origin is the wheel's geometric centre."""
BASE_BODY_NAME = "base"
IMU_SITE_NAME = "imu"

NUM_LEGS = len(LEGS)
NUM_JOINTS = len(JOINT_NAMES)  # 16 actuated joints
FLOATING_BASE_NQ = 7  # position (3) + quaternion (4)
FLOATING_BASE_NV = 6  # linear (3) + angular (3)

_kinds = np.array([kind for _ in LEGS for kind in JOINT_KINDS])
WHEEL_MASK: np.ndarray = _kinds == "wheel"
LEG_MASK: np.ndarray = ~WHEEL_MASK
WHEEL_IDS: np.ndarray = np.flatnonzero(WHEEL_MASK)
LEG_IDS: np.ndarray = np.flatnonzero(LEG_MASK)
HIP_IDS: np.ndarray = np.flatnonzero(_kinds == "hip")
THIGH_IDS: np.ndarray = np.flatnonzero(_kinds == "thigh")
CALF_IDS: np.ndarray = np.flatnonzero(_kinds == "calf")
_front_joint = np.repeat(FRONT_LEGS, len(JOINT_KINDS))
ACTION_GROUPS: dict[str, tuple[int, ...]] = {
    "front_legs": tuple(int(i) for i in np.flatnonzero(LEG_MASK & _front_joint)),
    "rear_legs": tuple(int(i) for i in np.flatnonzero(LEG_MASK & ~_front_joint)),
    "wheels": tuple(int(i) for i in WHEEL_IDS),
}
"""Action (joint) indices in model order by group, for per-group noise settings."""

# ---------------------------------------------------------------------------------------------
# Hardware (Unitree SDK2) motor order
# ---------------------------------------------------------------------------------------------
HARDWARE_MOTOR_NAMES: tuple[str, ...] = tuple(
    [f"{leg}_{kind}" for leg in LEGS for kind in LEG_JOINT_KINDS] + [f"{leg}_wheel" for leg in LEGS]
)
"""Motor names by SDK2 motor index 0..15."""
MODEL_FROM_HARDWARE: np.ndarray = np.array([ACTUATOR_NAMES.index(n) for n in HARDWARE_MOTOR_NAMES])
"""``x_hw = x_model[MODEL_FROM_HARDWARE]``: for each hardware index, the model index."""
HARDWARE_FROM_MODEL: np.ndarray = np.argsort(MODEL_FROM_HARDWARE)
"""``x_model = x_hw[HARDWARE_FROM_MODEL]``: for each model index, the hardware index."""


def to_hardware_order(x_model: np.ndarray) -> np.ndarray:
    """Reorder a per-joint array ``(..., 16)`` from model order to SDK2 motor order."""
    return np.asarray(x_model)[..., MODEL_FROM_HARDWARE]


def from_hardware_order(x_hw: np.ndarray) -> np.ndarray:
    """Reorder a per-joint array ``(..., 16)`` from SDK2 motor order to model order."""
    return np.asarray(x_hw)[..., HARDWARE_FROM_MODEL]


def per_joint(hip: float, thigh: float, calf: float, wheel: float) -> np.ndarray:
    """Expand per-kind values into a ``(16,)`` array in model order."""
    values = {"hip": hip, "thigh": thigh, "calf": calf, "wheel": wheel}
    return np.array([values[kind] for kind in _kinds], dtype=float)


# ---------------------------------------------------------------------------------------------
# Limits (Unitree Go2W URDF/MJCF; see docs/model.md for the choice of the calf limit)
# ---------------------------------------------------------------------------------------------
HIP_RANGE = (-1.0472, 1.0472)
FRONT_THIGH_RANGE = (-1.5708, 3.4907)
REAR_THIGH_RANGE = (-0.5236, 4.5379)
CALF_RANGE = (-2.7227, -0.83776)
JOINT_RANGE: np.ndarray = np.array(
    [
        rng
        for leg in LEGS
        for rng in (
            HIP_RANGE,
            FRONT_THIGH_RANGE if leg.startswith("F") else REAR_THIGH_RANGE,
            CALF_RANGE,
            (-np.inf, np.inf),
        )
    ]
)
"""Joint position limits ``(16, 2)`` [rad], model order; wheels are continuous (+-inf)."""
TORQUE_LIMIT: np.ndarray = per_joint(hip=23.7, thigh=23.7, calf=45.43, wheel=23.7)
"""Motor torque saturation [N m]."""
VELOCITY_LIMIT: np.ndarray = per_joint(hip=30.1, thigh=30.1, calf=15.70, wheel=30.1)
"""Motor speed limits [rad/s]: the no-load joint speed at the nominal pack voltage, where the
torque-speed envelope (:func:`atros_wbc.robot.actuation.torque_limits`) leaves no motoring
torque; the safety layers bound commanded speeds by it."""

# ---------------------------------------------------------------------------------------------
# Motors: the electrical constants behind the torque-speed envelope and the energy model
# (docs/model.md "Motors"; atros_wbc.energy.motors). No Go2W torque constant or resistance is
# published; these are the documented estimates.
# ---------------------------------------------------------------------------------------------
BUS_VOLTAGE = 29.6
"""Nominal pack voltage [V]: 8 Li-ion cells in series (8 x 3.7 V; 28 V empty, 33.6 V full)."""
GEAR_RATIO: np.ndarray = 6.33 * TORQUE_LIMIT / TORQUE_LIMIT[0]
"""Rotor-to-joint reduction [-]: the GO-M8010-6's 6.33; the calf adds the knee linkage's
45.43 / 23.7 = 1.917 (the knee/hip torque-limit ratio); the wheel hub motors take the hip's."""
MOTOR_PHASE_RESISTANCE = 0.17
"""Winding phase resistance [ohm] (an 80 mm-class outrunner of this size, estimated)."""
MOTOR_RESISTANCE = 1.5 * MOTOR_PHASE_RESISTANCE
"""Effective resistance [ohm] defined by copper loss = R I^2 with I the q-axis current under
amplitude-invariant field-oriented control (1.5 x the phase resistance)."""
MOTOR_VOLTAGE = np.sqrt(3.0) / 2.0 * BUS_VOLTAGE
"""DC-equivalent drive voltage [V]: ``V = R I + k_t omega_rotor`` holds with this bound for a
space-vector-modulated three-phase motor (phase amplitude V_bus / sqrt(3), times 1.5 for the
amplitude-invariant q-axis current)."""
MOTOR_TORQUE_CONSTANT = float(MOTOR_VOLTAGE / (VELOCITY_LIMIT[0] * GEAR_RATIO[0]))
"""Rotor torque constant k_t [N m/A], from the back-EMF at the no-load speed: the hip's
30.1 rad/s x 6.33 at the nominal pack voltage gives 0.1345 (equal for every joint: the calf's
15.70 rad/s is the same rotor speed through its larger reduction)."""
JOINT_TORQUE_CONSTANT: np.ndarray = MOTOR_TORQUE_CONSTANT * GEAR_RATIO
"""Torque per ampere at the joint ``k_t N`` [N m/A], model order."""
VOLTAGE_STALL_TORQUE: np.ndarray = JOINT_TORQUE_CONSTANT * MOTOR_VOLTAGE / MOTOR_RESISTANCE
"""Joint torque [N m] the drive voltage could push at standstill (``k_t N V / R``), far above
the current limit :data:`TORQUE_LIMIT`: the envelope is current-limited at low speed and
voltage-limited near the no-load speed."""

WHEEL_RADIUS = 0.086
"""Tyre radius [m]."""
WHEEL_WIDTH = 0.045
"""Tyre width [m]."""

# ---------------------------------------------------------------------------------------------
# Default pose, gains and action scales (robot_lab / Unitree RL defaults for the Go2W)
# ---------------------------------------------------------------------------------------------
DEFAULT_JOINT_POS: np.ndarray = per_joint(hip=0.0, thigh=0.8, calf=-1.5, wheel=0.0)
"""Default standing pose [rad]; the action mapping is relative to it."""
POLICY_KP: np.ndarray = per_joint(hip=25.0, thigh=25.0, calf=25.0, wheel=0.0)
"""Stiffness of the policy's motor law [N m/rad]: legs position-controlled, wheels kp = 0."""
POLICY_KD: np.ndarray = per_joint(hip=0.5, thigh=0.5, calf=0.5, wheel=0.5)
"""Damping of the policy's motor law [N m s/rad]; for wheels it is the velocity-loop gain."""
ACTION_SCALE: np.ndarray = per_joint(hip=0.125, thigh=0.25, calf=0.25, wheel=5.0)
"""Action to target: legs [rad per unit] (offset from the default pose), wheels [rad/s per unit]."""

CONTROL_DT = 0.02
"""Policy period [s] (50 Hz)."""
PHYSICS_DT = 0.005
"""Simulation step [s] (200 Hz); must equal the MJCF's ``<option timestep>``."""
DECIMATION = round(CONTROL_DT / PHYSICS_DT)
LOWLEVEL_DT = 0.002
"""Period [s] of the robot's low-level link (SDK2 ``rt/lowstate`` and ``rt/lowcmd``, 500 Hz)."""
GRAVITY = 9.81
"""Magnitude of gravity [m/s^2], MuJoCo's default (0, 0, -9.81)."""

STAND_KP: np.ndarray = per_joint(hip=70.0, thigh=70.0, calf=70.0, wheel=0.0)
"""Stiffness for holding a pose without a policy (stand-up, standing) [N m/rad]: the Unitree
SDK2 stand example and rl_sar's fixed-stand phase. With POLICY_KP the zero action sags
(docs/model.md)."""
STAND_KD: np.ndarray = per_joint(hip=5.0, thigh=5.0, calf=5.0, wheel=0.5)
"""Damping for standing [N m s/rad]; the wheels keep the policy's velocity loop."""
