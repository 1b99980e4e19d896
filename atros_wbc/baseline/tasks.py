"""Tasks and constraints of the whole-body QP, each a small object that writes its rows.

Decision variable ``x = [vdot (22); f (12)]``: Pinocchio generalized accelerations (base
linear/angular in the base frame, then the 16 joints) and the contact forces of the four wheels,
``f_i = (f_t, f_l, f_n)`` in wheel ``i``'s contact frame (rolling, lateral, normal) [N].

* A **task** fills ``A (dim, 34)``, ``b (dim,)`` and row weights ``w (dim,)``; the QP minimises
  ``sum_k w_k (A_k x - b_k)^2``. Accelerations are PD references in SI units (m/s^2, rad/s^2).
* An **equality** fills ``A x = b``; an **inequality** fills ``l <= C x <= u``.

Rows are written into views of the stacked QP matrices (no allocation per tick); entries a term
never writes stay zero. Every ``rows`` method reads the robot quantities of
:class:`~atros_wbc.baseline.dynamics.WheeledRobotModel` and the tick's :class:`Reference`. A term
with entries that never change (unit columns, the pyramids' force rows) writes them in
``constant_rows`` (same arguments less robot and reference), which the stack calls once when it
is built; ``rows`` then leaves them alone (call ``constant_rows`` first on fresh arrays).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atros_wbc.baseline.dynamics import WHEEL_V_IDS, WheeledRobotModel
from atros_wbc.robot.actuation import torque_limits
from atros_wbc.robot.constants import (
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    LEG_IDS,
    NUM_JOINTS,
    NUM_LEGS,
    TORQUE_LIMIT,
)

NV = FLOATING_BASE_NV + NUM_JOINTS  # 22
NF = 3 * NUM_LEGS  # 12
NX = NV + NF  # 34
DV = slice(0, NV)
F = slice(NV, NX)
INF = 1e20
"""Stand-in for an absent bound (proxsuite accepts it as infinite)."""
_WHEEL_OF_ROW = np.repeat(np.arange(NUM_LEGS), 3)
"""The wheel of each of the 3-per-wheel rows (swing task, rolling contact)."""


def force_slice(wheel: int) -> slice:
    """Columns of wheel ``wheel``'s contact force in ``x``."""
    return slice(NV + 3 * wheel, NV + 3 * wheel + 3)


@dataclass
class Reference:
    """What the QP tracks this tick. World frame unless stated; wheels in model order."""

    lin_vel: np.ndarray = field(default_factory=lambda: np.zeros(2))  # heading frame [m/s]
    lin_acc: np.ndarray = field(default_factory=lambda: np.zeros(2))  # feed-forward [m/s^2]
    yaw_rate: float = 0.0  # [rad/s]
    height: float = 0.40  # base above the mean stance contact point [m]
    stance: np.ndarray = field(default_factory=lambda: np.ones(NUM_LEGS, dtype=bool))
    swing_pos: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))  # hub [m]
    swing_vel: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))  # [m/s]
    swing_acc: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))  # [m/s^2]
    wheel_rate: np.ndarray = field(default_factory=lambda: np.zeros(NUM_LEGS))  # [rad/s]
    skid: bool = False  # drive mode, turning: tangential contact forces are sliding friction
    slip_dir: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 2)))  # (t, l)
    planar_weight: float = 1.0  # scales the x, y and yaw task weights (0 while skidding)
    pitch: float = 0.0  # base pitch reference about the heading-frame y axis (+: nose down) [rad]
    com_error: np.ndarray = field(default_factory=lambda: np.zeros(2))  # CoM target - CoM [m]
    kp_com: float = 0.0  # 1/s^2, CoM position feedback in the base x-y rows (0: velocity only)
    kd_com: float = 0.0  # 1/s, the x-y velocity gain while kp_com > 0 (replaces kv)
    brake: bool = False  # hybrid mode: stance wheels braked too (support shifts and swings)
    posture_scale: float = 1.0  # scales the posture weight (hybrid mode: low while stepping)
    recentre: bool = False  # hybrid mode: stance hubs roll back under their hips (HubRecentreTask)
    hub_offset: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 2)))
    """Nominal hub x-y offsets from the base origin in the heading frame [m]."""


# ---------------------------------------------------------------------------------------------
# Tasks (cost rows)
# ---------------------------------------------------------------------------------------------
@dataclass
class BaseLinearTask:
    """Base velocity (x, y in the heading frame) and height (along the ground normal): 3 rows on
    ``vdot[0:3]``.

    World acceleration of the base origin ``a = R vdot_lin + R (w_b x v_b)``; the heading frame
    is ``R_z(yaw)``, ``n`` the mean ground normal under the stance wheels (+z on flat ground).
    References: ``a_xy = kv (v_ref - v_h) + a_ff + yaw_rate e_z x v_h``, ``n . a = kp_z (h_ref -
    h) - kd_z n . v`` (``h`` along the normals: the height row does not brake a climb). While
    the hybrid mode shifts support (``ref.kp_com > 0``) the x-y rows track the CoM path
    instead: ``a_xy = kd_com (v_ref - v_h) + a_ff + kp_com e_com`` (``e_com`` = CoM target -
    CoM, heading frame).
    """

    weight_xy: float
    weight_z: float
    kv: float
    kp_z: float
    kd_z: float
    name: str = "base_linear"
    dim: int = 3

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        Rh = robot.Rh
        np.matmul(Rh.T, robot.R, out=A[:, 0:3])
        # the x-y references in Python floats (2-vectors; the same operations as on arrays)
        vx, vy, _ = (Rh.T @ robot.base_vel).tolist()
        dx, dy, _ = (Rh.T @ robot.base_drift).tolist()
        (rx, ry), (fx, fy) = ref.lin_vel.tolist(), ref.lin_acc.tolist()
        kv = ref.kd_com if ref.kp_com else self.kv
        ax = kv * (rx - vx) + fx + ref.yaw_rate * -vy
        ay = kv * (ry - vy) + fy + ref.yaw_rate * vx
        if ref.kp_com:
            ex, ey = ref.com_error.tolist()
            ax += ref.kp_com * ex
            ay += ref.kp_com * ey
        n = robot.mean_normal(ref.stance)
        np.matmul(n, robot.R, out=A[2, 0:3])
        a_n = self.kp_z * (ref.height - robot.height_above_contacts(ref.stance))
        a_n -= self.kd_z * (n @ robot.base_vel)
        b[:] = (ax - dx, ay - dy, a_n - n @ robot.base_drift)
        w[:2] = self.weight_xy * ref.planar_weight
        w[2] = self.weight_z


@dataclass
class BaseAngularTask:
    """Roll and pitch toward level, yaw rate to its reference: 3 rows on ``vdot[3:6]``.

    World angular acceleration is ``R wdot_b``. Tilt error ``e = (R e_z) x z_ref`` (axis times
    sin(tilt)), ``z_ref`` = e_z pitched by ``ref.pitch`` about the heading frame's y axis (e_z
    when the pitch reference is 0): ``alpha_xy = kp e_xy - kd w_xy``, ``alpha_z = k_yaw
    (yaw_rate_ref - w_z)``.
    """

    weight_rp: float
    weight_yaw: float
    kp: float
    kd: float
    k_yaw: float
    name: str = "base_angular"
    dim: int = 3

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        A[:, 3:6] = robot.R
        z = robot.R[:, 2]
        if ref.pitch:
            sp, cp = np.sin(ref.pitch), np.cos(ref.pitch)
            hx = robot.heading_x  # (cos yaw, sin yaw, 0)
            zr = np.array([sp * hx[0], sp * hx[1], cp])
            e = np.array([z[1] * zr[2] - z[2] * zr[1], z[2] * zr[0] - z[0] * zr[2], 0.0])
        else:
            e = np.array([z[1], -z[0], 0.0])  # (R e_z) x e_z
        omega = robot.base_omega
        b[:2] = self.kp * e[:2] - self.kd * omega[:2]
        b[2] = self.k_yaw * (ref.yaw_rate - omega[2])
        w[:2] = self.weight_rp
        w[2] = self.weight_yaw * ref.planar_weight


@dataclass
class PostureTask:
    """Leg joints toward ``DEFAULT_JOINT_POS``: ``qddot = kp (q0 - q) - kd dq`` (12 rows,
    weight ``weight * ref.posture_scale``)."""

    weight: float
    kp: float
    kd: float
    name: str = "posture"
    dim: int = len(LEG_IDS)

    def __post_init__(self) -> None:
        self._cols = FLOATING_BASE_NV + LEG_IDS
        self._q0 = DEFAULT_JOINT_POS[LEG_IDS]

    def constant_rows(self, A, b, w) -> None:
        A[np.arange(self.dim), self._cols] = 1.0

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        q = robot.q[7 + LEG_IDS]
        dq = robot.v[self._cols]
        b[:] = self.kp * (self._q0 - q) - self.kd * dq
        w[:] = self.weight * ref.posture_scale


@dataclass
class SwingWheelTask:
    """Swing wheel centres follow their trajectories: ``J_hub vdot = a_ref + kp e + kd edot -
    Jdot v`` (3 rows per wheel, weight 0 for wheels in stance)."""

    weight: float
    kp: float
    kd: float
    name: str = "swing"
    dim: int = 3 * NUM_LEGS

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        A[:, DV] = robot.J_hub.reshape(self.dim, NV)
        acc = (
            ref.swing_acc
            + self.kp * (ref.swing_pos - robot.hub_pos)
            + self.kd * (ref.swing_vel - robot.hub_vel)
            - robot.hub_drift
        )
        b[:] = acc.ravel()
        w[:] = np.where(ref.stance[_WHEEL_OF_ROW], 0.0, self.weight)


@dataclass
class HubRecentreTask:
    """Stance hubs back under their hips along the heading (hybrid mode, ``ref.recentre``): the
    heading-frame x acceleration of hub ``i`` relative to the base, ``a = kp (x_nom - x_rel) +
    kd (0 - v_rel)`` (4 rows; ``x_rel``, ``v_rel`` = hub minus base in the heading frame). The
    stance wheels roll to realize it, so after a step the legs return to their nominal stance
    under a moving base instead of staying stretched; the joint posture cannot do that when the
    base is pitched on stairs."""

    weight: float
    kp: float
    kd: float
    name: str = "hub_recentre"
    dim: int = NUM_LEGS

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        hx = robot.heading_x  # heading x axis (world)
        np.matmul(hx, robot.J_hub, out=A[:, DV])
        A[:, 0:3] -= hx @ robot.R  # minus the base origin's world velocity R v_b
        x_rel = (robot.hub_pos - robot.base_pos) @ hx
        v_rel = (robot.hub_vel - robot.base_vel) @ hx
        drift = (robot.hub_drift - robot.base_drift) @ hx
        b[:] = self.kp * (ref.hub_offset[:, 0] - x_rel) - self.kd * v_rel - drift
        w[:] = np.where(ref.stance & ref.recentre, self.weight, 0.0)


@dataclass
class WheelSpinTask:
    """Wheel spin rate to its reference: ``phiddot = kd (phidot_ref - phidot)`` (4 rows).

    Step mode: braking (reference 0) on every wheel. Drive mode: active only while skidding
    (the spin then sets the slip, which the rolling rows no longer tie to the motion). Hybrid
    mode (``brake_swing``): as drive, and the wheels in swing are braked too; while
    ``ref.brake`` (a support shift or swing) every wheel is braked, so that the base moves over
    the wheels instead of rolling them along.
    """

    weight: float
    kd: float
    only_when_skidding: bool = False
    brake_swing: bool = False
    name: str = "wheel_spin"
    dim: int = NUM_LEGS

    def constant_rows(self, A, b, w) -> None:
        A[np.arange(NUM_LEGS), WHEEL_V_IDS] = 1.0

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        b[:] = self.kd * (ref.wheel_rate - robot.wheel_rate)
        w[:] = 0.0 if (self.only_when_skidding and not ref.skid) else self.weight
        if self.brake_swing and not ref.skid:
            w[:] = self.weight if ref.brake else np.where(ref.stance, 0.0, self.weight)


@dataclass
class ForceRegularization:
    """Contact forces toward an even share of the weight: ``f_i = (0, 0, m g / n_stance)`` for
    stance wheels, 0 in swing (a small weight; spreads the load, keeps H positive definite)."""

    weight: float
    weight_n: float
    total_weight: float  # m g [N]
    name: str = "force"
    dim: int = NF

    def constant_rows(self, A, b, w) -> None:
        A[np.arange(NF), NV + np.arange(NF)] = 1.0

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b, w) -> None:
        share = self.total_weight / max(int(np.count_nonzero(ref.stance)), 1)
        b[2::3] = np.where(ref.stance, share, 0.0)
        w[:] = self.weight
        w[2::3] = self.weight_n


# ---------------------------------------------------------------------------------------------
# Equality constraints
# ---------------------------------------------------------------------------------------------
@dataclass
class FloatingBaseDynamics:
    """The 6 unactuated rows of ``M vdot + h = S^T tau + G^T f``: ``M_u vdot - G_u^T f = -h_u``."""

    name: str = "dynamics"
    dim: int = FLOATING_BASE_NV

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b) -> None:
        A[:, DV] = robot.M[:FLOATING_BASE_NV]
        np.negative(robot.G.reshape(NF, NV)[:, :FLOATING_BASE_NV].T, out=A[:, F])
        np.negative(robot.h[:FLOATING_BASE_NV], out=b)


@dataclass
class RollingContact:
    """Wheel contact rows, 3 per wheel (contact-frame directions t, l, n).

    Rolling wheel in stance: ``G_i vdot = -Gdot_i v - kd G_i v`` (Baumgarte velocity feedback):
    contact speed = spin x radius (t), no side slip (l), stays on the ground (n).
    Skidding wheel (``ref.skid``, drive-mode turning): the normal row stays; the t and l rows
    become Coulomb sliding friction ``f_tl + mu_s s_hat f_n = 0`` (``s_hat = ref.slip_dir``, the
    regularized slip direction), so traction is what friction gives, not a free variable.
    Wheel in swing: ``f_i = 0``.
    """

    kd: float
    mu_slide: float
    name: str = "rolling_contact"
    dim: int = NF

    def __post_init__(self) -> None:
        self._tangential = np.tile([True, True, False], NUM_LEGS)
        self._rows = np.arange(NF)
        self._f_cols = NV + self._rows  # each row's own force component
        self._fn_cols = NV + 3 * _WHEEL_OF_ROW + 2

    def rows(self, robot: WheeledRobotModel, ref: Reference, A, b) -> None:
        stance = ref.stance[_WHEEL_OF_ROW]
        if ref.skid:
            sliding = stance & self._tangential
            kinematic = stance & ~sliding
        else:  # no row slides
            kinematic = stance
        rhs = -robot.G_drift - self.kd * robot.G_vel
        np.multiply(robot.G.reshape(NF, NV), kinematic[:, None], out=A[:, DV])
        A[self._rows, self._fn_cols] = 0.0
        A[self._rows, self._f_cols] = np.where(kinematic, 0.0, 1.0)
        if ref.skid:  # else no row slides (the coefficients would add zeros)
            coeff = np.zeros((NUM_LEGS, 3))
            coeff[:, :2] = self.mu_slide * ref.slip_dir
            A[self._rows, self._fn_cols] += np.where(sliding, coeff.ravel(), 0.0)
        b[:] = np.where(kinematic, rhs.ravel(), 0.0)


# ---------------------------------------------------------------------------------------------
# Inequality constraints
# ---------------------------------------------------------------------------------------------
@dataclass
class TorqueLimits:
    """``tau_lo(dq) <= tau <= tau_hi(dq)`` with ``tau = M_a vdot + h_a - G_a^T f`` (16 rows):
    the motors' torque-speed envelope at the measured joint speeds
    (:func:`~atros_wbc.robot.actuation.torque_limits`, current limit ``limit`` [N m]), the
    bound the plant saturates at; flat at ``limit`` up to the knee speed, motoring torque
    falling to 0 at the no-load speed."""

    limit: np.ndarray = field(default_factory=lambda: TORQUE_LIMIT.copy())
    name: str = "torque_limits"
    dim: int = NUM_JOINTS

    def __post_init__(self) -> None:
        self.tau_lo = -np.asarray(self.limit, dtype=float)  # this tick's envelope [N m]
        self.tau_hi = np.asarray(self.limit, dtype=float).copy()

    def rows(self, robot: WheeledRobotModel, ref: Reference, C, lo, up) -> None:
        C[:, DV] = robot.M[FLOATING_BASE_NV:]
        np.negative(robot.G.reshape(NF, NV)[:, FLOATING_BASE_NV:].T, out=C[:, F])
        h_a = robot.h[FLOATING_BASE_NV:]
        self.tau_lo, self.tau_hi = torque_limits(robot.v[FLOATING_BASE_NV:], self.limit)
        np.subtract(self.tau_lo, h_a, out=lo)
        np.subtract(self.tau_hi, h_a, out=up)


@dataclass
class FrictionPyramid:
    """Per wheel ``|f_t| <= mu_p f_n``, ``|f_l| <= mu_p f_n`` (4 rows) and ``f_min <= f_n <=
    f_max`` (``0 <= f_n`` for wheels in swing): 5 rows per wheel, contact-frame forces.
    ``mu_p = mu / sqrt(2)``: the pyramid inscribed in the friction cone of coefficient ``mu``,
    so that no force it admits leaves the cone (the pyramid ``|f_t|, |f_l| <= mu f_n`` admits
    ``sqrt(2) mu f_n`` of tangential force at its corners, more than the ground gives). While
    skidding the tangential rows are inactive (the sliding-friction equalities fix those
    forces)."""

    mu: float
    f_min: float
    f_max: float
    name: str = "friction_cone"
    dim: int = 5 * NUM_LEGS

    def __post_init__(self) -> None:
        mu = self.mu / np.sqrt(2.0)
        block = np.array([[1, 0, -mu], [1, 0, mu], [0, 1, -mu], [0, 1, mu], [0, 0, 1]], dtype=float)
        self._C = np.zeros((self.dim, NF))
        for i in range(NUM_LEGS):  # constant rows, built once
            self._C[5 * i : 5 * i + 5, 3 * i : 3 * i + 3] = block
        self._lo = np.tile([-INF, 0.0, -INF, 0.0, self.f_min], NUM_LEGS)
        self._up = np.tile([0.0, INF, 0.0, INF, self.f_max], NUM_LEGS)
        self._fn_rows = 5 * np.arange(NUM_LEGS) + 4
        self._tangential_rows = np.flatnonzero(np.tile([1, 1, 1, 1, 0], NUM_LEGS))

    def constant_rows(self, C, lo, up) -> None:
        C[:, F] = self._C

    def rows(self, robot: WheeledRobotModel, ref: Reference, C, lo, up) -> None:
        lo[:] = self._lo
        up[:] = self._up
        lo[self._fn_rows] = np.where(ref.stance, self.f_min, 0.0)
        if ref.skid:  # sliding friction fixes f_t, f_l (RollingContact): drop their pyramid rows
            lo[self._tangential_rows] = -INF
            up[self._tangential_rows] = INF
