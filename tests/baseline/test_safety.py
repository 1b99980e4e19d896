"""Safety filter: hard limits for any input (hypothesis, NaN and inf included), identity on
admissible actions, the whole-future barrier with and without actuation delay in the filter's
own per-joint model (seeded sweeps simulated at 1 kHz), ignored joints, the optional tilt
constraint, and the Controller wrapper in simulation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atros_wbc.baseline.safety import (
    JOINT_INERTIA,
    SafeActionController,
    SafetyConfig,
    SafetyFilter,
    joint_response,
)
from atros_wbc.control import RobotState
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import action_to_targets, motor_law, torque_limits
from atros_wbc.sim.runs import run_controller
from atros_wbc.sim.scene import flat_scene
from tests.conftest import standing_state

TOL = 1e-7
OVERSHOOT_TOL = 1e-6
"""rad: how far a certified joint may pass its limit in the simulated model: the error of RK4 at
1 kHz on the saturated (kinked) law. The filter keeps ``barrier_margin`` (0.3-1.3 mrad) inside,
so a real overshoot is orders of magnitude above this."""
SPECIAL = (np.nan, np.inf, -np.inf)
LEGS = C.LEG_MASK
FILTER = SafetyFilter()  # shared; every example resets it
CFG = FILTER.config
LO, HI = C.JOINT_RANGE[:, 0], C.JOINT_RANGE[:, 1]
KINDS = {"hip": C.HIP_IDS, "thigh": C.THIGH_IDS, "calf": C.CALF_IDS}


def make_state(q: np.ndarray, dq: np.ndarray, quat=(1.0, 0.0, 0.0, 0.0)) -> RobotState:
    return RobotState(
        time=0.0,
        quat=np.asarray(quat, float),
        gyro=np.zeros(3),
        accel=np.zeros(3),
        q=q,
        dq=dq,
        tau=np.zeros(C.NUM_JOINTS),
    )


def random_joint_state(rng: np.random.Generator, spread: float = 1.2):
    """Joint positions around the range (``spread`` x the range, so some lie outside) and
    velocities up to ``spread`` x the velocity limit."""
    lo = np.where(LEGS, LO, -np.pi)
    hi = np.where(LEGS, HI, np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    q = mid + half * rng.uniform(-spread, spread, C.NUM_JOINTS)
    dq = C.VELOCITY_LIMIT * rng.uniform(-spread, spread, C.NUM_JOINTS)
    return q, dq


def simulate(q, dq, segments, cfg: SafetyConfig, h: float = 1e-3):
    """The filter's per-joint model, ``I q'' = clip(kp (u - q) - kd dq, tau_lo(dq), tau_hi(dq))``
    (envelope of :func:`torque_limits`, inertia :data:`JOINT_INERTIA`), integrated with RK4 at
    ``h`` [s] for ``(N, 16)`` states at once. ``segments``: ``(targets (N, 16), duration (N,) or
    float [s])`` in turn, each target held for its own duration (legs: positions [rad], wheels:
    speeds [rad/s]). Returns the highest and lowest position reached and the final state."""
    q, dq = np.array(q, float), np.array(dq, float)
    kp, kd, tau = _gains(cfg)
    q_max, q_min = q.copy(), q.copy()

    def accel(q, dq, u):
        lo, hi = torque_limits(dq, tau)
        law = np.where(LEGS, kp * (u - q) - kd * dq, kd * (u - dq))
        return np.clip(law, lo, hi) / JOINT_INERTIA

    for target, duration in segments:
        duration = np.broadcast_to(np.asarray(duration, float), q.shape[:1])
        steps = int(np.ceil(duration.max() / h)) if duration.max() > 0 else 0
        if steps == 0:
            continue
        dt = (duration / steps)[:, None]  # each state's own step: its segment ends on time
        for _ in range(steps):
            k1q, k1v = dq, accel(q, dq, target)
            k2q, k2v = dq + 0.5 * dt * k1v, accel(q + 0.5 * dt * k1q, dq + 0.5 * dt * k1v, target)
            k3q, k3v = dq + 0.5 * dt * k2v, accel(q + 0.5 * dt * k2q, dq + 0.5 * dt * k2v, target)
            k4q, k4v = dq + dt * k3v, accel(q + dt * k3q, dq + dt * k3v, target)
            q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            dq = dq + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            q_max, q_min = np.maximum(q_max, q), np.minimum(q_min, q)
    return q_max, q_min, q, dq


def _gains(cfg: SafetyConfig):
    shape = (C.NUM_JOINTS,)
    return (
        np.broadcast_to(cfg.kp, shape),
        np.broadcast_to(cfg.kd, shape),
        np.broadcast_to(cfg.torque_limit, shape),
    )


def overshoot(q_max: np.ndarray, q_min: np.ndarray) -> np.ndarray:
    """How far [rad] each leg joint passed its range (negative: stayed inside); wheels -inf."""
    with np.errstate(invalid="ignore"):
        return np.where(LEGS, np.maximum(q_max - HI, LO - q_min), -np.inf)


def targets(action: np.ndarray) -> np.ndarray:
    """Leg position and wheel speed targets of actions ``(..., 16)`` (what the model holds)."""
    q_des, dq_des = action_to_targets(action)
    return np.where(LEGS, q_des, dq_des)


def certified(report) -> np.ndarray:
    """``(16,)``: leg joints the filter certified (no ``barrier:<joint>`` in ``relaxed``)."""
    out = LEGS.copy()
    for name in report.relaxed:
        family, joint = name.split(":")
        if family == "barrier":
            out[C.ACTUATOR_NAMES.index(joint)] = False
    return out


def inside_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` states uniformly inside the leg ranges, ``|dq|`` uniform up to the velocity limit."""
    q = np.where(LEGS, rng.uniform(np.where(LEGS, LO, -1), np.where(LEGS, HI, 1), (n, 16)), 0.0)
    dq = C.VELOCITY_LIMIT * rng.uniform(-1.0, 1.0, (n, 16))
    return q, dq


def violations(q, dq, out, prev, relaxed: tuple[str, ...]) -> list[str]:
    """Hard limits the action ``out`` breaks at joint state ``q``, ``dq`` (checked from the
    definitions, not from the filter's bounds), skipping families the filter reports relaxed.
    The barrier (whole future) is checked by simulation in the sweeps below."""
    with np.errstate(invalid="ignore"):  # the wheels' infinite ranges; masked below
        return _violations(q, dq, out, prev, relaxed)


def _violations(q, dq, out, prev, relaxed: tuple[str, ...]) -> list[str]:
    q_des, dq_des = action_to_targets(out)
    names = np.array(C.ACTUATOR_NAMES)
    skip = set(relaxed)
    bad: list[str] = []

    def check(family: str, ok: np.ndarray) -> None:
        for j in np.flatnonzero(~ok):
            if f"{family}:{names[j]}" not in skip:
                bad.append(f"{family}:{names[j]}")

    margin = CFG.position_margin * (HI - LO)
    in_box = (q_des >= LO + margin - TOL) & (q_des <= HI - margin + TOL)
    wheel_ok = np.abs(dq_des) <= CFG.wheel_speed_limit + TOL
    if not np.all(np.where(LEGS, in_box, wheel_ok)):  # never relaxed
        bad.append("position")
    # the motor law at the measured state (the delay's d = 0) inside the envelope at its speed
    tau = motor_law(q, dq, q_des, dq_des, CFG.kp, CFG.kd)
    lo, hi = torque_limits(dq, CFG.torque_limit)
    check("torque", (tau >= lo - 1e-6) & (tau <= hi + 1e-6))
    if prev is not None:
        check("rate", np.abs(out - prev) <= CFG.max_action_rate + TOL)
    return bad


@st.composite
def inputs(draw):
    """A joint state (seeded draw; sometimes corrupted with NaN/inf), a previous action and an
    action whose entries may be any float including NaN and inf."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q, dq = random_joint_state(rng)
    corrupt = draw(st.sampled_from(("none",) * 6 + ("q", "dq")))
    if corrupt != "none":
        (q if corrupt == "q" else dq)[draw(st.integers(0, 15))] = draw(st.sampled_from(SPECIAL))
    elements = st.floats(allow_nan=True, allow_infinity=True, width=64)
    big = st.floats(-50.0, 50.0)
    action = draw(arrays(np.float64, C.NUM_JOINTS, elements=st.one_of(big, elements)))
    first = rng.uniform(-2.0, 2.0, C.NUM_JOINTS)
    return q, dq, first, action


@given(inputs())
def test_output_is_finite_and_inside_every_hard_limit(data):
    q, dq, first, action = data
    FILTER.reset()
    state = make_state(q, dq)
    prev, _ = FILTER.filter(state, first)
    out, report = FILTER.filter(state, action)
    assert out.shape == (C.NUM_JOINTS,) and np.all(np.isfinite(out))
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        assert report.fallback == "non_finite_state"
        np.testing.assert_array_equal(out, np.clip(prev, FILTER.box_lo, FILTER.box_hi))
        return
    if not np.all(np.isfinite(action)):
        assert report.fallback == "non_finite_action" and report.intervened
    assert violations(q, dq, out, prev, report.relaxed) == []
    assert report.solve_time > 0 and np.isfinite(report.magnitude)


@st.composite
def admissible(draw):
    """A physically plausible joint state (inside the joint range, |dq| <= 0.8 x the limit) and
    an action drawn inside the filter's admissible box."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q, dq = random_joint_state(rng, spread=0.8)
    u = draw(arrays(np.float64, C.NUM_JOINTS, elements=st.floats(0.0, 1.0)))
    return q, dq, rng.uniform(-1.0, 1.0, C.NUM_JOINTS), u


@given(admissible())
def test_admissible_input_is_returned_unchanged(data):
    q, dq, first, u = data
    FILTER.reset()
    state = make_state(q, dq)
    prev, _ = FILTER.filter(state, first)
    lo, hi, _, relaxed = FILTER.bounds(q, dq)
    action = lo + u * (hi - lo)
    assert violations(q, dq, action, prev, relaxed) == []  # it really satisfies the limits
    out, report = FILTER.filter(state, action)
    np.testing.assert_allclose(out, action, rtol=0.0, atol=CFG.tolerance)
    assert not report.intervened and report.magnitude <= CFG.tolerance and report.active == ()


def test_plausible_states_need_no_relaxation():
    """In the middle half of each range with |dq| <= a quarter of the velocity limit, every
    target family fits together (and a certified target exists) for any action."""
    rng = np.random.default_rng(7)
    for _ in range(1000):
        q, dq = random_joint_state(rng, spread=0.5)
        dq = 0.5 * dq
        FILTER.reset()
        FILTER.filter(make_state(q, dq), rng.normal(0.0, 3.0, C.NUM_JOINTS))
        assert FILTER.last_report.relaxed == ()


# ---------------------------------------------------------------------------------------------
# the barrier over the whole future, in the filter's own per-joint model
# ---------------------------------------------------------------------------------------------
def test_held_target_never_passes_a_limit_without_delay():
    """600 states inside the ranges at up to the velocity limit, actions N(0, 4): held for 1 s
    (RK4 1 kHz, torque saturated by the envelope), no certified joint passes its limit; the
    unfiltered targets (only clipped to the position box) would on about half of them."""
    cfg = SafetyConfig(max_delay=0.0, max_action_rate=None)
    filt = SafetyFilter(cfg)
    rng = np.random.default_rng(11)
    q, dq = inside_states(rng, 600)
    actions = rng.normal(0.0, 4.0, q.shape)
    out, cert = np.empty_like(q), np.empty(q.shape, bool)
    for i in range(len(q)):
        filt.reset()
        out[i], report = filt.filter(make_state(q[i], dq[i]), actions[i])
        cert[i] = certified(report)
    over = overshoot(*simulate(q, dq, [(targets(out), 1.0)], cfg)[:2])
    assert over[cert].max() <= OVERSHOOT_TOL
    # not vacuous: most states are certified, and the raw targets would overshoot
    shares = {kind: cert[:, ids].mean() for kind, ids in KINDS.items()}
    assert shares["hip"] > 0.35 and shares["thigh"] > 0.65 and shares["calf"] > 0.9, shares
    boxed = np.clip(actions, filt.box_lo, filt.box_hi)
    raw = overshoot(*simulate(q, dq, [(targets(boxed), 1.0)], cfg)[:2])
    assert (raw[cert] > 0.01).mean() > 0.4  # 49 %: the sweep is not benign


def test_held_target_never_passes_a_limit_with_a_delay():
    """Two policy steps of the model with random actuation delays in [0, max_delay]: the first
    target arrives after the measured pose acted (after a reset), the second after the first
    acted. The first period and 1 s of the second target never pass a limit where certified;
    a joint certified at the first step stays certified at the second (the previous target
    stays admissible)."""
    cfg = SafetyConfig()  # max_delay 0.02 s, the rate bound on
    filt = SafetyFilter(cfg)
    rng = np.random.default_rng(12)
    n, T, D = 500, cfg.control_dt, cfg.max_delay
    q, dq = inside_states(rng, n)
    first, cert1 = np.empty_like(q), np.empty(q.shape, bool)
    for i in range(n):
        filt.reset()
        first[i], report = filt.filter(make_state(q[i], dq[i]), rng.normal(0.0, 4.0, 16))
        cert1[i] = certified(report)
    d1, d2 = rng.uniform(0.0, D, n), rng.uniform(0.0, D, n)
    measured = np.where(LEGS, q, dq)
    hi1, lo1, q1, dq1 = simulate(q, dq, [(measured, d1), (targets(first), T - d1)], cfg)
    second, cert2 = np.empty_like(q), np.empty(q.shape, bool)
    for i in range(n):
        filt.reset()
        filt.prev = first[i].copy()  # the previous step's output, as in a run
        second[i], report = filt.filter(make_state(q1[i], dq1[i]), rng.normal(0.0, 4.0, 16))
        cert2[i] = certified(report)
    hi2, lo2, _, _ = simulate(q1, dq1, [(targets(first), d2), (targets(second), 1.0)], cfg)
    over1, over2 = overshoot(hi1, lo1), overshoot(hi2, lo2)
    assert over1[cert1].max() <= OVERSHOOT_TOL
    assert over2[cert2].max() <= OVERSHOOT_TOL
    assert over2[cert1 & cert2].max() <= OVERSHOOT_TOL
    assert cert2[cert1].mean() > 0.99  # recursive: the previous target stays certified
    shares = {kind: cert1[:, ids].mean() for kind, ids in KINDS.items()}
    assert shares["hip"] > 0.3 and shares["thigh"] > 0.6 and shares["calf"] > 0.8, shares


def test_any_previous_target_during_the_delay_is_accounted_for():
    """Previous targets drawn anywhere in the position box (not the filter's own): the state
    at which the new target starts acting is predicted under them, for any delay."""
    cfg = SafetyConfig()
    filt = SafetyFilter(cfg)
    rng = np.random.default_rng(13)
    n = 400
    q, dq = inside_states(rng, n)
    prev = rng.uniform(filt.box_lo, filt.box_hi, (n, 16))
    out, cert = np.empty_like(q), np.empty(q.shape, bool)
    for i in range(n):
        filt.reset()
        filt.prev = prev[i]
        out[i], report = filt.filter(make_state(q[i], dq[i]), rng.normal(0.0, 4.0, 16))
        cert[i] = certified(report)
    for delay in (np.zeros(n), np.full(n, cfg.max_delay), rng.uniform(0.0, cfg.max_delay, n)):
        segments = [(targets(prev), delay), (targets(out), 1.0)]
        over = overshoot(*simulate(q, dq, segments, cfg)[:2])
        assert over[cert].max() <= OVERSHOOT_TOL
    assert cert[:, LEGS].mean() > 0.5


def test_old_one_step_barrier_overshoots_where_the_new_one_does_not():
    """The calf at 15.7 rad/s (its velocity limit), 0.30 rad below its upper limit, the policy
    pushing on. The earlier barrier only asked that one period ahead the joint be inside,
    ``phi_q q + phi_v dq + gamma q* <= q_max`` (:func:`joint_response`): held, that target
    carries the calf 0.5 rad past its limit in the same model. The new one holds."""
    j = 2  # FR calf
    q, dq = C.DEFAULT_JOINT_POS.copy(), np.zeros(16)
    q[j], dq[j] = HI[j] - 0.30, C.VELOCITY_LIMIT[j]
    action = np.zeros(16)
    action[j] = 8.0
    cfg = SafetyConfig(max_delay=0.0, max_action_rate=None)  # the old filter's model: no delay
    phi_q, phi_v, gamma = joint_response(
        np.where(LEGS, cfg.kp, 0.0), cfg.kd, cfg.joint_inertia, cfg.control_dt
    )
    box_hi = HI[j] - cfg.position_margin * (HI[j] - LO[j])
    old_target = min((HI[j] - phi_q[j] * q[j] - phi_v[j] * dq[j]) / gamma[j], box_hi)
    assert old_target < box_hi  # the one-step barrier is what bound it
    old = np.where(LEGS, C.DEFAULT_JOINT_POS, 0.0)
    old[j] = old_target
    filt = SafetyFilter(cfg)
    out, report = filt.filter(make_state(q, dq), action)
    assert certified(report)[j] and f"barrier:{C.ACTUATOR_NAMES[j]}" in report.active
    new = targets(out)
    both = np.stack([old, new])
    over = overshoot(*simulate(np.stack([q, q]), np.stack([dq, dq]), [(both, 1.0)], cfg)[:2])
    assert over[0, j] > 0.5  # the old barrier: half a radian past the limit
    assert over[1, j] <= OVERSHOOT_TOL
    # beyond recovery (0.05 rad short at the velocity limit): reported, and the best effort
    # brakes hardest (the box's lower end), never raises
    q[j] = HI[j] - 0.05
    filt.reset()
    out, report = filt.filter(make_state(q, dq), action)
    assert not certified(report)[j] and f"barrier:{C.ACTUATOR_NAMES[j]}" in report.relaxed
    assert targets(out)[j] == pytest.approx(LO[j] + cfg.position_margin * (HI[j] - LO[j]))


@pytest.mark.parametrize(("delay", "short"), [(0.0, 0.02), (0.02, 0.08)])
def test_barrier_brakes_a_joint_running_into_its_limit(delay, short):
    """The hip ``short`` rad below its limit at 2 rad/s, the policy pushing on: the barrier
    brakes it, and held for 1 s after the longest delay (the measured pose acting until then)
    the joint stays inside. (With a 20 ms delay it coasts 0.04 rad before any new target acts,
    so 0.02 rad short is beyond recovery there.)"""
    cfg = SafetyConfig(max_delay=delay)
    filt = SafetyFilter(cfg)
    q, dq = C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS)
    q[0], dq[0] = C.JOINT_RANGE[0, 1] - short, 2.0
    action = np.zeros(C.NUM_JOINTS)
    action[0] = 8.0
    out, report = filt.filter(make_state(q, dq), action)
    assert report.active == ("barrier:FR_hip",) and report.relaxed == ()
    segments = [(np.where(LEGS, q, dq)[None], delay), (targets(out)[None], 1.0)]
    over = overshoot(*simulate(q[None], dq[None], segments, cfg)[:2])
    assert over[0, 0] <= OVERSHOOT_TOL
    assert targets(out)[0] < q[0] - 0.1  # it brakes: the target is below the joint
    pushed = targets(np.clip(action, filt.box_lo, filt.box_hi))[None]
    unfiltered = overshoot(*simulate(q[None], dq[None], [(pushed, 1.0)], cfg)[:2])
    assert unfiltered[0, 0] > 0.03  # the pushed target alone would carry it past


# ---------------------------------------------------------------------------------------------
# ignored joints
# ---------------------------------------------------------------------------------------------
@st.composite
def with_ignored(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q, dq = random_joint_state(rng)
    if draw(st.booleans()):
        dq[draw(st.integers(0, 15))] = draw(st.sampled_from(SPECIAL))
    ignored = draw(st.sampled_from(IGNORED_MASKS))
    elements = st.one_of(st.floats(-50.0, 50.0), st.sampled_from(SPECIAL))
    action = draw(arrays(np.float64, C.NUM_JOINTS, elements=elements))
    return q, dq, ignored, action


IGNORED_MASKS = (
    C.WHEEL_MASK.copy(),  # the legged policy's braked wheels
    np.isin(np.arange(16), [2, 6, 9, 15]),  # calves, a thigh and a wheel
    np.ones(16, bool),
    np.random.default_rng(0).random(16) < 0.5,
)
_IGNORING: dict[bytes, SafetyFilter] = {}


@given(with_ignored())
def test_ignored_joints_leave_the_filter_at_the_policy_value(data):
    """Whatever the state (non-finite included) and the other limits, an ignored joint comes
    out at the policy's value (0 where that is not finite); the others stay filtered."""
    q, dq, ignored, action = data
    key = ignored.tobytes()
    if key not in _IGNORING:
        _IGNORING[key] = SafetyFilter(SafetyConfig(ignored=ignored))
    filt = _IGNORING[key]
    filt.reset()
    out, report = filt.filter(make_state(q, dq), action)
    expected = np.where(np.isfinite(action), np.clip(action, -100.0, 100.0), 0.0)
    np.testing.assert_array_equal(out[ignored], expected[ignored])
    assert not any(name.split(":")[-1] in np.array(C.ACTUATOR_NAMES)[ignored] for name in
                   report.relaxed + report.active)  # fmt: skip
    free = ~ignored
    assert np.all(out[free] >= filt.box_lo[free] - TOL) and np.all(
        out[free] <= filt.box_hi[free] + TOL
    )


def test_braked_wheels_stay_braked_through_the_filter_and_the_runtime():
    """The legged policy's wheels are ignored (braked: action 0, kd 5). Spinning at 20 rad/s the
    brake saturates (5 x 20 = 100 N m > 23.7), which the torque family would otherwise correct
    by moving the wheel targets; they stay at 0 in the filter, in the wrapper and in the
    runtime's mapping, and with a filter that does not know they are ignored the wrapper and
    the runtime re-zero them."""
    from atros_wbc.policy.runtime import PolicyRuntime

    runtime = PolicyRuntime(C.ASSETS_DIR / "policies" / "legged")
    assert np.array_equal(runtime.ignored, C.WHEEL_MASK)
    state = dataclasses.replace(standing_state(), dq=np.where(C.WHEEL_MASK, 20.0, 0.0))
    for safety in (None, SafetyConfig.for_policy(runtime, ignored=np.zeros(16, bool))):
        ctl = SafeActionController(runtime, safety)
        ctl.reset(state)
        command = ctl.act(state, np.array([0.3, 0.0, 0.0]))
        np.testing.assert_array_equal(command.dq[C.WHEEL_IDS], 0.0)
        np.testing.assert_array_equal(command.kd[C.WHEEL_IDS], 5.0)
    # the filter that does not know moves the wheel targets (the torque bound with kd 5) ...
    unaware = ctl.safety
    unaware.reset()
    safe, _ = unaware.filter(state, np.zeros(16))
    assert np.all(np.abs(runtime.action_scale[C.WHEEL_IDS] * safe[C.WHEEL_IDS] - 20.0) < 4.75)
    # ... the filter built for the policy does not
    aware = SafetyFilter(SafetyConfig.for_policy(runtime))
    safe, report = aware.filter(state, np.zeros(16))
    np.testing.assert_array_equal(safe[C.WHEEL_IDS], 0.0)
    assert not any("wheel" in name for name in report.relaxed + report.active)
    # and the runtime's mapping releases no brake whatever it is given
    np.testing.assert_array_equal(runtime.motor_command(np.full(16, 3.0)).dq[C.WHEEL_IDS], 0.0)


# ---------------------------------------------------------------------------------------------
def test_report_names_the_active_constraint_and_the_change():
    FILTER.reset()
    q = C.DEFAULT_JOINT_POS.copy()
    box_top = C.JOINT_RANGE[2, 1] - 0.05 * np.ptp(C.JOINT_RANGE[2])
    q[2] = box_top - 0.01  # FR calf at rest just below the top of its target box
    state = make_state(q, np.zeros(C.NUM_JOINTS))
    action = np.zeros(C.NUM_JOINTS)
    action[2] = 8.0  # 2 rad past the default pose, beyond the range
    out, report = FILTER.filter(state, action)
    assert report.intervened and "position:FR_calf" in report.active
    assert report.magnitude == pytest.approx(abs(out[2] - 8.0))
    q_des, _ = action_to_targets(out)
    assert q_des[2] == pytest.approx(box_top)
    # the next step may move at most max_action_rate from there
    out2, report2 = FILTER.filter(state, -8.0 * np.ones(C.NUM_JOINTS))
    assert np.all(np.abs(out2 - out) <= CFG.max_action_rate + 1e-9)
    assert any(name.startswith("rate:") for name in report2.active)


def test_torque_window_follows_the_state():
    """A joint far from its target at kp 25: the target is pulled to the torque limit."""
    FILTER.reset()
    q = C.DEFAULT_JOINT_POS.copy()
    state = make_state(q, np.zeros(C.NUM_JOINTS))
    action = np.zeros(C.NUM_JOINTS)
    action[1] = 5.0  # thigh +1.25 rad: 31 N m at kp 25 > 23.7
    out, report = FILTER.filter(state, action)
    q_des, _ = action_to_targets(out)
    assert CFG.kp[1] * (q_des[1] - q[1]) == pytest.approx(C.TORQUE_LIMIT[1], rel=1e-6)
    assert "torque:FR_thigh" in report.active


def test_torque_window_is_the_envelope_at_the_start_of_the_new_target():
    """A braked-wheel motor law (kd 5, the legged policy's, here not ignored) at 28 rad/s, above
    the envelope's knee (21.8 rad/s): the drive can give only ``tau_hi(28) = 6.0`` N m, not the
    current limit's 23.7, so a 30 rad/s target is cut to ``28 + 6.0 / 5``. With a 20 ms delay
    and the previous target at 26 rad/s the wheel (free-wheel model ``I dq' = kd (26 - dq)``,
    I = 0.011) is at 26.0 rad/s when the new target starts: the envelope there bounds it."""
    from atros_wbc.policy.runtime import PolicyRuntime

    runtime = PolicyRuntime(C.ASSETS_DIR / "policies" / "legged")
    w = C.WHEEL_IDS[0]
    kd, scale = runtime.kd[w], runtime.action_scale[w]
    q, dq = C.DEFAULT_JOINT_POS.copy(), np.zeros(16)
    dq[w] = 28.0
    action = np.zeros(16)
    action[w] = 30.0 / scale
    _, hi = torque_limits(dq, C.TORQUE_LIMIT)
    assert 5.9 < hi[w] < 6.1  # 85.6 N m x (1 - 28 / 30.1)
    for delay, previous in ((0.0, 28.0), (0.02, 28.0), (0.02, 26.0)):
        config = SafetyConfig.for_policy(runtime, ignored=np.zeros(16, bool), max_delay=delay)
        filt = SafetyFilter(dataclasses.replace(config, max_action_rate=None))
        filt.prev = np.zeros(16)
        filt.prev[w] = previous / scale
        out, report = filt.filter(make_state(q, dq), action)
        target = out[w] * scale
        start = previous + (28.0 - previous) * np.exp(-kd * delay / JOINT_INERTIA[w])
        _, hi_start = torque_limits(np.full(16, start), C.TORQUE_LIMIT)
        assert f"torque:{C.ACTUATOR_NAMES[w]}" in report.active
        assert target == pytest.approx(min(28.0 + hi[w] / kd, start + hi_start[w] / kd), abs=1e-6)
        assert kd * (target - 28.0) <= hi[w] + 1e-9  # inside the envelope at the measured speed
    assert start == pytest.approx(26.0, abs=1e-3) and target < 28.0 + hi[w] / kd - 0.5


def test_non_finite_inputs_hold_the_previous_safe_action():
    FILTER.reset()
    state = make_state(C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS))
    first, _ = FILTER.filter(state, 0.3 * np.ones(C.NUM_JOINTS))
    out, report = FILTER.filter(state, np.full(C.NUM_JOINTS, np.nan))
    np.testing.assert_array_equal(out, first)
    assert report.fallback == "non_finite_action"
    bad = make_state(np.full(C.NUM_JOINTS, np.inf), np.zeros(C.NUM_JOINTS), quat=(np.nan,) * 4)
    out, report = FILTER.filter(bad, np.zeros(C.NUM_JOINTS))
    np.testing.assert_array_equal(out, first)
    assert report.fallback == "non_finite_state"
    FILTER.reset()
    out, _ = FILTER.filter(bad, np.zeros(C.NUM_JOINTS))  # after a reset: default pose, wheels 0
    np.testing.assert_array_equal(out, np.zeros(C.NUM_JOINTS))


def test_tilt_constraint_levels_the_base():
    """Rolled 0.4 rad with a 0.3 rad limit: the legs are moved to roll back (soft, slack)."""
    tilt = SafetyFilter(SafetyConfig(tilt_limit=0.3, max_action_rate=None))
    half = 0.2
    rolled = (np.cos(half), np.sin(half), 0.0, 0.0)  # +0.4 rad about x: left side up
    state = make_state(C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS), quat=rolled)
    out, report = tilt.filter(state, np.zeros(C.NUM_JOINTS))
    assert "tilt" in report.active
    q_des, _ = action_to_targets(out)
    predicted = 0.4 + tilt._tilt.T[0] @ (q_des - state.q)[C.LEG_IDS]
    assert predicted == pytest.approx(0.3, abs=1e-3)
    level = make_state(C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS))
    out, report = tilt.filter(level, np.zeros(C.NUM_JOINTS))
    assert not report.intervened


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="position_margin"):
        SafetyConfig(position_margin=0.6)
    with pytest.raises(ValueError, match="kp"):
        SafetyConfig(kp=np.ones(C.NUM_JOINTS))  # wheels must have kp 0
    with pytest.raises(ValueError, match="tilt_limit"):
        SafetyConfig(tilt_limit=2.0)
    for delay in (-0.001, 0.03, np.nan):  # beyond one control period: two targets in flight
        with pytest.raises(ValueError, match="max_delay"):
            SafetyConfig(max_delay=delay)
    assert SafetyConfig(max_delay=0.02).max_delay == 0.02  # the policy's training range
    with pytest.raises(ValueError, match="barrier_substeps"):
        SafetyConfig(barrier_substeps=0)
    with pytest.raises(ValueError, match="ignored"):
        SafetyConfig(ignored=np.zeros(12, bool))


class ScriptedPolicy:
    """A stand-in for the policy runtime: a fixed action, NaN every 10th step."""

    control_dt = C.CONTROL_DT

    def __init__(self, action: np.ndarray) -> None:
        self.action = action
        self.steps = 0

    def reset(self, state: RobotState) -> None:
        self.steps = 0

    def compute_action(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        self.steps += 1
        return np.full(C.NUM_JOINTS, np.nan) if self.steps % 10 == 0 else self.action


def test_safe_action_controller_runs_a_policy_in_simulation():
    """In MuJoCo the wrapper's commands ask each joint for no more torque than its own limit
    allows at its speed (the envelope of ``torque_limits``), where the policy's own command
    would ask far more (the thighs: 37.5 N m against 23.7)."""
    action = np.zeros(C.NUM_JOINTS)
    action[C.THIGH_IDS] = 6.0  # far beyond what the torque window allows
    action[C.WHEEL_IDS] = 1.0  # 5 rad/s
    ctl = SafeActionController(ScriptedPolicy(action))
    steps = []
    original = ctl.act

    def act(state, command):
        command_out = original(state, command)
        steps.append((state.q.copy(), state.dq.copy(), command_out, ctl.last_report))
        return command_out

    ctl.act = act
    trace = run_controller(ctl, flat_scene("torque"), lambda t: np.zeros(3), 2.0)
    reports = [r for *_, r in steps]
    assert len(reports) == 100 and all(np.isfinite(trace.tau).all(axis=1))
    assert sum(r.fallback == "non_finite_action" for r in reports) == 10
    assert all(r.intervened for r in reports[:3])
    raw_q, raw_dq = action_to_targets(action)
    for k, (q, dq, command, report) in enumerate(steps):
        law = motor_law(q, dq, command.q, command.dq, command.kp, command.kd)
        lo, hi = torque_limits(dq, C.TORQUE_LIMIT)
        skip = np.array([f"torque:{name}" in report.relaxed for name in C.ACTUATOR_NAMES])
        assert np.all(skip | ((law >= lo - 1e-6) & (law <= hi + 1e-6)))
        assert np.all(skip | (np.abs(law) <= C.TORQUE_LIMIT + 1e-6))  # each joint: its own
        if k == 0:  # standing still: the policy's own command asks 37.5 N m of each thigh
            unfiltered = motor_law(q, dq, raw_q, raw_dq, command.kp, command.kd)
            assert np.all(unfiltered[C.THIGH_IDS] > C.TORQUE_LIMIT[C.THIGH_IDS] + 10.0)
            assert not skip.any()
            np.testing.assert_allclose(law[C.THIGH_IDS], C.TORQUE_LIMIT[C.THIGH_IDS], atol=1e-6)
    w, x, y, z = trace.base_quat[-1]
    assert w * w - x * x - y * y + z * z > 0.9  # still upright


def test_an_exported_policy_is_filtered_with_its_own_motor_model():
    """Behind the filter, the legged policy keeps its metadata's braked-wheel kd (5, not the
    rolling policy's 0.5) and gains, and the command is the policy's own mapping of the filtered
    action: for an admissible action exactly the policy's command, and for the policy's action
    at the standing state that of the filter's output (computed again with a fresh filter)."""
    from atros_wbc.policy.runtime import PolicyRuntime

    runtime = PolicyRuntime(C.ASSETS_DIR / "policies" / "legged")
    ctl = SafeActionController(runtime)
    assert np.array_equal(ctl.safety.kd, runtime.kd) and ctl.safety.kd[C.WHEEL_IDS[0]] == 5.0
    assert np.array_equal(ctl.safety.kp, runtime.kp)
    assert np.array_equal(ctl.safety.ignored, runtime.ignored)
    state = standing_state()
    ctl.reset(state)
    command = ctl.act(state, np.array([0.3, 0.0, 0.0]))
    assert np.array_equal(command.kd, runtime.kd) and np.array_equal(command.kp, runtime.kp)
    again = SafetyFilter(SafetyConfig.for_policy(runtime))
    safe, report = again.filter(state, ctl.last_action)
    assert report == dataclasses.replace(ctl.last_report, solve_time=report.solve_time)
    expected = runtime.motor_command(safe)
    np.testing.assert_array_equal(command.q, expected.q)
    np.testing.assert_array_equal(command.dq, expected.dq)
    # an action the filter admits (hold the default pose) maps to exactly the policy's command
    ctl.reset(state)
    runtime.compute_action = lambda state, command: np.zeros(16)  # this instance only
    command = ctl.act(state, np.zeros(3))
    assert not ctl.last_report.intervened
    expected = runtime.motor_command(np.zeros(16))
    np.testing.assert_array_equal(command.q, expected.q)
    np.testing.assert_array_equal(command.dq, expected.dq)
    # the torque bound is the metadata's law: with the wheels not ignored, a wheel spinning at
    # 20 rad/s with kd 5 may be asked for at most tau / kd = 4.74 rad/s of change
    unaware = SafetyFilter(SafetyConfig.for_policy(runtime, ignored=np.zeros(16, bool)))
    spinning = dataclasses.replace(state, dq=np.where(C.WHEEL_MASK, 20.0, 0.0))
    safe, _ = unaware.filter(spinning, np.zeros(C.NUM_JOINTS))
    wheel_target = runtime.action_scale[C.WHEEL_IDS] * safe[C.WHEEL_IDS]
    tau = runtime.kd[C.WHEEL_IDS] * (wheel_target - 20.0)
    np.testing.assert_allclose(tau, -runtime.torque_limit[C.WHEEL_IDS], atol=1e-6)


@pytest.mark.slow
def test_certificate_against_brute_force_recoverability():
    """150 states inside the ranges at up to the velocity limit (no delay): a state-joint is
    recoverable if one of 41 targets across the position box, held 1 s, keeps it inside. Every
    certified joint is recoverable; the filter certifies most recoverable ones (measured: hip
    86 %, thigh 90 %, calf 99.8 %), and re-filtered every period (the closed loop) the best
    effort brings the recoverable uncertified ones through without passing a limit."""
    cfg = SafetyConfig(max_delay=0.0, max_action_rate=None)
    filt = SafetyFilter(cfg)
    rng = np.random.default_rng(21)
    n, m = 150, 41
    q, dq = inside_states(rng, n)
    actions = rng.normal(0.0, 4.0, q.shape)
    out, cert = np.empty_like(q), np.empty(q.shape, bool)
    for i in range(n):
        filt.reset()
        out[i], report = filt.filter(make_state(q[i], dq[i]), actions[i])
        cert[i] = certified(report)
    margin = cfg.position_margin * np.where(LEGS, HI - LO, 0.0)
    with np.errstate(invalid="ignore"):
        grid = np.where(
            LEGS, LO + margin + (HI - LO - 2 * margin) * np.linspace(0, 1, m)[:, None], 0.0
        )
    q_all, dq_all = np.repeat(q, m, axis=0), np.repeat(dq, m, axis=0)
    held = np.tile(grid, (n, 1))
    best = overshoot(*simulate(q_all, dq_all, [(held, 1.0)], cfg)[:2]).reshape(n, m, 16).min(axis=1)
    recoverable = best <= 0.0
    assert not np.any(cert & ~recoverable)
    for kind, ids in KINDS.items():
        share = cert[:, ids][recoverable[:, ids]].mean()
        assert share > 0.8, (kind, share)
    # closed loop: 1 s of policy steps, the same action each step
    state_q, state_dq, prev = q.copy(), dq.copy(), [None] * n
    worst = np.full(q.shape, -np.inf)
    for _ in range(50):
        step = np.empty_like(q)
        for i in range(n):
            filt.reset()
            filt.prev = prev[i]
            step[i], _ = filt.filter(make_state(state_q[i], state_dq[i]), actions[i])
            prev[i] = step[i].copy()
        hi, lo, state_q, state_dq = simulate(
            state_q, state_dq, [(targets(step), cfg.control_dt)], cfg
        )
        worst = np.maximum(worst, overshoot(hi, lo))
    assert worst[recoverable].max() <= OVERSHOOT_TOL
