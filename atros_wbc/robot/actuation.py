"""The action mapping and the motor law, each written once.

Motor law (what a Unitree motor driver computes, per joint)::

    tau = clip(kp * (q_des - q) + kd * (dq_des - dq) + tau_ff, -tau_limit, tau_limit)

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
    POLICY_KD,
    POLICY_KP,
    TORQUE_LIMIT,
    WHEEL_MASK,
)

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
    """Joint torque [N m] from the motor law (:func:`motor_law`), saturated at ``tau_limit``
    (what the drivers apply). Arguments as :func:`motor_law`'s."""
    tau = motor_law(q, dq, q_des, dq_des, kp, kd, tau_ff)
    return np.clip(tau, -tau_limit, tau_limit)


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
