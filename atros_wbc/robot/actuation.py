"""The action mapping and the motor law, each written once.

Motor law (what a Unitree motor driver computes, per joint)::

    tau = clip(kp * (q_des - q) + kd * (dq_des - dq) + tau_ff, tau_lo(dq), tau_hi(dq))

Torque-speed envelope (:func:`torque_limits`, the DC-equivalent motor ``V = R I + k_t N dq``
with the current limit of :data:`~atros_wbc.robot.constants.TORQUE_LIMIT`)::

    tau_hi(dq) = clip(tau_V * (1 - dq / dq_0), -tau_max, tau_max)
    tau_lo(dq) = clip(-tau_V * (1 + dq / dq_0), -tau_max, tau_max)

``tau_V = k_t N V / R`` is the voltage-limited stall torque and ``dq_0 = V / (k_t N)`` the no-load
speed (:data:`~atros_wbc.robot.constants.VELOCITY_LIMIT`): flat at ``tau_max`` up to the knee
speed, then falling to zero motoring torque at ``dq_0``; braking (torque against the motion) is
current-limited only.

Action mapping (policy output ``a`` in model order, shape ``(..., 16)``)::

    legs:   q_des  = DEFAULT_JOINT_POS + ACTION_SCALE * a     [rad]
    wheels: dq_des = ACTION_SCALE * a                         [rad/s]

In MuJoCo the same law runs inside the actuators (:func:`configure_actuators`): in ``"pd"`` mode
each actuator takes one target per joint, the position target for a leg joint and the velocity
target for a wheel (:func:`action_to_ctrl`); in ``"torque"`` mode ``ctrl`` is the joint torque.
Both modes saturate at the joint's torque limit through the actuator ``forcerange``.
"""

from __future__ import annotations

from typing import Literal

import mujoco
import numpy as np

from atros_wbc.arrays import constant, is_tensor, namespace
from atros_wbc.robot.constants import (
    ACTION_SCALE,
    DEFAULT_JOINT_POS,
    JOINT_TORQUE_CONSTANT,
    MOTOR_VOLTAGE,
    POLICY_KD,
    POLICY_KP,
    TORQUE_LIMIT,
    VOLTAGE_STALL_TORQUE,
    WHEEL_MASK,
)

NO_LOAD_SPEED: np.ndarray = MOTOR_VOLTAGE / JOINT_TORQUE_CONSTANT
"""``(16,)`` joint speed [rad/s] at which the drive voltage leaves no motoring torque (equal to
:data:`~atros_wbc.robot.constants.VELOCITY_LIMIT` to its printed digits)."""

ActuationMode = Literal["pd", "torque"]
ACTUATION_MODES: tuple[str, ...] = ("pd", "torque")


def motor_law(
    q: np.ndarray,
    dq: np.ndarray,
    q_des: np.ndarray,
    dq_des: np.ndarray,
    kp: np.ndarray | float,
    kd: np.ndarray | float,
    tau_ff: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Joint torque [N m] the motor law asks for, before saturation:
    ``kp (q_des - q) + kd (dq_des - dq) + tau_ff``.

    All arguments broadcast against each other (typically ``(..., 16)`` in model order);
    positions in rad, velocities in rad/s, gains in N m/rad and N m s/rad.
    """
    return kp * (q_des - q) + kd * (dq_des - dq) + tau_ff


def torque_limits(
    dq: np.ndarray, tau_limit: np.ndarray | float = TORQUE_LIMIT
) -> tuple[np.ndarray, np.ndarray]:
    """The torque-speed envelope ``(tau_lo, tau_hi)`` [N m] at joint speeds ``dq (..., 16)``
    [rad/s], model order (module docstring): current-limited at ``tau_limit`` [N m], voltage-
    limited near the no-load speed. ``tau_lo <= tau_hi`` everywhere; NumPy arrays, or torch
    tensors on their device."""
    xp = namespace(dq)
    stall, speed = constant(VOLTAGE_STALL_TORQUE, dq), constant(NO_LOAD_SPEED, dq)
    if is_tensor(dq) and not is_tensor(tau_limit):
        tau_limit = constant(np.broadcast_to(tau_limit, NO_LOAD_SPEED.shape).copy(), dq)
    x = dq / speed
    # clipped to +-tau_limit by maximum/minimum (clip's values; cheaper per controller tick)
    neg = -tau_limit
    hi = xp.minimum(xp.maximum(stall * (1.0 - x), neg), tau_limit)
    lo = xp.minimum(xp.maximum(-stall * (1.0 + x), neg), tau_limit)
    return lo, hi


def motor_torque(
    q: np.ndarray,
    dq: np.ndarray,
    q_des: np.ndarray,
    dq_des: np.ndarray,
    kp: np.ndarray | float,
    kd: np.ndarray | float,
    tau_ff: np.ndarray | float = 0.0,
    tau_limit: np.ndarray | float = TORQUE_LIMIT,
) -> np.ndarray:
    """Joint torque [N m] from the motor law (:func:`motor_law`), saturated by the torque-speed
    envelope at ``dq`` (:func:`torque_limits` with current limit ``tau_limit``): what the
    drivers apply. Arguments as :func:`motor_law`'s."""
    tau = motor_law(q, dq, q_des, dq_des, kp, kd, tau_ff)
    lo, hi = torque_limits(dq, tau_limit)
    return np.clip(tau, lo, hi)


def action_to_targets(action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map a policy action ``(..., 16)`` to motor-law targets ``(q_des, dq_des)``.

    Leg joints get a position target relative to the default pose and a zero velocity target;
    wheels get a velocity target and a position target of zero (their kp is zero).
    """
    if is_tensor(action):  # the Warp backend's step path, on the device
        xp, wheels = namespace(action), constant(WHEEL_MASK, action)
        scaled = constant(ACTION_SCALE, action) * action
        q_des = xp.where(wheels, 0.0, constant(DEFAULT_JOINT_POS, action) + scaled)
        return q_des, xp.where(wheels, scaled, 0.0)
    action = np.asarray(action, dtype=float)
    scaled = ACTION_SCALE * action
    q_des = np.where(WHEEL_MASK, 0.0, DEFAULT_JOINT_POS + scaled)
    dq_des = np.where(WHEEL_MASK, scaled, 0.0)
    return q_des, dq_des


def action_to_ctrl(action: np.ndarray) -> np.ndarray:
    """MuJoCo ``ctrl`` ``(..., 16)`` for a model in ``"pd"`` mode: leg position, wheel velocity
    (NumPy arrays, or torch tensors on their device)."""
    q_des, dq_des = action_to_targets(action)
    return namespace(q_des).where(constant(WHEEL_MASK, q_des), dq_des, q_des)


def configure_actuators(
    model: mujoco.MjModel,
    mode: ActuationMode,
    kp: np.ndarray = POLICY_KP,
    kd: np.ndarray = POLICY_KD,
) -> None:
    """Set the 16 actuators of ``model`` (in place) to ``"pd"`` or ``"torque"`` mode.

    ``"pd"``: leg actuators compute ``kp (ctrl - q) - kd dq`` (``ctrl`` = position target, rad);
    wheel actuators compute ``kd (ctrl - dq)`` (``ctrl`` = velocity target, rad/s), which needs
    ``kp = 0`` on the wheels. ``"torque"``: ``ctrl`` is the torque [N m]. ``kp``, ``kd``: ``(16,)``
    in model order. The actuators must be in model order (checked by the loader).
    """
    if mode not in ACTUATION_MODES:
        raise ValueError(f"actuation mode {mode!r} is not one of {ACTUATION_MODES}")
    kp = np.broadcast_to(np.asarray(kp, dtype=float), WHEEL_MASK.shape)
    kd = np.broadcast_to(np.asarray(kd, dtype=float), WHEEL_MASK.shape)
    if np.any(kp[WHEEL_MASK] != 0.0):
        raise ValueError("wheel kp must be 0: wheel actuators track a velocity target in 'pd' mode")
    if np.any(kp < 0) or np.any(kd < 0):
        raise ValueError("kp and kd must be non-negative")

    model.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
    model.actuator_gainprm[:] = 0.0
    model.actuator_biasprm[:] = 0.0
    if mode == "torque":
        model.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_NONE
        model.actuator_gainprm[:, 0] = 1.0
        return
    model.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
    legs = ~WHEEL_MASK
    model.actuator_gainprm[legs, 0] = kp[legs]
    model.actuator_biasprm[legs, 1] = -kp[legs]
    model.actuator_biasprm[legs, 2] = -kd[legs]
    model.actuator_gainprm[WHEEL_MASK, 0] = kd[WHEEL_MASK]
    model.actuator_biasprm[WHEEL_MASK, 2] = -kd[WHEEL_MASK]
