"""Per-tick rigid-body quantities of the Go2W for the whole-body QP (Pinocchio, one update).

:class:`WheeledRobotModel.update` takes Pinocchio's ``(q (23,), v (22,))`` (x-y-z-w quaternion,
base twist in the base frame) and fills, without Python loops over joints or rows:

* the joint-space inertia ``M (22, 22)`` (armature included) and the bias ``h (22,)``
  (Coriolis, gravity and the MJCF's viscous joint damping, which MuJoCo applies as a passive force);
* the heading: ``heading`` (the yaw of the base x axis about world z [rad], as ``yaw()``), the
  heading frame ``Rh = R_z(heading)`` and its x axis ``heading_x``, once per update for every
  task that needs them;
* per wheel ``i`` (model order FR, FL, RR, RL) the **contact frame** ``E_i = [t l n]`` (rows in
  ``frame[i]``): ``n = normals[i]`` the terrain normal under that wheel (world frame; +z on flat
  ground, the local plane of the map on a slope, :mod:`~atros_wbc.baseline.terrain`),
  ``t = a x n / |a x n|`` the rolling direction (``a`` = wheel axle), ``l = n x t``; the contact
  point ``p_c = p_hub - r n_perp`` (one radius below the hub along the normal projected off the
  axle, not the hub itself);
* the **rolling-contact Jacobian** ``G_i = E_i^T J_P,i (3, 22)``, ``J_P`` the Jacobian of the
  wheel's material point in contact: ``J_P = J_hub - [d]x J_calf,ang - r t e_phi^T``. Its rows
  say: rolling speed equals spin times radius (``t``), no lateral slip (``l``), stays on the
  ground (``n``).
  The same matrix maps contact forces ``f_i`` (in E_i coordinates) to generalized forces
  ``G_i^T f_i``, so wheel torque and traction are coupled (``tau_phi = ... + r f_t``);
* the drift ``Gdot_i v`` of the constraint ``G(q) v = 0`` (its time derivative on the trajectory,
  including the motion of the contact point, ``d = -r n_perp(q)``, and of the frame; the ground
  normal itself is held constant over the tick), and the current residual ``G_i v`` (rolling
  slip, lateral slip, normal velocity) [m/s].

World frame: z up; "LWA" = Pinocchio's LOCAL_WORLD_ALIGNED (origin of the frame, world axes).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from atros_wbc.robot.constants import (
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    NUM_LEGS,
    WHEEL_BODY_NAMES,
    WHEEL_IDS,
    WHEEL_RADIUS,
)
from atros_wbc.robot.model import load_pinocchio_model

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
WHEEL_V_IDS = FLOATING_BASE_NV + WHEEL_IDS
"""Columns of the wheel joints in ``v`` (22,)."""


_YZX = np.array([1, 2, 0])
_ZXY = np.array([2, 0, 1])


def rot_z(yaw: float, out: np.ndarray | None = None) -> np.ndarray:
    """``R_z(yaw) (3, 3)``: rotation by ``yaw`` [rad] about z (into ``out`` when given)."""
    c, s = np.cos(yaw), np.sin(yaw)
    if out is None:
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out[0, 0], out[0, 1], out[0, 2] = c, -s, 0.0
    out[1, 0], out[1, 1], out[1, 2] = s, c, 0.0
    out[2, 0], out[2, 1], out[2, 2] = 0.0, 0.0, 1.0
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(n, 3)`` arrays (cheaper than ``np.cross`` for tiny arrays):
    ``(a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0)``, the columns gathered in cyclic order."""
    return a.take(_YZX, 1) * b.take(_ZXY, 1) - a.take(_ZXY, 1) * b.take(_YZX, 1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of ``(n, 3)`` arrays, shape ``(n,)``."""
    return np.einsum("ij,ij->i", a, b)


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]x`` for each row of ``v (n, 3)``: ``(n, 3, 3)`` with ``[v]x w = v x w``."""
    S = np.zeros((v.shape[0], 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -v[:, 2], v[:, 1]
    S[:, 1, 0], S[:, 1, 2] = v[:, 2], -v[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -v[:, 1], v[:, 0]
    return S


@functools.lru_cache(maxsize=1)
def default_pose_joint_inertia() -> np.ndarray:
    """``(16,)`` [kg m^2] the diagonal of the fixed-base joint-space inertia at the default pose
    (base at rest, armature included), model order: each joint's inertia with the rest of the
    robot held, what a swing leg's joint accelerates. Computed once from the Pinocchio model of
    the shared MJCF (the whole-body QP's own model); the safety filter's per-joint model reads
    it (read-only)."""
    robot = WheeledRobotModel()
    q = pin.neutral(robot.model)
    q[7:] = DEFAULT_JOINT_POS
    robot.update(q, np.zeros(robot.nv))
    inertia = np.diag(robot.M)[FLOATING_BASE_NV:].copy()
    inertia.flags.writeable = False
    return inertia


class WheeledRobotModel:
    """Pinocchio model of the Go2W and the quantities the QP needs at the current state.

    Args:
        model: a Pinocchio model from :func:`load_pinocchio_model` (loaded when ``None``).
        wheel_radius: tyre radius [m].
        ground_normal: initial terrain normal (3,) of every wheel, world frame (flat ground: +z);
            ``update(q, v, normals)`` replaces them per wheel.
    """

    def __init__(
        self,
        model: pin.Model | None = None,
        wheel_radius: float = WHEEL_RADIUS,
        ground_normal: tuple[float, float, float] = (0.0, 0.0, 1.0),
    ) -> None:
        self.model = load_pinocchio_model() if model is None else model
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.radius = float(wheel_radius)
        normal = np.asarray(ground_normal, dtype=float)
        self.normals = np.tile(normal / np.linalg.norm(normal), (NUM_LEGS, 1))  # (4, 3) world
        self.wheel_frames = [self.model.getFrameId(name) for name in WHEEL_BODY_NAMES]
        self.damping = np.array(self.model.damping)
        self._zero_a = np.zeros(self.nv)
        self._wheel_rows = np.arange(NUM_LEGS)
        self._skew_d = np.zeros((NUM_LEGS, 3, 3))
        self._skew_idx = np.array([1, 2, 3, 5, 6, 7])  # entries of a flattened 3x3 skew
        self._skew_src = np.array([2, 1, 2, 0, 1, 0])
        self._skew_sign = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])
        self._e_dot = np.zeros((NUM_LEGS, 3, 3))
        self._lower = np.tril(np.ones((self.nv, self.nv), dtype=bool), -1)  # below the diagonal
        self._J6 = np.empty((NUM_LEGS, 6, self.nv))
        self._acc0 = np.empty((NUM_LEGS, 6))
        self._vel = np.empty((NUM_LEGS, 6))
        n, nv = NUM_LEGS, self.nv
        # outputs of update() (world frame unless stated)
        self.q = np.zeros(self.model.nq)
        self.v = np.zeros(nv)
        self.M = np.zeros((nv, nv))
        self.h = np.zeros(nv)
        self.R = np.eye(3)  # base orientation, base -> world
        self.heading = 0.0  # yaw of the base x axis about world z [rad], as yaw()
        self.Rh = np.eye(3)  # heading frame -> world: R_z(heading)
        self.heading_x = np.array([1.0, 0.0, 0.0])  # its x axis (cos, sin, 0), world
        self.base_pos = np.zeros(3)
        self.base_vel = np.zeros(3)  # base origin velocity, world frame [m/s]
        self.base_omega = np.zeros(3)  # base angular velocity, world frame [rad/s]
        self.base_drift = np.zeros(3)  # R (omega_b x v_b): world accel of base origin at vdot = 0
        self.hub_pos = np.zeros((n, 3))
        self.hub_vel = np.zeros((n, 3))
        self.J_hub = np.zeros((n, 3, nv))  # hub (wheel centre) linear Jacobian, LWA
        self.hub_drift = np.zeros((n, 3))  # hub classical acceleration at vdot = 0 [m/s^2]
        self.axle = np.zeros((n, 3))
        self.frame = np.zeros((n, 3, 3))  # rows t, l, n
        self.contact_pos = np.zeros((n, 3))
        self.G = np.zeros((n, 3, nv))  # E^T J_P
        self.G_drift = np.zeros((n, 3))  # Gdot v [m/s^2]
        self.G_vel = np.zeros((n, 3))  # G v [m/s]
        self.wheel_rate = np.zeros(n)  # wheel spin rates [rad/s]

    def update(self, q: np.ndarray, v: np.ndarray, normals: np.ndarray | None = None) -> None:
        """Recompute every output for Pinocchio state ``q (23,)``, ``v (22,)``; ``normals (4, 3)``
        (unit, world frame): the ground normal under each wheel from now on (None: unchanged)."""
        model, data, r = self.model, self.data, self.radius
        if normals is not None:
            self.normals[:] = normals
        self.q[:] = q
        self.v[:] = v
        pin.crba(model, data, q)  # upper triangle, armature included
        pin.nonLinearEffects(model, data, q, v)
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, self._zero_a)  # accelerations at vdot = 0
        M = self.M
        M[:] = data.M
        np.copyto(M, M.T, where=self._lower)  # the lower triangle from the upper
        np.multiply(self.damping, v, out=self.h)
        self.h += data.nle

        base = data.oMi[1]
        R = base.rotation
        self.R[:] = R
        self.heading = self.yaw()  # once per tick for every task that needs it
        rot_z(self.heading, out=self.Rh)
        self.heading_x[:] = self.Rh[:, 0]
        self.base_pos[:] = base.translation
        v_b, w_b = v[0:3], v[3:6]
        self.base_vel[:] = R @ v_b
        self.base_omega[:] = R @ w_b
        wxv = np.array(
            [
                w_b[1] * v_b[2] - w_b[2] * v_b[1],
                w_b[2] * v_b[0] - w_b[0] * v_b[2],
                w_b[0] * v_b[1] - w_b[1] * v_b[0],
            ]
        )
        self.base_drift[:] = R @ wxv

        J6, acc0, vel = self._J6, self._acc0, self._vel
        for i, fid in enumerate(self.wheel_frames):  # 4 wheels: Pinocchio calls, no row loops
            J6[i] = pin.getFrameJacobian(model, data, fid, LWA)
            # classical acceleration at vdot = 0: hub drift (linear), wheel drift (angular)
            acc0[i] = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
            placement = pin.updateFramePlacement(model, data, fid)
            self.hub_pos[i] = placement.translation
            self.axle[i] = placement.rotation[:, 1]
        np.matmul(J6, v, out=vel)
        self._contact_quantities(J6, acc0, vel, r)

    def _contact_quantities(
        self, J6: np.ndarray, acc0: np.ndarray, vel: np.ndarray, r: float
    ) -> None:
        """Contact frames, rolling Jacobians and drifts from the wheel-frame quantities (LWA).

        ``J6 (4, 6, 22)``, ``acc0 (4, 6)`` (classical acceleration at ``vdot = 0``) and
        ``vel (4, 6)`` of the wheel frames (origin at the hub, on the spin axis).
        """
        n = self.normals  # (4, 3) per wheel
        phi_dot = self.v[WHEEL_V_IDS]
        self.wheel_rate[:] = phi_dot
        a = self.axle
        self.J_hub[:] = J6[:, :3]
        self.hub_drift[:] = acc0[:, :3]
        self.hub_vel[:] = vel[:, :3]
        # calf angular Jacobian / velocity / drift: the wheel's minus its own spin about a
        J_ang = J6[:, 3:]
        J_ang[self._wheel_rows, :, WHEEL_V_IDS] = 0.0
        spin = phi_dot[:, None] * a
        w_c = vel[:, 3:] - spin
        a_dot = _cross(w_c, a)
        alpha_c0 = acc0[:, 3:] - phi_dot[:, None] * a_dot
        # contact frame E = [t l n] and offset d = -r n_perp
        c = _dot(a, n)
        inv_s = (1.0 / np.sqrt(np.maximum(1.0 - c * c, 1e-12)))[:, None]
        n_perp = (n - c[:, None] * a) * inv_s
        d = -r * n_perp
        nn = np.concatenate([n, n])
        axn = _cross(np.concatenate([a, a_dot]), nn)  # a x n and its rate a_dot x n
        t, axn_dot = axn[:NUM_LEGS] * inv_s, axn[NUM_LEGS:]
        # rates of the offset and of the rolling direction (exact, also with camber; n fixed)
        u_dot = -_dot(a_dot, n)[:, None] * a - c[:, None] * a_dot
        n_perp_dot = (u_dot - n_perp * _dot(n_perp, u_dot)[:, None]) * inv_s
        t_dot = (axn_dot - t * _dot(t, axn_dot)[:, None]) * inv_s
        nxt = _cross(nn, np.concatenate([t, t_dot]))  # n x t (the lateral axis) and its rate
        frame = self.frame
        frame[:, 0] = t
        frame[:, 1] = nxt[:NUM_LEGS]
        frame[:, 2] = n
        self.contact_pos[:] = self.hub_pos + d
        # J_P = J_hub - [d]x J_ang - r t e_phi^T  (the wheel's material point in contact)
        S = self._skew_d
        S.reshape(NUM_LEGS, 9)[:, self._skew_idx] = d[:, self._skew_src] * self._skew_sign
        J_P = self.J_hub - S @ J_ang
        J_P[self._wheel_rows, :, WHEEL_V_IDS] -= r * t
        np.matmul(frame, J_P, out=self.G)
        w_P = np.matmul(J_P, self.v)  # (4, 3) velocity of the material point
        # d(J_P v)/dt at vdot = 0: hub, calf rotation about the moving offset, spin direction
        pairs = _cross(np.concatenate([alpha_c0, w_c]), np.concatenate([d, -r * n_perp_dot]))
        jp_drift = self.hub_drift + pairs[:NUM_LEGS] + pairs[NUM_LEGS:]
        jp_drift -= r * phi_dot[:, None] * t_dot
        # d/dt (E^T w_P) = E^T (J_P vdot + drift) + Edot^T w_P, Edot rows (t_dot, n x t_dot, 0)
        e_dot = self._e_dot
        e_dot[:, 0] = t_dot
        e_dot[:, 1] = nxt[NUM_LEGS:]
        np.matmul(frame, jp_drift[:, :, None], out=self.G_drift[:, :, None])
        self.G_drift += np.matmul(e_dot, w_P[:, :, None])[:, :, 0]
        np.matmul(frame, w_P[:, :, None], out=self.G_vel[:, :, None])

    # ------------------------------------------------------------------------------------------
    def yaw(self) -> float:
        """Heading of the base x axis about world z [rad]."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def mean_normal(self, stance: np.ndarray) -> np.ndarray:
        """Unit mean ``(3,)`` of the stance wheels' ground normals (all four when none is in
        stance), world frame; the normal itself when they agree (flat ground: +z)."""
        count = np.count_nonzero(stance)
        n = self.normals[stance].sum(0) if count else self.normals.sum(0)
        return n / np.sqrt(n @ n)

    def height_above_contacts(self, stance: np.ndarray) -> float:
        """Base height above the stance contact points, each along its wheel's normal, mean
        over the stance wheels (all four when none is in stance) [m]."""
        heights = _dot(self.base_pos - self.contact_pos, self.normals)
        count = np.count_nonzero(stance)
        return float(heights @ stance / count) if count else float(heights.mean())
