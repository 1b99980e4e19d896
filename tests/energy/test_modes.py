"""Mode usage on constructed contact patterns: step events, chatter, rolling fractions."""

from __future__ import annotations

import numpy as np
import pytest

from atros_wbc.energy import debounce_contact, mode_usage, step_events
from atros_wbc.energy.modes import LIFT_HEIGHT, wheel_heights
from atros_wbc.trajectory import TrajectoryLog
from tests.energy.swing import stance, swing

DT = 0.02
T = 501  # 10 s at 50 Hz
FR, FL, RR, RL = range(4)


def pattern_log() -> TrajectoryLog:
    """10 s at 50 Hz. Moving at 1 m/s along x for t < 8 s, then standing.

    FR lifts three times for 10 samples (0.2 s) at samples 100, 200, 300 (its knee flexes); the
    second swing brushes the ground for one sample (205). FL chatters: single-sample losses at
    50, 150, 250. RR lifts for exactly two samples (0.04 s) at 400 (standing still). RL never
    lifts.
    """
    t = np.arange(T) * DT
    contact = np.ones((T, 4), bool)
    q = stance(T)
    for k in (100, 200, 300):
        contact[k : k + 10, FR] = False
        swing(q, slice(k, k + 10), FR)
    contact[205, FR] = True
    contact[[50, 150, 250], FL] = False
    contact[400:402, RR] = False
    swing(q, slice(400, 402), RR)
    moving = t < 8.0 - 1e-9
    vel = np.zeros((T, 3))
    vel[moving, 0] = 1.0
    pos = np.zeros((T, 3))
    pos[:, 0] = np.minimum(t, 8.0)
    return TrajectoryLog.from_arrays(t, base_pos=pos, base_lin_vel=vel, q=q, wheel_contact=contact)


def test_step_events_ignore_chatter_and_brushes():
    log = pattern_log()
    events = step_events(log.time, log.wheel_contact, min_duration=0.04)
    assert events.count == 4
    assert events.count_per_wheel() == {"FR": 3, "FL": 0, "RR": 1, "RL": 0}
    assert events.wheel.tolist() == [FR, FR, FR, RR]
    np.testing.assert_allclose(events.lift_time, [1.99, 3.99, 5.99, 7.99])
    np.testing.assert_allclose(events.duration, [0.2, 0.2, 0.2, 0.04])
    assert events.lift_index.tolist() == [100, 200, 300, 400]
    assert events.touch_index.tolist() == [110, 210, 310, 402]
    # a longer minimum drops the 0.04 s lift; none keeps every raw change
    assert step_events(log.time, log.wheel_contact, min_duration=0.05).count == 3
    raw = step_events(log.time, log.wheel_contact, min_duration=0.0)
    assert raw.count_per_wheel() == {"FR": 4, "FL": 3, "RR": 1, "RL": 0}


def test_mode_fractions_of_the_pattern():
    u = mode_usage(pattern_log(), min_duration=0.04, speed_threshold=0.05)
    assert u["step_events"] == 4
    assert u["contact_fraction_FR"] == pytest.approx(1.0 - 0.6 / 10.0)
    assert u["contact_fraction_FL"] == pytest.approx(1.0)  # chatter removed
    assert u["contact_fraction_RR"] == pytest.approx(1.0 - 0.04 / 10.0)
    assert u["contact_fraction_RL"] == pytest.approx(1.0)
    assert u["legs_lifted_fraction"] == pytest.approx(0.64 / 10.0)
    assert u["wheel_drop_fraction"] == 0.0 and u["drop_events"] == 0
    # moving samples 0..399 hold 7.99 s (sample weights), of which 0.6 s FR lifted
    assert u["rolling_fraction"] == pytest.approx((7.99 - 0.6) / 10.0)
    assert u["stationary_fraction"] == pytest.approx((10.0 - 7.99 - 0.04) / 10.0)
    total = u["rolling_fraction"] + u["stationary_fraction"] + u["legs_lifted_fraction"]
    assert total == pytest.approx(1.0, rel=1e-12)
    # 8 m travelled, 0.6 m with FR lifted, 0.01 m attributed to the (lifted) sample 400
    assert u["rolling_distance_fraction"] == pytest.approx((8.0 - 0.6 - 0.01) / 8.0)
    raw = mode_usage(pattern_log(), min_duration=0.0)
    assert raw["contact_fraction_FL"] == pytest.approx(1.0 - 0.06 / 10.0)


def test_lifts_at_the_log_edges_count_as_time_not_events():
    t = np.arange(101) * DT
    contact = np.ones((101, 4), bool)
    contact[:10, RL] = False  # starts lifted: 0.19 s (first sample has half weight)
    contact[95:, FR] = False  # ends lifted: 5.5 samples = 0.11 s
    q = swing(swing(stance(101), slice(0, 10), RL), slice(95, 101), FR)
    log = TrajectoryLog.from_arrays(t, q=q, wheel_contact=contact)
    u = mode_usage(log)
    assert u["step_events"] == u["drop_events"] == 0
    assert u["legs_lifted_fraction"] == pytest.approx((0.19 + 0.11) / 2.0)
    assert u["stationary_fraction"] == pytest.approx(1.0 - 0.3 / 2.0)
    assert u["rolling_fraction"] == 0.0


def test_a_wheel_rolling_off_an_edge_is_a_drop_not_a_lift():
    """1 s at 50 Hz, rolling at 1 m/s. At x = 0.4 m the ground falls 13 cm: the front wheels
    leave it for 0.1 s while the trunk pitches nose-down and then drops, the knees unchanged;
    the rear wheels stay down. Then FR steps (knee flexed) for 0.1 s on the lower level."""
    t = np.arange(51) * DT
    pos = np.zeros((51, 3))
    pos[:, 0] = t
    pos[:, 2] = np.where(t < 0.5 - 1e-9, 0.0, -0.13)  # the base drops with the ground
    pitch = np.where((t >= 0.4 - 1e-9) & (t < 0.5 - 1e-9), 0.2, 0.0)  # rad, nose down
    quat = np.stack([np.cos(pitch / 2), 0 * pitch, np.sin(pitch / 2), 0 * pitch], axis=1)
    vel = np.zeros((51, 3))
    vel[:, 0] = 1.0
    contact = np.ones((51, 4), bool)
    contact[20:25, [FR, FL]] = False  # off the edge
    contact[35:40, FR] = False  # a step
    q = swing(stance(51), slice(35, 40), FR)
    log = TrajectoryLog.from_arrays(
        t, base_pos=pos, base_quat=quat, base_lin_vel=vel, q=q, wheel_contact=contact
    )
    z_world, z_trunk = wheel_heights(log)
    assert z_world[20:25, FR].max() - z_world[19, FR] < LIFT_HEIGHT  # falls, never rises
    assert z_trunk[35:40, FR].min() - z_trunk[34, FR] > LIFT_HEIGHT  # the knee lifts it
    u = mode_usage(log)
    assert (u["step_events"], u["drop_events"]) == (1, 2)
    assert u["wheel_drop_fraction"] == pytest.approx(0.1 / 1.0)
    assert u["legs_lifted_fraction"] == pytest.approx(0.1 / 1.0)
    total = sum(u[f"{m}_fraction"] for m in ("rolling", "stationary", "legs_lifted", "wheel_drop"))
    assert total == pytest.approx(1.0, rel=1e-12)


def test_debounce_keeps_a_constant_signal_and_rejects_negative_duration():
    t = np.arange(3) * DT
    off = np.zeros((3, 4), bool)
    np.testing.assert_array_equal(debounce_contact(t, off, 1.0), off)
    with pytest.raises(ValueError, match="min_duration"):
        debounce_contact(t, off, -0.1)


def test_mode_usage_restricted_to_a_mask():
    log = pattern_log()
    first_half = log.time < 5.0 - 1e-9
    u = mode_usage(log, first_half)
    assert u["step_events"] == 2  # lifts at 1.99 s and 3.99 s
    assert u["legs_lifted_fraction"] == pytest.approx(0.4 / (5.0 - 0.01))
