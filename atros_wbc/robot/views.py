"""Named views of a MuJoCo state of the Go2W: base pose, base velocity, joints in model order.

Every model this package builds puts the robot's free joint first (the robot MJCF, the scenes
and worlds made from it), so ``qpos`` and ``qvel`` read::

    qpos = [base_pos (3) m, world | base_quat (4) w, x, y, z, base to world | q (16) rad]
    qvel = [base_lin_vel (3) m/s, world frame | base_ang_vel (3) rad/s, base frame | dq (16) rad/s]

with the joints in **model order** (:data:`~atros_wbc.robot.constants.ACTUATOR_NAMES`). The
accessors return numpy views (no copy; writing through them writes the state) and accept any
leading batch shape, so ``joint_pos(data.qpos)`` and ``joint_pos(qpos (N, 23))`` read alike.
"""

from __future__ import annotations

import numpy as np

from atros_wbc.robot.constants import FLOATING_BASE_NQ, FLOATING_BASE_NV, NUM_JOINTS

BASE_POS = slice(0, 3)
"""``qpos`` columns of the base position [m, world]."""
BASE_XY = slice(0, 2)
"""``qpos`` columns of the base's horizontal position [m, world]."""
BASE_QUAT = slice(3, FLOATING_BASE_NQ)
"""``qpos`` columns of the base orientation (w, x, y, z, base to world)."""
JOINT_POS = slice(FLOATING_BASE_NQ, FLOATING_BASE_NQ + NUM_JOINTS)
"""``qpos`` columns of the joint positions [rad], model order."""
BASE_LIN_VEL = slice(0, 3)
"""``qvel`` columns of the base linear velocity [m/s, world frame]."""
BASE_ANG_VEL = slice(3, FLOATING_BASE_NV)
"""``qvel`` columns of the base angular velocity [rad/s, base frame]."""
JOINT_VEL = slice(FLOATING_BASE_NV, FLOATING_BASE_NV + NUM_JOINTS)
"""``qvel`` columns of the joint velocities [rad/s], model order."""


def base_pos(qpos: np.ndarray) -> np.ndarray:
    """Base position ``(..., 3)`` [m, world] of ``qpos (..., nq)``."""
    return qpos[..., BASE_POS]


def base_xy(qpos: np.ndarray) -> np.ndarray:
    """Base horizontal position ``(..., 2)`` [m, world] of ``qpos (..., nq)``."""
    return qpos[..., BASE_XY]


def base_quat(qpos: np.ndarray) -> np.ndarray:
    """Base orientation ``(..., 4)`` (w, x, y, z, base to world) of ``qpos (..., nq)``."""
    return qpos[..., BASE_QUAT]


def joint_pos(qpos: np.ndarray) -> np.ndarray:
    """Joint positions ``(..., 16)`` [rad, model order] of ``qpos (..., nq)``."""
    return qpos[..., JOINT_POS]


def base_lin_vel(qvel: np.ndarray) -> np.ndarray:
    """Base linear velocity ``(..., 3)`` [m/s, world frame] of ``qvel (..., nv)``."""
    return qvel[..., BASE_LIN_VEL]


def base_ang_vel(qvel: np.ndarray) -> np.ndarray:
    """Base angular velocity ``(..., 3)`` [rad/s, base frame] of ``qvel (..., nv)``."""
    return qvel[..., BASE_ANG_VEL]


def joint_vel(qvel: np.ndarray) -> np.ndarray:
    """Joint velocities ``(..., 16)`` [rad/s, model order] of ``qvel (..., nv)``."""
    return qvel[..., JOINT_VEL]


def set_pose(qpos: np.ndarray, pos: np.ndarray, quat: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Write a pose into ``qpos (..., nq)`` in place: base position ``pos`` [m, world], base
    orientation ``quat`` (w, x, y, z) and joint positions ``q`` [rad, model order]; returns
    ``qpos`` (e.g. to replay a :class:`~atros_wbc.trajectory.TrajectoryLog` sample)."""
    qpos[..., BASE_POS] = pos
    qpos[..., BASE_QUAT] = quat
    qpos[..., JOINT_POS] = q
    return qpos
