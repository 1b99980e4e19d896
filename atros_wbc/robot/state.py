"""Quaternion helpers and the one conversion between MuJoCo and Pinocchio states.

MuJoCo (free joint): ``qpos = [p (3, world), quat (w, x, y, z), q_joints (16)]``,
``qvel = [v (3, world frame), omega (3, body frame), dq_joints (16)]``.
Pinocchio (free flyer): ``q = [p (3, world), quat (x, y, z, w), q_joints (16)]``,
``v = [v (3, body frame), omega (3, body frame), dq_joints (16)]``.
Both describe the velocity of the base-body origin; only the linear part changes frame.
Generalized forces transform with the transpose: ``f_mujoco = T^T f_pinocchio`` where
``qvel -> v`` is ``v = T qvel``, i.e. the base force rotates from body to world frame.

All functions accept a leading batch shape.
"""

from __future__ import annotations

import numpy as np

from atros_wbc.arrays import constant, is_tensor, namespace
from atros_wbc.robot.views import BASE_LIN_VEL, BASE_QUAT, base_lin_vel, base_quat


def _rotate(w, x, y, z, vec: np.ndarray) -> np.ndarray:
    """``R(w, x, y, z) v`` with the components written out (np.cross costs more than the math
    on single vectors; broadcasting keeps it batched)."""
    vx, vy, vz = vec[..., 0], vec[..., 1], vec[..., 2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    rotated = (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )
    if is_tensor(w):  # the Warp backend's step path: torch tensors on the device
        return namespace(w).stack(rotated, axis=-1)
    out = np.empty((*np.broadcast_shapes(np.shape(vx), np.shape(w)), 3))
    for i, component in enumerate(rotated):
        out[..., i] = component
    return out


def _rotate_one(w: float, x: float, y: float, z: float, vec: np.ndarray) -> np.ndarray:
    """:func:`_rotate` of one float64 vector ``(3,)`` in Python floats: the same expressions
    (so the same result to the bit) without NumPy's per-scalar overhead (a controller converts
    one state every tick)."""
    vx, vy, vz = vec.tolist()
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return np.array(
        [
            vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx),
        ]
    )


def _single(q: np.ndarray, vec: np.ndarray) -> bool:
    """One float64 quaternion ``(4,)`` and vector ``(3,)`` (the :func:`_rotate_one` case)."""
    return q.shape == (4,) and vec.shape == (3,) and q.dtype == vec.dtype == np.float64


def quat_rotate(quat_wxyz: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate ``vec (..., 3)`` by the unit quaternion ``quat_wxyz (..., 4)``: ``R(q) v``."""
    q, vec = np.asarray(quat_wxyz), np.asarray(vec)
    if _single(q, vec):
        w, x, y, z = q.tolist()
        return _rotate_one(w, x, y, z, vec)
    return _rotate(q[..., 0], q[..., 1], q[..., 2], q[..., 3], vec)


def quat_to_rpy(quat_wxyz: np.ndarray) -> np.ndarray:
    """World roll, pitch, yaw ``(..., 3)`` [rad] (Z-Y-X) of unit quaternions ``(..., 4)``."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=float), -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return np.stack([roll, pitch, yaw_of(quat_wxyz)], axis=-1)


def yaw_of(quat_wxyz: np.ndarray) -> np.ndarray:
    """World yaw (heading) [rad] of unit quaternions ``(..., 4)`` w, x, y, z (body to world);
    NumPy arrays or torch tensors."""
    if is_tensor(quat_wxyz):
        w, x, y, z = (quat_wxyz[..., i] for i in range(4))
        return namespace(quat_wxyz).atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=float), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_rotate_inverse(quat_wxyz: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate ``vec (..., 3)`` by the inverse of ``quat_wxyz (..., 4)``: ``R(q)^T v``.

    With a base orientation and a world vector this gives the vector in the base frame
    (e.g. projected gravity from ``(0, 0, -1)``). A torch tensor ``quat_wxyz`` gives a tensor
    on its device (``vec`` may then be a NumPy constant).
    """
    if is_tensor(quat_wxyz):
        q, vec = quat_wxyz, vec if is_tensor(vec) else constant(vec, quat_wxyz)
        return _rotate(q[..., 0], -q[..., 1], -q[..., 2], -q[..., 3], vec)
    q, vec = np.asarray(quat_wxyz), np.asarray(vec)
    if _single(q, vec):
        w, x, y, z = q.tolist()
        return _rotate_one(w, -x, -y, -z, vec)
    return _rotate(q[..., 0], -q[..., 1], -q[..., 2], -q[..., 3], vec)


def mujoco_to_pinocchio(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convert a MuJoCo state ``(qpos (..., 23), qvel (..., 22))`` to Pinocchio's ``(q, v)``."""
    qpos = np.asarray(qpos, dtype=float)
    qvel = np.asarray(qvel, dtype=float)
    quat_wxyz = base_quat(qpos)
    q = qpos.copy()
    q[..., 3:6] = quat_wxyz[..., 1:]  # Pinocchio's x, y, z, w in the same four columns
    q[..., 6] = quat_wxyz[..., 0]
    v = qvel.copy()
    v[..., BASE_LIN_VEL] = quat_rotate_inverse(quat_wxyz, base_lin_vel(qvel))
    return q, v


def pinocchio_to_mujoco(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convert a Pinocchio state ``(q (..., 23), v (..., 22))`` to MuJoCo's ``(qpos, qvel)``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    qpos = q.copy()
    qpos[..., 3] = q[..., 6]  # MuJoCo's w, x, y, z in the same four columns
    qpos[..., 4:7] = q[..., 3:6]
    qvel = v.copy()
    qvel[..., BASE_LIN_VEL] = quat_rotate(qpos[..., BASE_QUAT], v[..., BASE_LIN_VEL])
    return qpos, qvel
