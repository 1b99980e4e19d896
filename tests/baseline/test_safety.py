"""Safety filter: hard limits for any input (hypothesis, NaN and inf included), identity on
admissible actions, the optional tilt constraint, and the Controller wrapper in simulation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atros_wbc.baseline.safety import (
    SafeActionController,
    SafetyConfig,
    SafetyFilter,
    joint_response,
)
from atros_wbc.control import RobotState
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import action_to_targets
from atros_wbc.sim.runs import run_controller
from atros_wbc.sim.scene import flat_scene
from tests.conftest import standing_state

TOL = 1e-7
SPECIAL = (np.nan, np.inf, -np.inf)
LEGS = C.LEG_MASK
FILTER = SafetyFilter()  # shared; every example resets it
CFG = FILTER.config
PHI_Q, PHI_V, GAMMA = joint_response(
    np.where(LEGS, CFG.kp, 0.0), CFG.kd, CFG.joint_inertia, CFG.control_dt
)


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
    lo = np.where(LEGS, C.JOINT_RANGE[:, 0], -np.pi)
    hi = np.where(LEGS, C.JOINT_RANGE[:, 1], np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    q = mid + half * rng.uniform(-spread, spread, C.NUM_JOINTS)
    dq = C.VELOCITY_LIMIT * rng.uniform(-spread, spread, C.NUM_JOINTS)
    return q, dq


def violations(q, dq, out, prev, relaxed: tuple[str, ...]) -> list[str]:
    """Hard limits the action ``out`` breaks at joint state ``q``, ``dq`` (checked from the
    definitions, not from the filter's bounds), skipping families the filter reports relaxed."""
    with np.errstate(invalid="ignore"):  # the wheels' infinite ranges; masked below
        return _violations(q, dq, out, prev, relaxed)


def _violations(q, dq, out, prev, relaxed: tuple[str, ...]) -> list[str]:
    q_des, dq_des = action_to_targets(out)
    names = np.array(C.ACTUATOR_NAMES)
    skip = {r for r in relaxed}
    bad: list[str] = []

    def check(family: str, ok: np.ndarray) -> None:
        for j in np.flatnonzero(~ok):
            if f"{family}:{names[j]}" not in skip:
                bad.append(f"{family}:{names[j]}")

    lo, hi = C.JOINT_RANGE[:, 0], C.JOINT_RANGE[:, 1]
    margin = CFG.position_margin * (hi - lo)
    in_box = (q_des >= lo + margin - TOL) & (q_des <= hi - margin + TOL)
    wheel_ok = np.abs(dq_des) <= CFG.wheel_speed_limit + TOL
    if not np.all(np.where(LEGS, in_box, wheel_ok)):  # never relaxed
        bad.append("position")
    tau = CFG.kp * (q_des - q) + CFG.kd * (dq_des - dq)
    check("torque", np.abs(tau) <= CFG.torque_limit * (1 + 1e-9) + TOL)
    q_next = PHI_Q * q + PHI_V * dq + GAMMA * q_des
    keep = 1.0 - CFG.barrier_rate
    upper = q_next <= hi - keep * (hi - q) + TOL
    lower = q_next >= lo + keep * (q - lo) - TOL
    check("barrier", ~LEGS | (upper & lower))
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
    """Inside the joint range with |dq| <= half the velocity limit, the limits never conflict."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        q, dq = random_joint_state(rng, spread=0.5)
        FILTER.reset()
        FILTER.filter(make_state(q, dq), rng.normal(0.0, 3.0, C.NUM_JOINTS))
        assert FILTER.last_report.relaxed == ()


def test_report_names_the_active_constraint_and_the_change():
    FILTER.reset()
    state = make_state(C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS))
    action = np.zeros(C.NUM_JOINTS)
    action[2] = 8.0  # FR calf: 2 rad past the default pose, beyond the range
    out, report = FILTER.filter(state, action)
    assert report.intervened and "position:FR_calf" in report.active
    assert report.magnitude == pytest.approx(abs(out[2] - 8.0))
    q_des, _ = action_to_targets(out)
    assert q_des[2] == pytest.approx(C.JOINT_RANGE[2, 1] - 0.05 * np.ptp(C.JOINT_RANGE[2]))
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


def test_barrier_brakes_a_joint_running_into_its_limit():
    FILTER.reset()
    q, dq = C.DEFAULT_JOINT_POS.copy(), np.zeros(C.NUM_JOINTS)
    q[0], dq[0] = C.JOINT_RANGE[0, 1] - 0.02, 2.0  # hip 0.02 rad short of its limit at 2 rad/s
    action = np.zeros(C.NUM_JOINTS)
    action[0] = 8.0  # and the policy pushes on
    out, report = FILTER.filter(make_state(q, dq), action)
    assert report.active == ("barrier:FR_hip",) and report.relaxed == ()
    q_des, _ = action_to_targets(out)
    assert PHI_Q[0] * q[0] + PHI_V[0] * dq[0] + GAMMA[0] * q_des[0] <= C.JOINT_RANGE[0, 1] + 1e-9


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
    action = np.zeros(C.NUM_JOINTS)
    action[C.THIGH_IDS] = 6.0  # far beyond what the torque window allows
    action[C.WHEEL_IDS] = 1.0  # 5 rad/s
    ctl = SafeActionController(ScriptedPolicy(action))
    reports = []
    original = ctl.act

    def act(state, command):
        command_out = original(state, command)
        reports.append(ctl.last_report)
        return command_out

    ctl.act = act
    trace = run_controller(ctl, flat_scene("torque"), lambda t: np.zeros(3), 2.0)
    assert len(reports) == 100 and all(np.isfinite(trace.tau).all(axis=1))
    assert sum(r.fallback == "non_finite_action" for r in reports) == 10
    assert all(r.intervened for r in reports[:3])
    assert np.abs(trace.tau).max() <= C.TORQUE_LIMIT.max()
    w, x, y, z = trace.base_quat[-1]
    assert w * w - x * x - y * y + z * z > 0.9  # still upright


def test_an_exported_policy_is_filtered_with_its_own_motor_model():
    """Behind the filter, the legged policy keeps its metadata's braked-wheel kd (5, not the
    rolling policy's 0.5) and gains; the filter bounds that motor law, and a filtered
    admissible action maps to the same targets as the policy's own mapping."""
    from atros_wbc.policy.runtime import PolicyRuntime

    runtime = PolicyRuntime(C.ASSETS_DIR / "policies" / "legged")
    ctl = SafeActionController(runtime)
    assert np.array_equal(ctl.safety.kd, runtime.kd) and ctl.safety.kd[C.WHEEL_IDS[0]] == 5.0
    assert np.array_equal(ctl.safety.kp, runtime.kp)
    state = standing_state()
    ctl.reset(state)
    command = ctl.act(state, np.array([0.3, 0.0, 0.0]))
    assert np.array_equal(command.kd, runtime.kd) and np.array_equal(command.kp, runtime.kp)
    expected = runtime.motor_command(ctl.last_action)
    if not ctl.last_report.intervened:
        assert np.allclose(command.q, expected.q) and np.allclose(command.dq, expected.dq)
    # the torque bound is the metadata's law: a wheel spinning at 20 rad/s with kd 5 may be
    # asked for at most tau / kd = 4.74 rad/s of change
    spinning = dataclasses.replace(state, dq=np.where(C.WHEEL_MASK, 20.0, 0.0))
    safe, _ = ctl.safety.filter(spinning, np.zeros(C.NUM_JOINTS))
    wheel_target = runtime.action_scale[C.WHEEL_IDS] * safe[C.WHEEL_IDS]
    tau = runtime.kd[C.WHEEL_IDS] * (wheel_target - 20.0)
    assert np.all(np.abs(tau) <= runtime.torque_limit[C.WHEEL_IDS] + 1e-6)
