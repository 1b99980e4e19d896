"""QP safety filter for the policy's action, and a Controller wrapper that applies it.

The policy's action ``a (16,)`` (model order) maps to motor-law targets with
:func:`~atros_wbc.robot.actuation.action_to_targets`: legs ``q* = q0 + k a`` [rad], wheels
``dq* = k_w a`` [rad/s]. The filter returns the closest action in the weighted sense

    min_a  (a - a_pol)^T W (a - a_pol) + rho ||s||^2
    s.t.   lo <= a <= hi                                  (per-joint hard limits, below)
           |tilt_now + T (q*(a) - q)| <= tilt_max + s,  s >= 0     (optional, soft)

solved with a persistent, warm-started proxsuite dense QP. The per-joint bounds ``[lo, hi]``
(action units) intersect, in this priority order (a family that cannot be met together with the
ones before it is relaxed for that joint and reported in ``relaxed``):

1. ``position``: ``q_min + m <= q* <= q_max - m`` (legs; margin ``m`` a fraction of the range);
   ``wheel_speed``: ``|dq*| <= VELOCITY_LIMIT`` (wheels). Never relaxed.
2. ``barrier`` (legs with ``kp > 0``): held from when it starts acting, the target keeps the
   joint inside ``[q_min, q_max]`` for all future time, for every actuation delay in
   ``[0, max_delay]`` (below). Where no target in family 1 can (the state is beyond recovery in
   the model), the family is the best-effort target and ``barrier:<joint>`` is in ``relaxed``.
3. ``torque``: at the state where the new target starts acting (the previous target acting
   for ``d`` in ``{0, D/4, .., D}``, ``D = max_delay``, predicted by the per-joint model), the
   motor law stays inside the torque-speed envelope ``[tau_lo(dq), tau_hi(dq)]``
   (:func:`~atros_wbc.robot.actuation.torque_limits`): legs ``kp (q* - q) - kd dq``, wheels
   ``kd (dq* - dq)`` (the wheel model: ``I dq' = kd (dq*_prev - dq)``).
4. ``rate``: ``|a - a_prev| <= max_action_rate`` w.r.t. the previous filtered action.

Barrier (family 2). Per leg joint, the filter's model is the motor law with the drivers'
saturation, ``I q'' = clip(kp (q* - q) - kd dq, tau_lo(dq), tau_hi(dq))`` (``I``:
:data:`JOINT_INERTIA`). At ``t = 0`` the filter measures ``(q0, dq0)``; the previous target ``p``
acts until the new target ``u`` arrives at an unknown ``d`` in ``[0, D]`` and is then held. In the
linear (unsaturated) model the trajectory is, by superposition,

    q(t)   = q_p(t)   + G(t - d) (u - p)          G(s) = T(s) = 0 for s < 0 (not yet arrived)
    tau(t) = tau_p(t) + T(t - d) (u - p)          T = kp (1 - G) - kd G'

with ``q_p``, ``tau_p`` the response to ``p`` held from ``(q0, dq0)`` and ``G`` the unit step
response (closed form, :func:`free_response`). ``u`` is certified when, for every ``d`` in
``[0, D]``,

    q_min + delta <= q(t) <= q_max - delta   and   |tau(t)| <= tau_b      for all t >= 0,

``tau_b = min(torque_limit, tau_V)``: the braking torque the envelope gives at every speed
(braking is current-limited only). Why the linear model bounds the saturated one: for
``dq > 0``, ``tau_lo(dq) <= -tau_b``, so the envelope gives ``clip(L, tau_lo, tau_hi) <= L``
wherever the linear torque ``L`` is ``>= -tau_b`` (it can only cut motoring, never braking up to
``tau_b``), and mirrored for ``dq < 0``; on each half-swing the speed as a function of position
then obeys ``d(dq^2/2)/dq = tau/I`` with a smaller right-hand side, so the saturated joint is
never faster than the linear one at the same position and turns no further out; by induction
over the half-swings (the linear response from a turning point scales with it) every later
turning point stays inside the linear one's. Motoring saturation while the *previous* target
acts (during the delay) is outside this argument; the property tests check that case
numerically.

Evaluation: on the grid ``t_k = k h``, ``h = control_dt / barrier_substeps``, over ``D`` plus one
damped period ``2 pi / omega_d`` (after ``d`` the response is a damped oscillation about ``u``, so
its extremes over all ``t >= d`` lie in one period; the grid's last period is a safe tail). For
each ``t_k`` the worst ``d`` enters through the extremes ``S-(t_k) <= S+(t_k)`` of ``G`` (or ``T``)
over the window ``s in [t_k - D, t_k]`` (each row is linear in ``u - p``, so its worst ``d`` is an
extreme), precomputed at setup. Every row reads ``S (u - p) <= c(t_k)`` for ``S in {S-, S+}``:

    p + max_{S < 0} c / S  <=  u  <=  p + min_{S > 0} c / S,     and c >= 0 where S = 0,

an interval (a row with ``S = 0`` is the delay segment under ``p`` alone: if it fails, no ``u``
helps). Between grid points a trajectory exceeds its samples by at most ``a h^2 / 8`` with
``|q''| <= a = tau_b / I``; ``delta`` is that plus the window-sampling error
(``SafetyFilter.barrier_margin`` [rad]). The grid is aligned with the control period, so in the
model the previous target's continuation is sampled at the same instants one period later and
stays certified (the previous target remains admissible). After a reset the previous target is
taken as the measured pose (legs) and speed (wheels): the filter knows no earlier command.

Energy certificate (where the linear one is empty, e.g. when stopping needs saturated
braking): the saturated spring energy ``E = I dq^2 / 2 + P(q - u)``, ``P' = clip(kp e, -tau_b,
tau_b)``, never grows in the saturated model (any speed, envelope included; during the delay it
grows by at most ``P(q - u) - P(q - p)`` over the reachable positions). So the held target turns
the joint first within ``r = P^-1(E)`` of ``u`` (away from the speed's sign when that cannot
change during the delay, else on either side), then within ``F(r)`` on the other side, where
``F`` is the return swing from rest of the saturated model (a table simulated at setup, made an
upper bound), and every later turn within the earlier ones. Both conditions are monotone in
``u``: an interval, found by bracketing and bisection.

Best effort (no certified target in family 1, ``barrier:<joint>`` in ``relaxed``): moving into a
limit, the least braking that provably keeps the first turn in range, or where none does the
strongest braking in family 1 (the return swing is left to the next steps); with the speed's
sign unknown, the target minimizing the larger of the two energy bounds' excursions.

Ignored joints (``SafetyConfig.ignored``, from the policy metadata's ``action.ignored``: the
legged policy's braked wheels, whose action the runtime forces to 0): their output is the
policy's value (0 where it is not finite) whatever the other limits; they take no part in any
family, and :class:`SafeActionController` re-zeroes the policy's (and the config's) ignored
joints after filtering.

``tilt`` (optional, ``tilt_limit``): quasi-static prediction of the base roll and pitch if the
legs reach their targets on a level contact plane, ``tilt = tilt_now + T (q* - q)`` with ``T``
(2 x 12) from the hub-height Jacobians at the default pose (slopes of the plane through the four
wheel centres); soft, so the QP is always feasible.

Non-finite state or action never raises. The hold action is the previous safe action (or, after
a reset, the default pose with zero wheel speed). A non-finite action is replaced by the hold
action and filtered as usual; with a non-finite state the state-dependent limits cannot be
evaluated, so the output is the hold action limited to the state-independent bounds (family 1).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np
import proxsuite

from atros_wbc.baseline.dynamics import default_pose_joint_inertia
from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.robot.actuation import NO_LOAD_SPEED, action_to_targets, torque_limits
from atros_wbc.robot.constants import (
    ACTION_SCALE,
    ACTUATOR_NAMES,
    CONTROL_DT,
    DEFAULT_JOINT_POS,
    JOINT_RANGE,
    LEG_IDS,
    NUM_JOINTS,
    POLICY_KD,
    POLICY_KP,
    TORQUE_LIMIT,
    VELOCITY_LIMIT,
    VOLTAGE_STALL_TORQUE,
    WHEEL_MASK,
)
from atros_wbc.robot.state import quat_to_rpy

JOINT_INERTIA: np.ndarray = default_pose_joint_inertia()
"""Effective joint inertia of the per-joint model [kg m^2]: the diagonal of the fixed-base
joint-space inertia at the default pose (swing leg, armature included), from the whole-body
controller's Pinocchio model (:func:`~atros_wbc.baseline.dynamics.default_pose_joint_inertia`;
hip 0.173, thigh 0.151, calf 0.076, wheel 0.011)."""

FAMILIES: tuple[str, ...] = ("position", "barrier", "torque", "rate")
"""Per-joint constraint families in priority order (``wheel_speed`` is ``position`` for wheels)."""
ACTION_CLIP = 100.0
"""Finite actions are first clipped to +-ACTION_CLIP (action units, far outside every bound) so
the QP stays well scaled; the report's magnitude is measured from the clipped action."""
TORQUE_DELAY_SAMPLES = 5
"""Delays ``d`` at which the torque family is evaluated: ``D * i / 4``, ``i = 0..4``."""
WINDOW_SAMPLES = 41
"""Samples of each delay window ``[t_k - D, t_k]`` for the extremes of ``G`` and ``T`` (setup)."""
ENERGY_GRID = 24
ENERGY_BISECTIONS = 10
"""The energy certificate's interval: its ends bracketed on a grid of ``ENERGY_GRID`` targets
over family 1, then halved ``ENERGY_BISECTIONS`` times (to 1/(23 x 1024) of the box)."""
RETURN_SWING_SAMPLES = 2000
"""Deflections of the return-swing table (:func:`_return_swing_table`) over each joint's range."""
ZERO_ROW_TOLERANCE = 1e-9
"""Rows that do not depend on the target (``S = 0``) pass with ``c >= -1e-9`` [rad, N m], so
rounding does not decertify the previous target's own continuation."""


def _vec(x: np.ndarray | float) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, dtype=float), (NUM_JOINTS,)).copy()


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and model of the safety filter. Per-joint arrays are ``(16,)`` in model order."""

    kp: np.ndarray = field(default_factory=lambda: POLICY_KP.copy())  # N m/rad
    kd: np.ndarray = field(default_factory=lambda: POLICY_KD.copy())  # N m s/rad
    control_dt: float = CONTROL_DT  # s, the policy period (the target is held this long)
    torque_limit: np.ndarray = field(default_factory=lambda: TORQUE_LIMIT.copy())  # N m
    action_scale: np.ndarray = field(default_factory=lambda: ACTION_SCALE.copy())  # rad, rad/s
    default_joint_pos: np.ndarray = field(default_factory=lambda: DEFAULT_JOINT_POS.copy())  # rad
    wheel_speed_limit: np.ndarray = field(default_factory=lambda: VELOCITY_LIMIT.copy())  # rad/s
    position_margin: float = 0.05  # fraction of each leg joint's range kept free at both ends
    joint_inertia: np.ndarray = field(default_factory=lambda: JOINT_INERTIA.copy())  # kg m^2
    max_delay: float = 0.02  # s, actuation delay bound: the previous target acts up to this long
    barrier_substeps: int = 5  # barrier time samples per control period (h = control_dt / this)
    max_action_rate: float | None = 1.0  # action units per control period; None: off
    tilt_limit: float | None = None  # rad (roll and pitch); None: off
    tilt_penalty: float = 1e4  # rho, weight of the tilt slack
    weights: np.ndarray = field(default_factory=lambda: np.ones(NUM_JOINTS))  # W (diagonal)
    ignored: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS, dtype=bool))
    """Joints the policy does not command (its metadata's ``action.ignored``): passed through."""
    eps_abs: float = 1e-9  # QP accuracy [action units]
    tolerance: float = 1e-9  # an output this close to the action counts as unchanged

    def __post_init__(self) -> None:
        if self.control_dt <= 0:
            raise ValueError(f"SafetyConfig.control_dt must be > 0, got {self.control_dt}")
        if not 0.0 <= self.position_margin < 0.5:
            raise ValueError(
                f"SafetyConfig.position_margin must be in [0, 0.5), got {self.position_margin}"
            )
        if not (np.isfinite(self.max_delay) and 0.0 <= self.max_delay <= self.control_dt):
            raise ValueError(
                "SafetyConfig.max_delay must be in [0, control_dt] (one target in flight at a "
                f"time), got {self.max_delay}"
            )
        if isinstance(self.barrier_substeps, bool) or not isinstance(
            self.barrier_substeps, (int, np.integer)
        ):
            raise ValueError("SafetyConfig.barrier_substeps must be an integer")
        if not 1 <= self.barrier_substeps <= 100:
            raise ValueError(
                f"SafetyConfig.barrier_substeps must be in [1, 100], got {self.barrier_substeps}"
            )
        if self.max_action_rate is not None and self.max_action_rate <= 0:
            raise ValueError("SafetyConfig.max_action_rate must be > 0 or None")
        if self.tilt_limit is not None and not 0.0 < self.tilt_limit < np.pi / 2:
            raise ValueError(f"SafetyConfig.tilt_limit must be in (0, pi/2), got {self.tilt_limit}")
        names = ("kp", "kd", "torque_limit", "wheel_speed_limit", "joint_inertia", "weights")
        if np.asarray(self.default_joint_pos, dtype=float).shape != (NUM_JOINTS,):
            raise ValueError("SafetyConfig.default_joint_pos must have shape (16,)")
        if not np.all(np.asarray(self.action_scale, dtype=float) > 0):
            raise ValueError("SafetyConfig.action_scale must be positive")
        for name in (*names, "action_scale"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape not in ((), (NUM_JOINTS,)):
                raise ValueError(f"SafetyConfig.{name} must be a scalar or shape (16,)")
            if np.any(value < 0) or not np.all(np.isfinite(value)):
                raise ValueError(f"SafetyConfig.{name} must be finite and non-negative")
        if np.any(np.asarray(self.kp, dtype=float)[WHEEL_MASK] != 0):
            raise ValueError("SafetyConfig.kp must be 0 for the wheels (velocity-controlled)")
        if np.any(np.asarray(self.weights, dtype=float) <= 0):
            raise ValueError("SafetyConfig.weights must be positive")
        ignored = np.asarray(self.ignored)
        if ignored.shape != (NUM_JOINTS,) or ignored.dtype != bool:
            raise ValueError("SafetyConfig.ignored must be a boolean array of shape (16,)")

    @classmethod
    def for_policy(cls, policy, **overrides) -> SafetyConfig:
        """The filter's model of an exported policy (a ``PolicyRuntime``): its metadata's motor
        gains, torque limits, action scale, default pose, control period and ignored joints, so
        the filter bounds the motor law the policy was trained with (a legged policy's braked
        wheels: kd 5, not the rolling policy's 0.5, passed through untouched). ``overrides``:
        any field, these included."""
        fields = {
            "kp": policy.kp.copy(),
            "kd": policy.kd.copy(),
            "torque_limit": policy.torque_limit.copy(),
            "action_scale": policy.action_scale.copy(),
            "default_joint_pos": policy.default_pos.copy(),
            "control_dt": float(policy.control_dt),
        }
        if getattr(policy, "ignored", None) is not None:
            fields["ignored"] = np.asarray(policy.ignored, dtype=bool).copy()
        fields.update(overrides)
        return cls(**fields)


@dataclass(frozen=True)
class SafetyReport:
    """What the filter did at one step."""

    intervened: bool  # the output differs from the policy's action
    magnitude: float  # ||a_out - a_policy||_2 [action units] (0 for a non-finite policy action)
    active: tuple[str, ...]  # binding constraints, e.g. "torque:FR_calf", "tilt"
    solve_time: float  # s, wall time of the whole filter call
    relaxed: tuple[str, ...] = ()  # families given up for a joint ("barrier:J": uncertified)
    fallback: str | None = None  # "non_finite_state" or "non_finite_action"
    solver_failed: bool = False  # the QP did not report "solved" (output: the clipped input)


def joint_response(
    kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray, dt: float, substeps: int = 400
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact one-period response of ``I qdd = kp (q* - q) - kd dq`` with ``q*`` held for ``dt``:
    ``q(dt) = phi_q q + phi_v dq + gamma q*`` per joint (RK4 on the linear system). The filter
    no longer uses it (its barrier is :func:`free_response` over the whole future); kept as the
    reference of the earlier one-period barrier."""

    def rates(x: np.ndarray) -> np.ndarray:  # x (16, 3): responses to q0, dq0 and q*
        q, dq = x[..., 0], x[..., 1]
        return np.stack([dq, (-kp * q - kd * dq) / inertia, np.zeros_like(q)], axis=-1)

    responses = []
    for q0, dq0, target in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        x = np.zeros((NUM_JOINTS, 3))
        x[:, 0], x[:, 1] = q0, dq0
        h = dt / substeps
        for _ in range(substeps):  # setup only
            forced = np.zeros_like(x)
            forced[:, 1] = kp * target / inertia
            k1 = rates(x) + forced
            k2 = rates(x + 0.5 * h * k1) + forced
            k3 = rates(x + 0.5 * h * k2) + forced
            k4 = rates(x + h * k3) + forced
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        responses.append(x[:, 0].copy())
    return responses[0], responses[1], responses[2]


def free_response(
    kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form ``(phi2, phi2')`` of ``I e'' + kd e' + kp e = 0`` at times ``t`` [s]
    (broadcast against the per-joint ``kp`` [N m/rad], ``kd`` [N m s/rad], ``inertia``
    [kg m^2]): ``phi2`` is the response to ``e(0) = 0, e'(0) = 1``. With ``w2 = kp / I``,
    ``c = kd / I``: the response to ``e(0) = 1, e'(0) = 0`` is ``phi1 = phi2' + c phi2``,
    ``phi1' = -w2 phi2``; with target ``p`` held, ``q(t) = p + phi1 (q0 - p) + phi2 dq0`` and
    ``dq(t) = phi1' (q0 - p) + phi2' dq0``. Under-, critically and over-damped joints."""
    w2 = kp / inertia
    sigma = 0.5 * kd / inertia
    disc = sigma**2 - w2
    t = np.asarray(t, dtype=float)
    decay = np.exp(-sigma * t)
    omega = np.sqrt(np.abs(disc))
    wt = omega * t
    safe = np.where(omega > 0, omega, 1.0)
    under = disc < -1e-12 * w2
    over = disc > 1e-12 * w2
    sin_term = np.where(under, np.sin(wt), np.where(over, np.sinh(np.minimum(wt, 700.0)), wt))
    cos_term = np.where(under, np.cos(wt), np.where(over, np.cosh(np.minimum(wt, 700.0)), 1.0))
    s_over_w = np.where(under | over, sin_term / safe, t)
    phi2 = decay * s_over_w
    dphi2 = decay * (cos_term - sigma * s_over_w)
    return phi2, dphi2


def _period(kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Span [s] after a target change within which the free response takes its extremes: one
    damped period ``2 pi / omega_d``; for a non-oscillating joint ten of its slowest time
    constants (it has at most one extremum; the tail is then below 5e-5 of the start)."""
    w2, sigma = kp / inertia, 0.5 * kd / inertia
    disc = sigma**2 - w2
    omega = np.sqrt(np.maximum(-disc, 0.0))
    slow = sigma - np.sqrt(np.maximum(disc, 0.0))
    return np.where(disc < 0, 2 * np.pi / np.maximum(omega, 1e-9), 10.0 / np.maximum(slow, 1e-9))


class _TiltModel:
    """``T (2, 12)``: change of base (roll, pitch) per leg-joint change, quasi-static, from the
    slopes of the least-squares plane through the four hubs (base frame, default pose)."""

    def __init__(self) -> None:
        import pinocchio as pin

        from atros_wbc.robot.constants import WHEEL_BODY_NAMES
        from atros_wbc.robot.model import load_pinocchio_model

        model = load_pinocchio_model()
        data = model.createData()
        q = pin.neutral(model)
        q[7:] = DEFAULT_JOINT_POS
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        xy, Jz = [], []
        for name in WHEEL_BODY_NAMES:
            fid = model.getFrameId(name)
            xy.append(data.oMf[fid].translation[:2])
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            Jz.append(J[2, 6:])
        X = np.column_stack([np.ones(4), np.asarray(xy)])  # z = c + s_x x + s_y y
        P = np.linalg.pinv(X)[1:]  # (2, 4): hub heights -> slopes (s_x, s_y)
        slopes = P @ np.asarray(Jz)  # (2, 16)
        # hubs lower at +y (s_y < 0) roll the base positive; lower at the front pitch it up
        self.T = np.vstack([-slopes[1], slopes[0]])[:, LEG_IDS]


class _Barrier:
    """The barrier's precomputed rows (module docstring) for the joints ``ids`` (legs with
    ``kp > 0``). Rows ``r``: 0 ``q <= q_max - delta``, 1 ``-q <= -(q_min + delta)``, 2 ``tau <=
    tau_b``, 3 ``-tau <= tau_b``; each ``y_r(t_k) + S (u - p) <= b_r`` with ``y_r = Cq q0 + Cv dq0
    + Cp p`` and ``S`` in the window extremes ``[S-, S+]``. Stored joint-major, ``(n, 4 K)``
    (and ``(n, 2, 4 K)`` for ``S``), so that every reduction runs along contiguous memory."""

    def __init__(self, cfg: SafetyConfig, ids: np.ndarray, box: tuple[np.ndarray, np.ndarray]):
        self.ids = ids
        kp, kd = _vec(cfg.kp)[ids], _vec(cfg.kd)[ids]
        inertia = np.maximum(_vec(cfg.joint_inertia)[ids], 1e-6)
        D = float(cfg.max_delay)
        h = cfg.control_dt / cfg.barrier_substeps
        span = D + _period(kp, kd, inertia)
        K = int(np.ceil(span.max() / h)) + 1
        t = h * np.arange(K)[:, None]  # (K, 1), aligned with the control period
        self.times = t[:, 0]
        w2, c = kp / inertia, kd / inertia
        phi2, dphi2 = free_response(kp, kd, inertia, t)
        phi1, dphi1 = dphi2 + c * phi2, -w2 * phi2
        # the response to (q0, dq0, p) with p held: q = Aq q0 + Bq dq0 + Gq p, and tau
        Aq, Bq, Gq = phi1, phi2, 1.0 - phi1
        Av, Bv, Gv = dphi1, dphi2, -dphi1
        At, Bt, Gt = -kp * Aq - kd * Av, -kp * Bq - kd * Bv, kp - kp * Gq - kd * Gv
        self.cq = np.stack([Aq, -Aq, At, -At])
        self.cv = np.stack([Bq, -Bq, Bt, -Bt])
        self.cp = np.stack([Gq, -Gq, Gt, -Gt])
        # the step response G and its torque T over each delay window [t_k - D, t_k]
        n_w = WINDOW_SAMPLES if D > 0 else 1
        s = t[:, :, None] - D * np.linspace(0.0, 1.0, n_w)[None, :, None]  # (K, n_w, 1)
        arrived = s >= 0.0
        p2, dp2 = free_response(kp, kd, inertia, np.maximum(s, 0.0))
        G = np.where(arrived, 1.0 - (dp2 + c * p2), 0.0)  # 1 - phi1
        T = np.where(arrived, kp * (dp2 + c * p2) - kd * w2 * p2, 0.0)  # kp phi1 - kd G'
        g_hi, g_lo = G.max(axis=1), G.min(axis=1)
        t_hi, t_lo = T.max(axis=1), T.min(axis=1)
        if D > 0:  # s = 0 in the window: both "not yet" (G = T = 0) and "just arrived" (T = kp)
            at_zero = (t[:, 0] <= D)[:, None]
            g_hi, g_lo = (
                np.where(at_zero, np.maximum(g_hi, 0.0), g_hi),
                np.where(at_zero, np.minimum(g_lo, 0.0), g_lo),
            )
            t_hi = np.where(at_zero, np.maximum(t_hi, np.maximum(kp, 0.0)), t_hi)
            t_lo = np.where(at_zero, np.minimum(t_lo, 0.0), t_lo)
        s_hi = np.stack([g_hi, -g_lo, t_hi, -t_lo])  # extremes of each row's coefficient
        s_lo = np.stack([g_lo, -g_hi, t_lo, -t_hi])
        S = np.stack([s_lo, s_hi])  # (2, 4, K, n)
        tiny = 1e-12 * np.maximum(np.abs(S).max(axis=(0, 2), keepdims=True), 1e-12)
        S = np.where(np.abs(S) <= tiny, 0.0, S)
        n = ids.size

        def joint_major(x: np.ndarray) -> np.ndarray:  # (..., K, n) -> (n, ... K)
            return np.ascontiguousarray(np.moveaxis(x, -1, 0)).reshape(n, *x.shape[:-3], -1)

        inv = np.where(S != 0.0, 1.0 / np.where(S != 0.0, S, 1.0), 0.0)
        self.inv = joint_major(inv)  # (n, 2, 4 K)
        self.pad_hi = joint_major(np.where(S > 0.0, 0.0, np.inf)).reshape(n, -1)
        self.pad_lo = joint_major(np.where(S < 0.0, 0.0, -np.inf)).reshape(n, -1)
        self.pad_zero = joint_major(np.where((S == 0.0).any(axis=0), 0.0, np.inf))  # (n, 4 K)
        coef = (joint_major(self.cq), joint_major(self.cv), joint_major(self.cp))
        self.coef = np.ascontiguousarray(np.stack(coef, axis=-1))  # (n, 4 K, 3)
        del self.cq, self.cv, self.cp
        # bounds: range less the sampling margin, and the braking torque of the envelope
        tau_b = np.minimum(_vec(cfg.torque_limit)[ids], VOLTAGE_STALL_TORQUE[ids])
        q_lo, q_hi = JOINT_RANGE[ids, 0], JOINT_RANGE[ids, 1]
        width = box[1][ids] - box[0][ids]  # the largest |u - p| inside family 1
        window_step = D / max(n_w - 1, 1)
        self.margin = 1.05 * (tau_b / inertia) * h**2 / 8 + 1.05 * w2 * window_step**2 / 8 * width
        self.margin = self.margin + 1e-9
        b = np.stack([q_hi - self.margin, -(q_lo + self.margin), tau_b, tau_b])  # (4, n)
        self.b = np.repeat(b.T, K, axis=1)  # (n, 4 K)
        self.tau_b = tau_b

    def rows(self, q0: np.ndarray, dq0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``c = b - y`` ``(n, 4 K)`` at joint state ``q0``, ``dq0`` (n,), previous target ``p``."""
        x = np.stack([q0, dq0, p], axis=1)[:, :, None]  # (n, 3, 1)
        return self.b - np.matmul(self.coef, x)[..., 0]

    def intervals(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The admissible ``x = u - p`` ``[x_lo, x_hi]`` (n,) over all rows, and whether the rows
        that do not depend on ``x`` hold (n,)."""
        ratio = (self.inv * c[:, None, :]).reshape(c.shape[0], -1)  # (n, 8 K)
        x_hi = (ratio + self.pad_hi).min(axis=1)
        x_lo = (ratio + self.pad_lo).max(axis=1)
        ok = (c + self.pad_zero).min(axis=1) >= -ZERO_ROW_TOLERANCE
        return x_lo, x_hi, ok


@functools.lru_cache(maxsize=16)
def _return_swing_table(
    kp: float,
    kd: float,
    inertia: float,
    tau_limit: float,
    no_load: float,
    stall: float,
    x_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, F)``: released at rest ``x`` [rad] from its held target, the joint of the
    saturated model (the envelope of :func:`torque_limits` with these constants) next turns at
    ``-F(x)`` [rad]. Simulated once per joint model (RK4, 1 ms, 2000 deflections up to
    ``x_max``); cached."""
    x = np.linspace(0.0, x_max, RETURN_SWING_SAMPLES)
    q, v = x.copy(), np.zeros_like(x)
    lowest = q.copy()
    moving, turned = np.zeros(x.size, bool), x <= 0.0
    h = 1e-3

    def acc(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        hi = np.clip(stall * (1.0 - v / no_load), -tau_limit, tau_limit)
        lo = np.clip(-stall * (1.0 + v / no_load), -tau_limit, tau_limit)
        return np.clip(-kp * q - kd * v, lo, hi) / inertia

    for _ in range(20_000):  # 20 s of model time at most; a swing takes well under 1 s
        k1q, k1v = v, acc(q, v)
        k2q, k2v = v + 0.5 * h * k1v, acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
        k3q, k3v = v + 0.5 * h * k2v, acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
        k4q, k4v = v + h * k3v, acc(q + h * k3q, v + h * k3v)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        turned |= moving & (v >= 0.0)
        moving |= v < 0.0
        lowest = np.where(turned, lowest, np.minimum(lowest, q))
        if turned.all():
            break
    return x, np.maximum(-lowest, 0.0)


_SAT_PARAMS = ("kp", "inertia", "tau_b", "e_s", "accel", "upper", "lower", "table_x0")
_SAT_PARAMS = (*_SAT_PARAMS, "table_step")


class _SaturatedBarrier:
    """The energy certificate of the barrier for the joints ``ids`` (module docstring): the
    saturated spring energy ``E = I dq^2 / 2 + P(q - u)``, ``P' = clip(kp e, -tau_b, tau_b)``,
    never grows in the saturated model (for any speed, envelope included), so held ``u`` turns
    first within ``r = P^-1(E)`` of it and then within ``F(r)`` on the other side (the
    return-swing table, made non-decreasing with slope <= 1 and shifted up one sample: an upper
    bound), every later turn within the earlier ones. Over the delay ``E`` w.r.t. ``u`` grows by
    at most ``P(q - u) - P(q - p)`` (monotone in ``q``) at the ends of the reachable range
    ``q0 + dq0 t +- a t^2 / 2``, ``a = torque_limit / I``; the first turn is away from the
    direction of the speed when that cannot change sign during the delay."""

    def __init__(self, cfg: SafetyConfig, ids: np.ndarray, margin: np.ndarray) -> None:
        self.ids = ids
        self.kp, kd = _vec(cfg.kp)[ids], _vec(cfg.kd)[ids]
        self.inertia = np.maximum(_vec(cfg.joint_inertia)[ids], 1e-6)
        tau = _vec(cfg.torque_limit)[ids]
        self.tau_b = np.minimum(tau, VOLTAGE_STALL_TORQUE[ids])
        self.e_s = self.tau_b / self.kp  # deflection [rad] where the spring torque saturates
        self.accel = tau / self.inertia  # rad/s^2, no torque exceeds the current limit
        self.delay = float(cfg.max_delay)
        q_lo, q_hi = JOINT_RANGE[ids, 0], JOINT_RANGE[ids, 1]
        self.upper, self.lower = q_hi - margin, q_lo + margin
        width = q_hi - q_lo
        self.table_x, self.table_f = [], []
        for k, j in enumerate(ids):
            x, f = _return_swing_table(
                float(self.kp[k]), float(kd[k]), float(self.inertia[k]), float(tau[k]),
                float(NO_LOAD_SPEED[j]), float(VOLTAGE_STALL_TORQUE[j]), float(width[k]),
            )  # fmt: skip
            f = np.minimum(f, x)  # the energy bound holds exactly
            g = np.minimum.accumulate((x - f)[::-1])[::-1]  # x - F made non-decreasing
            f = np.maximum.accumulate(x - g)  # non-decreasing, slope <= 1
            step = x[1] - x[0]
            self.table_x.append(x - step)  # F(x) <= F_hat(x + one sample)
            self.table_f.append(f + 1e-4)  # RK4 and event-sampling error, generously
        self.table_f = np.array(self.table_f)  # (n, samples), uniform in x per joint
        self.table_x0 = np.array([x[0] for x in self.table_x])
        self.table_step = np.array([x[1] - x[0] for x in self.table_x])
        self.table_row = np.arange(ids.size) * self.table_f.shape[1]

    @staticmethod
    def _energy(e: np.ndarray, ctx: dict[str, np.ndarray]) -> np.ndarray:
        a, kp, tau_b, e_s = np.abs(e), ctx["kp"], ctx["tau_b"], ctx["e_s"]
        return np.where(a <= e_s, 0.5 * kp * a**2, tau_b * a - 0.5 * tau_b * e_s)

    @staticmethod
    def _radius(energy: np.ndarray, ctx: dict[str, np.ndarray]) -> np.ndarray:
        knee = 0.5 * ctx["tau_b"] * ctx["e_s"]
        quad = np.sqrt(2.0 * np.maximum(energy, 0.0) / ctx["kp"])
        return np.where(energy <= knee, quad, (energy + knee) / ctx["tau_b"])

    @staticmethod
    def _swing(r: np.ndarray, ctx: dict[str, np.ndarray]) -> np.ndarray:
        """The table's bound ``F(r)`` (linear between samples, slope 1 past its end), per
        joint (``r`` (..., n))."""
        step, table = ctx["table_step"], ctx["f"]
        pos = (r - ctx["table_x0"]) / step
        n = table.shape[1]
        k = np.clip(np.floor(pos), 0, n - 2).astype(np.intp)
        frac = np.clip(pos - k, 0.0, None)
        flat = k + ctx["row"]
        f0, f1 = table.ravel()[flat], table.ravel()[flat + 1]
        slope = np.where(pos > n - 1, 1.0, (f1 - f0) / step)
        return np.maximum(f0 + frac * step * slope, f0)

    def setup(
        self, q0: np.ndarray, dq0: np.ndarray, p: np.ndarray, sub: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The target-independent part for the joints ``sub`` (indices into ``ids``) at joint
        state ``q0``, ``dq0`` (n,) with previous target ``p``: the reachable range over the
        delay and the energy it leaves."""
        q0, dq0, p = q0[sub], dq0[sub], p[sub]
        ctx = {name: getattr(self, name)[sub] for name in _SAT_PARAMS}
        ctx["row"] = np.arange(sub.size) * self.table_f.shape[1]
        ctx["f"] = self.table_f[sub]
        D, a, inertia = self.delay, ctx["accel"], ctx["inertia"]
        e_p = 0.5 * inertia * dq0**2 + self._energy(q0 - p, ctx)
        reach = D * np.sqrt(2.0 * e_p / inertia)
        q_a = q0 + np.maximum(np.minimum(0.0, dq0 * D - 0.5 * a * D**2), -reach)
        q_b = q0 + np.minimum(np.maximum(0.0, dq0 * D + 0.5 * a * D**2), reach)
        ctx["q_a"], ctx["q_b"] = q_a, q_b
        ctx["k_a"] = np.maximum(e_p - self._energy(q_a - p, ctx), 0.0)
        ctx["k_b"] = np.maximum(e_p - self._energy(q_b - p, ctx), 0.0)
        ctx["dir"] = np.where(dq0 - a * D > 0.0, 1.0, np.where(dq0 + a * D < 0.0, -1.0, 0.0))
        ctx["in"] = (q_b <= ctx["upper"]) & (q_a >= ctx["lower"])  # the delay segment itself
        return ctx

    def violations(self, ctx: dict[str, np.ndarray], u: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(A, B)`` [rad] at targets ``u`` (..., n): the bound of the highest excursion above
        ``q_max - delta`` (non-decreasing in ``u``) and of the lowest below ``q_min + delta``
        (non-increasing). ``u`` is certified where both are ``<= 0`` (and ``ctx["in"]``)."""
        energy = np.maximum(
            ctx["k_a"] + self._energy(ctx["q_a"] - u, ctx),
            ctx["k_b"] + self._energy(ctx["q_b"] - u, ctx),
        )
        r = self._radius(energy, ctx)
        f = self._swing(r, ctx)
        d = ctx["dir"]
        up = np.where(d >= 0.0, r, f)
        down = np.where(d <= 0.0, r, f)
        return u + up - ctx["upper"], ctx["lower"] - (u - down)

    def interval(
        self, ctx: dict[str, np.ndarray], lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Within ``[lo, hi]`` (n,): the certified targets ``[u_lo, u_hi]`` (empty where
        ``u_lo > u_hi``) and the best effort ``u*``. Moving up (down) into the first turn: the
        least braking that still keeps the first turn in range (the largest ``u`` with
        ``A <= 0``; mirrored), or where none does the strongest (``u = lo``; ``hi``); speed
        sign unknown: the ``u`` minimizing ``max(A, B)``. A grid of :data:`ENERGY_GRID` targets
        brackets each, bisection refines it (:data:`ENERGY_BISECTIONS` halvings), keeping the
        certified side."""
        m = ENERGY_GRID
        grid = lo + (hi - lo) * np.linspace(0.0, 1.0, m)[:, None]  # (m, n)
        a, b = self.violations(ctx, grid)
        cols = np.arange(lo.size)
        k_a = np.clip((a <= 0.0).sum(axis=0) - 1, 0, m - 2)  # A <= 0 on a prefix
        k_b = np.clip(m - (b <= 0.0).sum(axis=0) - 1, 0, m - 2)  # B <= 0 on a suffix
        k_c = np.clip((a < b).sum(axis=0) - 1, 0, m - 2)  # A - B non-decreasing
        left = np.stack([grid[k_a, cols], grid[k_b, cols], grid[k_c, cols]])
        right = np.stack([grid[k_a + 1, cols], grid[k_b + 1, cols], grid[k_c + 1, cols]])
        for _ in range(ENERGY_BISECTIONS):
            mid = 0.5 * (left + right)
            va, vb = self.violations(ctx, mid)
            go_right = np.stack([va[0] <= 0.0, vb[1] > 0.0, va[2] < vb[2]])
            left = np.where(go_right, mid, left)
            right = np.where(go_right, right, mid)
        a_ok, b_ok = a[0] <= 0.0, b[-1] <= 0.0  # some target keeps that side
        u_hi = np.where(a_ok, np.where(a[-1] <= 0.0, hi, left[0]), -np.inf)
        u_lo = np.where(b_ok, np.where(b[0] <= 0.0, lo, right[1]), np.inf)
        d = ctx["dir"]
        best = np.where(
            d > 0.0,
            np.where(a_ok, u_hi, lo),
            np.where(d < 0.0, np.where(b_ok, u_lo, hi), 0.5 * (left[2] + right[2])),
        )
        empty = ~ctx["in"]
        u_lo, u_hi = np.where(empty, np.inf, u_lo), np.where(empty, -np.inf, u_hi)
        return u_lo, u_hi, np.clip(best, lo, hi)


class SafetyFilter:
    """Filters policy actions (see the module docstring for the QP and the constraints).

    Args:
        config: limits and model (:class:`SafetyConfig`).

    ``filter(state, action) -> (safe_action (16,), SafetyReport)``; ``reset(state)`` clears the
    previous action (the rate bound is inactive on the first step after a reset, and the
    barrier takes the measured pose as the target acting during the delay).
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = cfg = SafetyConfig() if config is None else config
        self.kp, self.kd = _vec(cfg.kp), _vec(cfg.kd)
        self.scale = _vec(cfg.action_scale)
        self.default_pos = q0 = _vec(cfg.default_joint_pos)
        self.ignored = np.asarray(cfg.ignored, dtype=bool).copy()
        self._tau = _vec(cfg.torque_limit)
        legs = ~WHEEL_MASK
        self._legs = legs
        self._inertia = np.maximum(_vec(cfg.joint_inertia), 1e-6)
        # family 1: fixed box, in target units (rad, rad/s) and in action units
        lo_q, hi_q = JOINT_RANGE[:, 0].copy(), JOINT_RANGE[:, 1].copy()
        margin = cfg.position_margin * np.where(legs, hi_q - lo_q, 0.0)
        box_lo = np.where(legs, lo_q + margin, -_vec(cfg.wheel_speed_limit))
        box_hi = np.where(legs, hi_q - margin, _vec(cfg.wheel_speed_limit))
        self._box_target = (box_lo, box_hi)
        self.box_lo = (box_lo - np.where(legs, q0, 0.0)) / self.scale
        self.box_hi = (box_hi - np.where(legs, q0, 0.0)) / self.scale
        # family 2: the barrier of the legs that have a position gain
        self._bar_ids = np.flatnonzero(legs & (self.kp > 0))
        self._barrier = _Barrier(cfg, self._bar_ids, self._box_target)
        self._bar_box = (box_lo[self._bar_ids], box_hi[self._bar_ids])
        self._bar_base = q0[self._bar_ids]
        self._bar_inv_scale = 1.0 / self.scale[self._bar_ids]
        self._unbounded = (np.full(NUM_JOINTS, -np.inf), np.full(NUM_JOINTS, np.inf))
        self._saturated = _SaturatedBarrier(cfg, self._bar_ids, np.full(self._bar_ids.size, 1e-9))
        self.barrier_margin = np.zeros(NUM_JOINTS)
        """``delta`` [rad] per joint (module docstring): the range the barrier samples keep."""
        self.barrier_margin[self._bar_ids] = self._barrier.margin
        # family 3: states where the new target starts acting, d = D i / 4 (or d = 0)
        n_d = TORQUE_DELAY_SAMPLES if cfg.max_delay > 0 else 1
        d = np.linspace(0.0, cfg.max_delay, n_d)[:, None]
        kp_on = legs & (self.kp > 0)
        phi2, dphi2 = free_response(
            np.where(kp_on, self.kp, 0.0), self.kd, self._inertia, np.broadcast_to(d, (n_d, 16))
        )
        w2, c = np.where(kp_on, self.kp, 0.0) / self._inertia, self.kd / self._inertia
        phi1 = dphi2 + c * phi2
        # legs: q = p + phi1 (q0 - p) + phi2 dq0, dq = -w2 phi2 (q0 - p) + phi2' dq0; wheels
        # (kp = 0): dq = p + (dq0 - p) exp(-kd d / I)
        decay = np.exp(-c * d)
        zeros = np.zeros_like(phi1)
        # start speed v_d = Vq q + Vv dq + Vp p and z = Zq q + Zv dq + Zp p with the motor law
        # in the envelope iff  z + g tau_lo(v_d) <= target <= z + g tau_hi(v_d)
        # (legs: z = q_d + kd v_d / kp, g = 1 / kp; wheels: z = v_d, g = 1 / kd)
        vq = np.where(kp_on, -w2 * phi2, 0.0)
        vv = np.where(kp_on, dphi2, np.where(legs, 1.0, decay))
        vp = np.where(kp_on, w2 * phi2, np.where(legs, 0.0, 1.0 - decay))
        ratio = np.where(kp_on, self.kd / np.where(kp_on, self.kp, 1.0), 0.0)
        self._kd_on = (self.kd > 0) & ~legs
        z = (
            np.where(kp_on, phi1, zeros) + ratio * vq + np.where(legs, 0.0, vq),
            np.where(kp_on, phi2, zeros) + ratio * vv + np.where(legs, 0.0, vv),
            np.where(kp_on, 1.0 - phi1, zeros) + ratio * vp + np.where(legs, 0.0, vp),
        )
        self._pred = np.stack([np.stack([vq, vv, vp]), np.stack(z)])  # (2, 3, n_d, 16)
        gain = np.where(kp_on, 1.0 / np.where(kp_on, self.kp, 1.0), 0.0)
        self._gain = np.where(self._kd_on, 1.0 / np.where(self._kd_on, self.kd, 1.0), gain)
        free = ~(kp_on | self._kd_on)  # no gain: the target sets no torque
        base = np.where(legs, q0, 0.0)
        self._torque_offset = (  # action = u / scale - base / scale, -inf/inf where free
            np.where(free, -np.inf, -base / self.scale),
            np.where(free, np.inf, -base / self.scale),
        )
        self.hold_action = np.zeros(NUM_JOINTS)  # default pose, wheels at zero speed
        self._tilt = _TiltModel() if cfg.tilt_limit is not None else None
        self._n_slack = 2 if self._tilt is not None else 0
        self._build_qp()
        self.prev: np.ndarray | None = None
        self.last_report: SafetyReport | None = None

    # ------------------------------------------------------------------------------------------
    def _build_qp(self) -> None:
        cfg, ns = self.config, self._n_slack
        n = NUM_JOINTS + ns
        self._H = np.zeros((n, n))
        self._H[:NUM_JOINTS, :NUM_JOINTS] = np.diag(2.0 * _vec(cfg.weights))
        self._g = np.zeros(n)
        self._lbox, self._ubox = np.zeros(n), np.zeros(n)
        if ns:
            self._H[NUM_JOINTS:, NUM_JOINTS:] = 2.0 * cfg.tilt_penalty * np.eye(ns)
            self._lbox[NUM_JOINTS:], self._ubox[NUM_JOINTS:] = 0.0, 1e20
            self._C = np.zeros((2 * ns, n))
            TS = self._tilt.T * self.scale[LEG_IDS]  # per unit action of the leg joints
            self._C[:ns, LEG_IDS] = TS
            self._C[ns:, LEG_IDS] = TS
            self._C[:ns, NUM_JOINTS:] = -np.eye(ns)  # T a - s <= upper
            self._C[ns:, NUM_JOINTS:] = np.eye(ns)  # T a + s >= lower
            self._cl, self._cu = np.full(2 * ns, -1e20), np.full(2 * ns, 1e20)
            n_in = 2 * ns
        else:
            self._C = self._cl = self._cu = None
            n_in = 0
        self.qp = proxsuite.proxqp.dense.QP(n, 0, n_in, box_constraints=True)
        self.qp.settings.eps_abs = cfg.eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 200
        self.qp.settings.verbose = False
        # without the duality-gap test a warm start whose active bound moved away passes the
        # primal/dual residual checks at iteration 0 and returns the stale solution
        self.qp.settings.check_duality_gap = True
        self.qp.settings.eps_duality_gap_abs = cfg.eps_abs
        self.qp.settings.eps_duality_gap_rel = 0.0
        self.qp.settings.initial_guess = (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        )
        self._qp_ready = False
        self._solver_failed = False

    def reset(self, state: RobotState | None = None) -> None:
        """Forget the previous action (the rate bound restarts) and the solver's warm start."""
        self.prev = None
        self.last_report = None
        self._qp_ready = False

    # ------------------------------------------------------------------------------------------
    def previous_targets(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Targets ``(16,)`` acting during the delay: those of the previous filtered action
        (leg positions [rad], wheel speeds [rad/s]); after a reset the measured ``q``, ``dq``."""
        if self.prev is None:
            return np.where(self._legs, q, dq)
        return self._targets(self.prev)

    def _targets(self, a: np.ndarray) -> np.ndarray:
        return np.where(self._legs, self.default_pos, 0.0) + self.scale * a

    def _barrier_family(
        self, q: np.ndarray, dq: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Family 2 ``(lo, hi)`` [action units] and the joints left uncertified (best effort):
        the linear certificate's interval (exact) where it is not empty, else the energy
        certificate's, else the energy certificate's least-violation target (a point)."""
        lo, hi = self._unbounded[0].copy(), self._unbounded[1].copy()
        ids, bar = self._bar_ids, self._barrier
        if ids.size == 0:
            return lo, hi, []
        pj = p[ids]
        c = bar.rows(q[ids], dq[ids], pj)
        x_lo, x_hi, ok = bar.intervals(c)
        box_lo, box_hi = self._bar_box
        f_lo = np.maximum(pj + x_lo, box_lo)
        f_hi = np.minimum(pj + x_hi, box_hi)
        certified = ok & (f_lo <= f_hi)
        if not certified.all():
            need = np.flatnonzero(~certified)
            sat = self._saturated
            ctx = sat.setup(q[ids], dq[ids], pj, need)
            s_lo, s_hi, best = sat.interval(ctx, box_lo[need], box_hi[need])
            energy = s_lo <= s_hi
            certified[need] = energy
            f_lo[need] = np.where(energy, s_lo, best)
            f_hi[need] = np.where(energy, s_hi, best)
        lo[ids] = (f_lo - self._bar_base) * self._bar_inv_scale
        hi[ids] = (f_hi - self._bar_base) * self._bar_inv_scale
        return lo, hi, [] if certified.all() else [int(j) for j in ids[~certified]]

    def _torque_family(
        self, q: np.ndarray, dq: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Family 3 ``(lo, hi)`` [action units]: the envelope at each predicted start state."""
        v_d, z = np.einsum("rkdj,kj->rdj", self._pred, np.stack([q, dq, p]))  # (n_d, 16) each
        t_lo, t_hi = torque_limits(v_d, self._tau)
        u_lo = (z + self._gain * t_lo).max(axis=0)
        u_hi = (z + self._gain * t_hi).min(axis=0)
        if np.any(u_lo > u_hi):  # the start states disagree: their middle
            bad, mid = u_lo > u_hi, 0.5 * (u_lo + u_hi)
            u_lo, u_hi = np.where(bad, mid, u_lo), np.where(bad, mid, u_hi)
        return u_lo / self.scale + self._torque_offset[0], u_hi / self.scale + self._torque_offset[
            1
        ]

    def bounds(
        self, q: np.ndarray, dq: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]], tuple[str, ...]]:
        """Per-joint action bounds ``(lo, hi)`` at joint state ``q``, ``dq`` (16,) with the
        previous filtered action acting during the delay, each family's own interval (action
        units) and the ``family:joint`` pairs relaxed (``barrier:J``: no certified target, the
        family is the best-effort target). Ignored joints are left unbounded here."""
        cfg = self.config
        p = self.previous_targets(q, dq)
        b_lo, b_hi, uncertified = self._barrier_family(q, dq, p)
        fam: dict[str, tuple[np.ndarray, np.ndarray]] = {
            "position": (self.box_lo, self.box_hi),
            "barrier": (b_lo, b_hi),
            "torque": self._torque_family(q, dq, p),
        }
        if cfg.max_action_rate is not None and self.prev is not None:
            fam["rate"] = (self.prev - cfg.max_action_rate, self.prev + cfg.max_action_rate)
        lo, hi = self.box_lo.copy(), self.box_hi.copy()
        free = self.ignored
        relaxed: list[str] = [f"barrier:{ACTUATOR_NAMES[j]}" for j in uncertified if not free[j]]
        for name in FAMILIES[1:]:
            if name not in fam:
                continue
            f_lo, f_hi = fam[name]
            new_lo, new_hi = np.maximum(lo, f_lo), np.minimum(hi, f_hi)
            bad = new_lo > new_hi
            if bad.any():  # relax this family for those joints: go to its nearest point
                nearest = np.where(f_hi < lo, lo, hi)
                new_lo = np.where(bad, nearest, new_lo)
                new_hi = np.where(bad, nearest, new_hi)
                relaxed += [f"{name}:{ACTUATOR_NAMES[j]}" for j in np.flatnonzero(bad & ~free)]
            lo, hi = new_lo, new_hi
        lo, hi = np.where(free, -np.inf, lo), np.where(free, np.inf, hi)
        return lo, hi, fam, tuple(relaxed)

    def _pass_through(self, out: np.ndarray, value: np.ndarray) -> np.ndarray:
        """``out`` with the ignored joints at ``value`` (the policy's, see :meth:`filter`)."""
        return np.where(self.ignored, value, out) if self.ignored.any() else out

    def filter(self, state: RobotState, action: np.ndarray) -> tuple[np.ndarray, SafetyReport]:
        """The safe action (16,) for ``action`` (16,) at ``state``, and the step's report."""
        start = time.perf_counter()
        raw = np.asarray(action, dtype=float)
        if raw.shape != (NUM_JOINTS,):
            raise ValueError(f"action must have shape (16,), got {raw.shape}")
        hold = self.hold_action if self.prev is None else self.prev
        q, dq = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
        quat = np.asarray(state.quat, dtype=float)
        state_ok = np.isfinite(q).all() and np.isfinite(dq).all()
        if self._tilt is not None:
            state_ok = state_ok and np.isfinite(quat).all() and np.linalg.norm(quat) > 0.5
        action_ok = bool(np.isfinite(raw).all())
        # keep the QP well scaled; the bounds are far inside this anyway
        action = np.clip(raw, -ACTION_CLIP, ACTION_CLIP) if action_ok else raw
        # the ignored joints' output: the policy's value (clipped as above; 0 if not finite)
        passed = np.where(np.isfinite(raw), np.clip(raw, -ACTION_CLIP, ACTION_CLIP), 0.0)
        if not state_ok:
            out = self._pass_through(np.clip(hold, self.box_lo, self.box_hi), passed)
            policy = action if action_ok else None
            return self._finish(out, policy, start, ("hold",), "non_finite_state", ())
        nominal = self._pass_through(action if action_ok else hold, passed)
        lo, hi, fam, relaxed = self.bounds(q, dq)
        lo, hi = np.where(self.ignored, nominal, lo), np.where(self.ignored, nominal, hi)
        tilt_rows = self._tilt_rows(q, quat) if self._tilt is not None else None
        tol = self.config.tolerance
        inside = bool(np.all((nominal >= lo - tol) & (nominal <= hi + tol)))
        if inside and (tilt_rows is None or self._tilt_ok(nominal, tilt_rows)):
            out = nominal.copy()  # the QP's minimizer is the input itself (within tolerance)
            active: tuple[str, ...] = ()
        else:
            out = np.clip(self._solve(nominal, lo, hi, tilt_rows), lo, hi)
            out = self._pass_through(out, passed)
            active = self._active(out, nominal, lo, hi, fam, tilt_rows)
        fallback = None if action_ok else "non_finite_action"
        return self._finish(out, action if action_ok else None, start, active, fallback, relaxed)

    def _finish(
        self, out, policy, start, active, fallback, relaxed
    ) -> tuple[np.ndarray, SafetyReport]:
        if policy is None:
            magnitude, intervened = 0.0, True
        else:
            diff = out - policy
            magnitude = float(np.sqrt(diff @ diff))  # finite: actions are clipped first
            intervened = bool(np.any(np.abs(diff) > self.config.tolerance))
        self.prev = out.copy()
        report = SafetyReport(
            intervened=intervened,
            magnitude=magnitude,
            active=active if intervened else (),
            solve_time=time.perf_counter() - start,
            relaxed=relaxed if relaxed else (),
            fallback=fallback,
            solver_failed=self._solver_failed,
        )
        self._solver_failed = False
        self.last_report = report
        return out, report

    # ------------------------------------------------------------------------------------------
    def _tilt_rows(self, q: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on ``T S a`` (2,): ``-limit - c <= T S a <= limit - c``."""
        T = self._tilt.T
        c = quat_to_rpy(quat / np.linalg.norm(quat))[:2] + T @ (self.default_pos - q)[LEG_IDS]
        limit = self.config.tilt_limit
        return -limit - c, limit - c

    def _tilt_ok(self, a: np.ndarray, rows: tuple[np.ndarray, np.ndarray]) -> bool:
        value = (self._tilt.T * self.scale[LEG_IDS]) @ a[LEG_IDS]
        return bool(np.all((value >= rows[0]) & (value <= rows[1])))

    def _solve(self, nominal, lo, hi, tilt_rows) -> np.ndarray:
        ns = self._n_slack
        self._g[:NUM_JOINTS] = -2.0 * _vec(self.config.weights) * nominal
        self._lbox[:NUM_JOINTS], self._ubox[:NUM_JOINTS] = lo, hi
        if ns:
            self._cl[ns:], self._cu[:ns] = tilt_rows[0], tilt_rows[1]
        args = (self._H, self._g, None, None, self._C, self._cl, self._cu, self._lbox, self._ubox)
        if not self._qp_ready:
            self.qp.init(*args)
            self._qp_ready = True
        else:
            self.qp.update(g=self._g, l=self._cl, u=self._cu, l_box=self._lbox, u_box=self._ubox)
        self.qp.solve()
        x = np.array(self.qp.results.x[:NUM_JOINTS])
        solved = self.qp.results.info.status == proxsuite.proxqp.PROXQP_SOLVED
        if not (solved and np.isfinite(x).all()):
            self._qp_ready = False
            self._solver_failed = True
            x = np.clip(nominal, lo, hi)
        return x

    def _active(self, out, nominal, lo, hi, fam, tilt_rows) -> tuple[str, ...]:
        """Names of the bounds the output sits on, ``family:joint`` (and ``tilt``)."""
        tol = 1e-6
        moved = np.abs(out - nominal) > tol
        names = list(fam)
        f_lo = np.stack([fam[name][0] for name in names])
        f_hi = np.stack([fam[name][1] for name in names])
        at_lo = moved & (out <= lo + tol) & (np.abs(f_lo - out) <= tol)
        at_hi = moved & (out >= hi - tol) & (np.abs(f_hi - out) <= tol)
        fam_ids, joints = np.nonzero(at_lo | at_hi)
        active = [f"{names[f]}:{ACTUATOR_NAMES[j]}" for f, j in zip(fam_ids, joints, strict=True)]
        if tilt_rows is not None and not self._tilt_ok(nominal, tilt_rows):
            active.append("tilt")
        return tuple(active)


class SafeActionController:
    """A :class:`~atros_wbc.control.Controller` that runs ``policy`` behind a :class:`SafetyFilter`.

    ``policy`` needs ``control_dt``, ``reset(state)`` and ``compute_action(state, command) ->
    (16,)``. The filtered action becomes a :class:`MotorCommand` through the policy's own
    ``motor_command`` where it has one (an exported policy: its metadata's action mapping and
    gains), else through ``action_to_targets`` with the filter's gains. ``safety`` None: a
    filter built for the policy (:meth:`SafetyConfig.for_policy` where the policy carries its
    motor model, the defaults otherwise). The joints the policy ignores (its ``ignored``, e.g.
    the legged policy's braked wheels) and those the filter's config ignores are set to 0
    after filtering, so a braked wheel stays braked. ``last_report`` holds the filter's report
    of the latest step; ``last_action`` the policy's raw action.
    """

    def __init__(self, policy, safety: SafetyFilter | SafetyConfig | None = None) -> None:
        self.policy = policy
        if isinstance(safety, SafetyFilter):
            self.safety = safety
        elif safety is None and hasattr(policy, "motor_command"):
            self.safety = SafetyFilter(SafetyConfig.for_policy(policy))
        else:
            self.safety = SafetyFilter(safety)
        self.control_dt = float(policy.control_dt)
        ignored = getattr(policy, "ignored", None)
        own = np.zeros(NUM_JOINTS, bool) if ignored is None else np.asarray(ignored, bool)
        self.ignored = own | self.safety.ignored
        self.last_report: SafetyReport | None = None
        self.last_action: np.ndarray | None = None

    def reset(self, state: RobotState) -> None:
        self.policy.reset(state)
        self.safety.reset(state)
        self.last_report = None

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        action = np.asarray(self.policy.compute_action(state, command), dtype=float)
        self.last_action = action
        safe, self.last_report = self.safety.filter(state, action)
        safe = np.where(self.ignored, 0.0, safe)  # a braked wheel stays braked
        if hasattr(self.policy, "motor_command"):
            return self.policy.motor_command(safe)
        q_des, dq_des = action_to_targets(safe)
        return MotorCommand(q=q_des, dq=dq_des, kp=self.safety.kp.copy(), kd=self.safety.kd.copy())
