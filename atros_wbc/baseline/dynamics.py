"""Per-tick rigid-body quantities of the Go2W for the whole-body QP (Pinocchio, one update).

:class:`WheeledRobotModel.update` takes Pinocchio's ``(q (23,), v (22,))`` (x-y-z-w quaternion,
base twist in the base frame) and fills, without Python loops over joints or rows (each wheel's
3-vector geometry in Python floats, the Jacobians as batched products):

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
import math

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


GEOMETRY_PARTS: dict[str, slice] = {
    "frame": slice(0, 9),
    "frame_rate": slice(9, 18),
    "skew": slice(18, 27),
    "offset": slice(27, 30),
    "rolling": slice(30, 33),
    "drift": slice(33, 36),
}
"""Entries of :func:`_wheel_geometry`'s list: contact frame (3, 3), its rate (3, 3), ``[d]x``
(3, 3), contact offset ``d``, rolling direction ``t`` and material-point drift (3,) each."""
GEOMETRY_SIZE = max(part.stop for part in GEOMETRY_PARTS.values())
"""Length of :func:`_wheel_geometry`'s list."""


def rot_z(yaw: float, out: np.ndarray | None = None) -> np.ndarray:
    """``R_z(yaw) (3, 3)``: rotation by ``yaw`` [rad] about z (into ``out`` when given)."""
    c, s = np.cos(yaw), np.sin(yaw)
    if out is None:
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out[0, 0], out[0, 1], out[0, 2] = c, -s, 0.0
    out[1, 0], out[1, 1], out[1, 2] = s, c, 0.0
    out[2, 0], out[2, 1], out[2, 2] = 0.0, 0.0, 1.0
    return out


def _dot3(x0: float, x1: float, x2: float, y0: float, y1: float, y2: float) -> float:
    """``x . y`` of two 3-vectors (Python floats), summed ``(x0 y0 + x2 y2) + x1 y1``: the
    order in which NumPy's ``einsum("ij,ij->i")`` sums three terms (NumPy 2.4, as measured),
    so the result is the same to the bit as the vectorized form's."""
    return (x0 * y0 + x2 * y2) + x1 * y1


def _wheel_geometry(
    a: list[float],
    n: list[float],
    w: list[float],
    acc: list[float],
    phi_dot: float,
    r: float,
) -> list[float]:
    """One wheel's contact frame and its rates (world frame), in Python floats: for 3-vectors
    cheaper than NumPy calls, with the same IEEE operations in the same order.

    ``a`` the unit axle, ``n`` the unit ground normal, ``w`` [rad/s] the wheel frame's angular
    velocity, ``acc`` its classical acceleration at ``vdot = 0`` (linear [m/s^2], then angular
    [rad/s^2]), ``phi_dot`` [rad/s] the spin rate, ``r`` [m] the radius. The calf turns with
    ``w_c = w - phi_dot a``, so ``a_dot = w_c x a`` and the calf's angular drift is
    ``alpha_c0 = alpha - phi_dot a_dot``. With ``c = a . n``, ``s = sqrt(1 - c^2)``: the
    rolling direction ``t = a x n / s``, the lateral axis ``l = n x t``, the offset of the
    contact point from the hub ``d = -r n_perp`` (``n_perp = (n - c a) / s``) and the rates of
    ``t``, ``l`` and ``n_perp`` (exact, also with camber; ``n`` held fixed).

    Returns :data:`GEOMETRY_SIZE` floats, row-major (:data:`GEOMETRY_PARTS`): the frame
    rows ``[t, l, n]``, their rates ``[t_dot, l_dot, 0]``, the skew matrix ``[d]x``, ``d``,
    ``t`` and the drift of the material point's velocity at ``vdot = 0`` (the hub's
    ``acc[:3]`` plus ``alpha_c0 x d + w_c x d_dot - r phi_dot t_dot``).
    """
    ax, ay, az = a
    nx, ny, nz = n
    wx, wy, wz = w[0] - phi_dot * ax, w[1] - phi_dot * ay, w[2] - phi_dot * az  # w_c
    adx, ady, adz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax  # a_dot
    bx, by, bz = acc[3] - phi_dot * adx, acc[4] - phi_dot * ady, acc[5] - phi_dot * adz
    c = _dot3(ax, ay, az, nx, ny, nz)
    inv_s = 1.0 / math.sqrt(max(1.0 - c * c, 1e-12))
    px, py, pz = (nx - c * ax) * inv_s, (ny - c * ay) * inv_s, (nz - c * az) * inv_s  # n_perp
    dx, dy, dz = -r * px, -r * py, -r * pz
    tx, ty, tz = (
        (ay * nz - az * ny) * inv_s,
        (az * nx - ax * nz) * inv_s,
        (ax * ny - ay * nx) * inv_s,
    )
    # rates of n_perp (from u = n - c a) and of t (from a x n)
    e = _dot3(adx, ady, adz, nx, ny, nz)
    ux, uy, uz = -e * ax - c * adx, -e * ay - c * ady, -e * az - c * adz
    f = _dot3(px, py, pz, ux, uy, uz)
    pdx, pdy, pdz = (ux - px * f) * inv_s, (uy - py * f) * inv_s, (uz - pz * f) * inv_s
    kx, ky, kz = ady * nz - adz * ny, adz * nx - adx * nz, adx * ny - ady * nx  # a_dot x n
    g = _dot3(tx, ty, tz, kx, ky, kz)
    tdx, tdy, tdz = (kx - tx * g) * inv_s, (ky - ty * g) * inv_s, (kz - tz * g) * inv_s
    # the material point's drift: hub + alpha_c0 x d + w_c x d_dot - r phi_dot t_dot
    qx, qy, qz = -r * pdx, -r * pdy, -r * pdz  # d_dot
    rp = r * phi_dot
    # fmt: off
    return [
        tx, ty, tz,  # frame: t, l = n x t, n
        ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx,
        nx, ny, nz,
        tdx, tdy, tdz,  # its rates: t_dot, n x t_dot, 0
        ny * tdz - nz * tdy, nz * tdx - nx * tdz, nx * tdy - ny * tdx,
        0.0, 0.0, 0.0,
        0.0, -dz, dy,  # [d]x
        dz, 0.0, -dx,
        -dy, dx, 0.0,
        dx, dy, dz,  # d
        tx, ty, tz,  # t
        acc[0] + (by * dz - bz * dy) + (wy * qz - wz * qy) - rp * tdx,  # the drift
        acc[1] + (bz * dx - bx * dz) + (wz * qx - wx * qz) - rp * tdy,
        acc[2] + (bx * dy - by * dx) + (wx * qy - wy * qx) - rp * tdz,
    ]
    # fmt: on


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
        # flat indices of the wheel-spin columns: J6's angular rows, J_P's rows (4, 3, nv)
        wheel, row = np.repeat(np.arange(NUM_LEGS), 3), np.tile(np.arange(3), NUM_LEGS)
        self._spin_ang = ((wheel * 6 + 3 + row) * self.nv + WHEEL_V_IDS[wheel]).reshape(-1)
        self._spin_P = ((wheel * 3 + row) * self.nv + WHEEL_V_IDS[wheel]).reshape(-1)
        self._geometry = np.zeros((NUM_LEGS, GEOMETRY_SIZE))  # _wheel_geometry's rows
        self._e_dot = np.zeros((NUM_LEGS, 3, 3))  # frame rates, [d]x and drifts (contiguous)
        self._skew_d = np.zeros((NUM_LEGS, 3, 3))
        self._jp_drift = np.zeros((NUM_LEGS, 3))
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
        vx, vy, vz, wx, wy, wz = v[:6].tolist()  # omega_b x v_b in Python floats
        wxv = np.array([wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx])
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
        ``vel (4, 6)`` of the wheel frames (origin at the hub, on the spin axis). The 3-vector
        geometry of each wheel is :func:`_wheel_geometry` (Python floats); the Jacobian rows
        are batched matrix products.
        """
        phi_dot = self.v[WHEEL_V_IDS]
        self.wheel_rate[:] = phi_dot
        self.J_hub[:] = J6[:, :3]
        self.hub_drift[:] = acc0[:, :3]
        self.hub_vel[:] = vel[:, :3]
        # calf angular Jacobian: the wheel's minus its own spin about the axle
        J_ang = J6[:, 3:]
        J6.reshape(-1)[self._spin_ang] = 0.0
        geo = self._geometry
        geo[:] = [
            _wheel_geometry(*wheel, r)
            for wheel in zip(
                self.axle.tolist(),
                self.normals.tolist(),
                vel[:, 3:].tolist(),
                acc0.tolist(),
                phi_dot.tolist(),
                strict=True,
            )
        ]
        part = GEOMETRY_PARTS
        frame, e_dot, skew = self.frame, self._e_dot, self._skew_d
        frame[:] = geo[:, part["frame"]].reshape(NUM_LEGS, 3, 3)
        e_dot[:] = geo[:, part["frame_rate"]].reshape(NUM_LEGS, 3, 3)
        skew[:] = geo[:, part["skew"]].reshape(NUM_LEGS, 3, 3)
        self._jp_drift[:] = geo[:, part["drift"]]
        self.contact_pos[:] = self.hub_pos + geo[:, part["offset"]]
        # J_P = J_hub - [d]x J_ang - r t e_phi^T  (the wheel's material point in contact)
        J_P = self.J_hub - skew @ J_ang
        J_P.reshape(-1)[self._spin_P] -= (r * geo[:, part["rolling"]]).reshape(-1)
        np.matmul(frame, J_P, out=self.G)
        w_P = np.matmul(J_P, self.v)  # (4, 3) velocity of the material point
        # d/dt (E^T w_P) = E^T (J_P vdot + drift) + Edot^T w_P, Edot rows (t_dot, n x t_dot, 0)
        np.matmul(frame, self._jp_drift[:, :, None], out=self.G_drift[:, :, None])
        self.G_drift += np.matmul(e_dot, w_P[:, :, None])[:, :, 0]
        np.matmul(frame, w_P[:, :, None], out=self.G_vel[:, :, None])

    # ------------------------------------------------------------------------------------------
    def yaw(self) -> float:
        """Heading of the base x axis about world z [rad]."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def mean_normal(self, stance: np.ndarray) -> np.ndarray:
        """Unit mean ``(3,)`` of the stance wheels' ground normals (all four when none is in
        stance), world frame; the normal itself when they agree (flat ground: +z).

        In Python floats (four 3-vectors), summed in wheel order as NumPy sums the rows."""
        normals = self.normals.tolist()
        rows = [n for n, s in zip(normals, stance.tolist(), strict=True) if s] or normals
        x, y, z = rows[0]
        for a, b, c in rows[1:]:
            x, y, z = x + a, y + b, z + c
        norm = math.sqrt(x * x + y * y + z * z)
        return np.array([x / norm, y / norm, z / norm])

    def height_above_contacts(self, stance: np.ndarray) -> float:
        """Base height above the stance contact points, each along its wheel's normal, mean
        over the stance wheels (all four when none is in stance) [m]."""
        bx, by, bz = self.base_pos.tolist()
        heights = [
            _dot3(bx - cx, by - cy, bz - cz, nx, ny, nz)
            for (cx, cy, cz), (nx, ny, nz) in zip(
                self.contact_pos.tolist(), self.normals.tolist(), strict=True
            )
        ]
        mask = stance.tolist()
        count = sum(mask)
        if not count:
            return float(np.mean(heights))
        total = 0.0
        for h, s in zip(heights, mask, strict=True):
            total += h * s
        return total / count
