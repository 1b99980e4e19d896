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
2. ``torque``: the motor law at the current state stays within the torque limit,
   ``|kp (q* - q) + kd (dq* - dq)| <= tau_max`` (legs and wheels, gains ``kp``, ``kd``).
3. ``barrier``: one control period ahead the joint does not pass its limit. Per joint
   ``I qdd = kp (q* - q) - kd dq`` is discretized exactly over ``control_dt``:
   ``q_next = phi_q q + phi_v dq + gamma q*``; discrete CBF ``h_next >= (1 - rate) h`` with
   ``h = q_max - q`` and ``q - q_min``.
4. ``rate``: ``|a - a_prev| <= max_action_rate`` w.r.t. the previous filtered action.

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

import time
from dataclasses import dataclass, field

import numpy as np
import proxsuite

from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.robot.actuation import action_to_targets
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
    WHEEL_MASK,
    per_joint,
)
from atros_wbc.robot.state import quat_to_rpy

JOINT_INERTIA: np.ndarray = per_joint(hip=0.17, thigh=0.15, calf=0.076, wheel=0.011)
"""Effective joint inertia of the barrier model [kg m^2]: the diagonal of the fixed-base
joint-space inertia at the default pose (swing leg, armature included)."""

FAMILIES: tuple[str, ...] = ("position", "torque", "barrier", "rate")
ACTION_CLIP = 100.0
"""Finite actions are first clipped to +-ACTION_CLIP (action units, far outside every bound) so
the QP stays well scaled; the report's magnitude is measured from the clipped action."""
"""Per-joint constraint families in priority order (``wheel_speed`` is ``position`` for wheels)."""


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
    barrier_rate: float = 1.0  # CBF rate in (0, 1]: 1 = "do not cross the limit next period"
    max_action_rate: float | None = 1.0  # action units per control period; None: off
    tilt_limit: float | None = None  # rad (roll and pitch); None: off
    tilt_penalty: float = 1e4  # rho, weight of the tilt slack
    weights: np.ndarray = field(default_factory=lambda: np.ones(NUM_JOINTS))  # W (diagonal)
    eps_abs: float = 1e-9  # QP accuracy [action units]
    tolerance: float = 1e-9  # an output this close to the action counts as unchanged

    def __post_init__(self) -> None:
        if self.control_dt <= 0:
            raise ValueError(f"SafetyConfig.control_dt must be > 0, got {self.control_dt}")
        if not 0.0 <= self.position_margin < 0.5:
            raise ValueError(
                f"SafetyConfig.position_margin must be in [0, 0.5), got {self.position_margin}"
            )
        if not 0.0 < self.barrier_rate <= 1.0:
            raise ValueError(
                f"SafetyConfig.barrier_rate must be in (0, 1], got {self.barrier_rate}"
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

    @classmethod
    def for_policy(cls, policy, **overrides) -> SafetyConfig:
        """The filter's model of an exported policy (a ``PolicyRuntime``): its metadata's motor
        gains, torque limits, action scale, default pose and control period, so the filter
        bounds the motor law the policy was trained with (a legged policy's braked wheels:
        kd 5, not the rolling policy's 0.5). ``overrides``: any other field."""
        return cls(
            kp=policy.kp.copy(),
            kd=policy.kd.copy(),
            torque_limit=policy.torque_limit.copy(),
            action_scale=policy.action_scale.copy(),
            default_joint_pos=policy.default_pos.copy(),
            control_dt=float(policy.control_dt),
            **overrides,
        )


@dataclass(frozen=True)
class SafetyReport:
    """What the filter did at one step."""

    intervened: bool  # the output differs from the policy's action
    magnitude: float  # ||a_out - a_policy||_2 [action units] (0 for a non-finite policy action)
    active: tuple[str, ...]  # binding constraints, e.g. "torque:FR_calf", "tilt"
    solve_time: float  # s, wall time of the whole filter call
    relaxed: tuple[str, ...] = ()  # families given up for a joint (conflicting limits)
    fallback: str | None = None  # "non_finite_state" or "non_finite_action"
    solver_failed: bool = False  # the QP did not report "solved" (output: the clipped input)


def joint_response(
    kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray, dt: float, substeps: int = 400
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact one-period response of ``I qdd = kp (q* - q) - kd dq`` with ``q*`` held for ``dt``:
    ``q(dt) = phi_q q + phi_v dq + gamma q*`` per joint (RK4 on the linear system, at setup)."""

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


class SafetyFilter:
    """Filters policy actions (see the module docstring for the QP and the constraints).

    Args:
        config: limits and model (:class:`SafetyConfig`).

    ``filter(state, action) -> (safe_action (16,), SafetyReport)``; ``reset(state)`` clears the
    previous action (the rate bound is inactive on the first step after a reset).
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = cfg = SafetyConfig() if config is None else config
        self.kp, self.kd = _vec(cfg.kp), _vec(cfg.kd)
        self.scale = _vec(cfg.action_scale)
        self.default_pos = q0 = _vec(cfg.default_joint_pos)
        tau = _vec(cfg.torque_limit)
        legs = ~WHEEL_MASK
        self._legs = legs
        self._tau = tau
        # family 1: fixed box in action units
        lo_q, hi_q = JOINT_RANGE[:, 0].copy(), JOINT_RANGE[:, 1].copy()
        margin = cfg.position_margin * np.where(legs, hi_q - lo_q, 0.0)
        self._q_lo, self._q_hi = np.where(legs, lo_q, 0.0), np.where(legs, hi_q, 0.0)
        box_lo = np.where(legs, lo_q + margin - q0, -_vec(cfg.wheel_speed_limit))
        box_hi = np.where(legs, hi_q - margin - q0, _vec(cfg.wheel_speed_limit))
        self.box_lo, self.box_hi = box_lo / self.scale, box_hi / self.scale
        # family 3: one-period joint response
        inertia = np.maximum(_vec(cfg.joint_inertia), 1e-6)
        self._phi_q, self._phi_v, self._gamma = joint_response(
            np.where(legs, self.kp, 0.0), self.kd, inertia, cfg.control_dt
        )
        self._gamma = np.where(legs, np.maximum(self._gamma, 1e-9), 1.0)
        self._affine(tau)
        self.hold_action = np.zeros(NUM_JOINTS)  # default pose, wheels at zero speed
        self._tilt = _TiltModel() if cfg.tilt_limit is not None else None
        self._n_slack = 2 if self._tilt is not None else 0
        self._build_qp()
        self.prev: np.ndarray | None = None
        self.last_report: SafetyReport | None = None

    def _affine(self, tau: np.ndarray) -> None:
        """Coefficients of the torque and barrier bounds, ``bound = k_q q + k_dq dq + c`` per
        joint (action units); rows 0 torque, 1 barrier; arrays ``(2, 16)``.

        torque, legs: ``kp (q* - q) - kd dq`` in ``[-tau, tau]`` -> ``q* = q + (kd dq +- tau)/kp``;
        torque, wheels: ``kd (dq* - dq)`` in ``[-tau, tau]`` -> ``dq* = dq +- tau / kd``;
        barrier, legs: ``phi_q q + phi_v dq + gamma q* <= q_hi - keep (q_hi - q)`` (and mirrored).
        A zero gain or a wheel's barrier gives an infinite bound.
        """
        legs, s, q0 = self._legs, self.scale, self.default_pos
        kp_on, kd_on = (self.kp > 0) & legs, (self.kd > 0) & ~legs
        kp = np.where(kp_on, self.kp, 1.0)
        kd = np.where(kd_on, self.kd, 1.0)
        keep = 1.0 - self.config.barrier_rate
        k_q = np.zeros((2, 2, NUM_JOINTS))  # (lo/hi, family, joint)
        k_dq = np.zeros((2, 2, NUM_JOINTS))
        k_q[:, 0] = np.where(kp_on, 1.0 / s, 0.0)
        k_dq[:, 0] = np.where(kp_on, self.kd / kp / s, np.where(kd_on, 1.0 / s, 0.0))
        torque_lo = np.where(kp_on, (-tau / kp - q0) / s, np.where(kd_on, -tau / kd / s, -np.inf))
        torque_hi = np.where(kp_on, (tau / kp - q0) / s, np.where(kd_on, tau / kd / s, np.inf))
        k_q[:, 1] = np.where(legs, (keep - self._phi_q) / self._gamma / s, 0.0)
        k_dq[:, 1] = np.where(legs, -self._phi_v / self._gamma / s, 0.0)
        barrier_lo = np.where(legs, ((1 - keep) * self._q_lo / self._gamma - q0) / s, -np.inf)
        barrier_hi = np.where(legs, ((1 - keep) * self._q_hi / self._gamma - q0) / s, np.inf)
        self._k_q = k_q
        self._k_dq = k_dq
        self._c_lo = np.stack([torque_lo, barrier_lo])
        self._c_hi = np.stack([torque_hi, barrier_hi])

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
    def bounds(
        self, q: np.ndarray, dq: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]], tuple[str, ...]]:
        """Per-joint action bounds ``(lo, hi)`` at joint state ``q``, ``dq`` (16,), each family's
        own interval (action units) and the ``family:joint`` pairs relaxed to resolve conflicts."""
        cfg = self.config
        # torque and barrier bounds are affine in (q, dq): rows (torque, barrier), see _affine
        lo_fd = self._k_q[0] * q + self._k_dq[0] * dq + self._c_lo
        hi_fd = self._k_q[1] * q + self._k_dq[1] * dq + self._c_hi
        fam: dict[str, tuple[np.ndarray, np.ndarray]] = {
            "position": (self.box_lo, self.box_hi),
            "torque": (lo_fd[0], hi_fd[0]),
            "barrier": (lo_fd[1], hi_fd[1]),
        }
        if cfg.max_action_rate is not None and self.prev is not None:
            fam["rate"] = (self.prev - cfg.max_action_rate, self.prev + cfg.max_action_rate)
        lo, hi = self.box_lo.copy(), self.box_hi.copy()
        relaxed: list[str] = []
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
                relaxed += [f"{name}:{ACTUATOR_NAMES[j]}" for j in np.flatnonzero(bad)]
            lo, hi = new_lo, new_hi
        return lo, hi, fam, tuple(relaxed)

    def filter(self, state: RobotState, action: np.ndarray) -> tuple[np.ndarray, SafetyReport]:
        """The safe action (16,) for ``action`` (16,) at ``state``, and the step's report."""
        start = time.perf_counter()
        action = np.asarray(action, dtype=float)
        if action.shape != (NUM_JOINTS,):
            raise ValueError(f"action must have shape (16,), got {action.shape}")
        hold = self.hold_action if self.prev is None else self.prev
        q, dq = np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float)
        quat = np.asarray(state.quat, dtype=float)
        state_ok = np.isfinite(q).all() and np.isfinite(dq).all()
        if self._tilt is not None:
            state_ok = state_ok and np.isfinite(quat).all() and np.linalg.norm(quat) > 0.5
        action_ok = bool(np.isfinite(action).all())
        if action_ok:  # keep the QP well scaled; the bounds are far inside this anyway
            action = np.clip(action, -ACTION_CLIP, ACTION_CLIP)
        if not state_ok:
            out = np.clip(hold, self.box_lo, self.box_hi)
            policy = action if action_ok else None
            return self._finish(out, policy, start, ("hold",), "non_finite_state", ())
        nominal = action if action_ok else hold
        lo, hi, fam, relaxed = self.bounds(q, dq)
        tilt_rows = self._tilt_rows(q, quat) if self._tilt is not None else None
        tol = self.config.tolerance
        inside = bool(np.all((nominal >= lo - tol) & (nominal <= hi + tol)))
        if inside and (tilt_rows is None or self._tilt_ok(nominal, tilt_rows)):
            out = nominal.copy()  # the QP's minimizer is the input itself (within tolerance)
            active: tuple[str, ...] = ()
        else:
            out = np.clip(self._solve(nominal, lo, hi, tilt_rows), lo, hi)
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
    motor model, the defaults otherwise). ``last_report`` holds the filter's report of the
    latest step; ``last_action`` the policy's raw action.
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
        if hasattr(self.policy, "motor_command"):
            return self.policy.motor_command(safe)
        q_des, dq_des = action_to_targets(safe)
        return MotorCommand(q=q_des, dq=dq_des, kp=self.safety.kp.copy(), kd=self.safety.kd.copy())
