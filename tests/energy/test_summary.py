"""Segment split and the flat summary on a constructed stairs-like trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atros_wbc.energy import heading_velocity, segment_masks, segment_metrics, summarize
from atros_wbc.robot.constants import LEG_IDS, NUM_JOINTS, WHEEL_IDS
from atros_wbc.trajectory import TrajectoryLog
from tests.energy.swing import stance, swing

SEGMENTS = {"approach": (0.0, 2.0), "ascent": (2.0, 4.0), "descent": (4.0, 6.5)}
DT = 0.01


def stairs_log() -> TrajectoryLog:
    """6 s at 100 Hz, base x = t (1 m/s). Wheels drive everywhere (4 x 1 N m x 10 rad/s);
    during the ascent (2 <= x < 4) the legs also work (12 x 2 N m x 1 rad/s) and FR and RL
    lift three times each for 0.1 s (knees flexed); the descent is on wheels only."""
    t = np.arange(601) * DT
    T = t.size
    pos = np.zeros((T, 3))
    pos[:, 0] = t
    vel = np.zeros((T, 3))
    vel[:, 0] = 1.0
    tau = np.zeros((T, NUM_JOINTS))
    dq = np.zeros_like(tau)
    tau[:, WHEEL_IDS], dq[:, WHEEL_IDS] = 1.0, 10.0
    ascent = (t >= 2.0 - 1e-9) & (t < 4.0 - 1e-9)
    tau[np.ix_(ascent, LEG_IDS)], dq[np.ix_(ascent, LEG_IDS)] = 2.0, 1.0
    contact = np.ones((T, 4), bool)
    q = stance(T)
    for k in (230, 290, 350):
        contact[k : k + 10, 0] = False
        contact[k + 5 : k + 15, 3] = False
        swing(swing(q, slice(k, k + 10), 0), slice(k + 5, k + 15), 3)
    command = np.zeros((T, 3))
    command[:, 0] = 1.0
    return TrajectoryLog.from_arrays(
        t,
        base_pos=pos,
        base_lin_vel=vel,
        q=q,
        tau=tau,
        dq=dq,
        command=command,
        wheel_contact=contact,
        meta={"mass": 20.0, "controller": "test", "scenario": "stairs", "seed": 0},
    )


def test_segment_masks_are_half_open_world_x_intervals():
    masks = segment_masks(stairs_log(), SEGMENTS)
    assert [int(m.sum()) for m in masks.values()] == [200, 200, 201]
    with pytest.raises(ValueError, match="ascent"):
        segment_masks(stairs_log(), {"ascent": (3.0, 2.0)})


def test_segments_split_energy_and_modes():
    log = stairs_log()
    s = summarize(log, SEGMENTS)
    # covering segments add up to the whole run
    for key in ("duration_s", "distance_m", "work_abs_J", "work_pos_J", "energy_elec_J"):
        parts = sum(s[f"{name}/{key}"] for name in SEGMENTS)
        assert parts == pytest.approx(s[key], rel=1e-12), key
    assert sum(s[f"{name}/step_events"] for name in SEGMENTS) == s["step_events"] == 6
    # "descends on wheels only" as numbers
    assert s["descent/legs_lifted_fraction"] == 0.0
    assert s["descent/step_events"] == 0
    assert s["descent/wheel_energy_share_mech"] == pytest.approx(1.0)
    assert s["descent/rolling_fraction"] == pytest.approx(1.0)
    assert s["approach/legs_lifted_fraction"] == 0.0
    assert s["ascent/step_events"] == 6
    # FR lifted 3 x 0.1 s, RL 3 x 0.1 s overlapping FR by 0.05 s each: 0.45 s of 2 s
    assert s["ascent/legs_lifted_fraction"] == pytest.approx(0.45 / 2.0)
    # wheels 40 W everywhere, legs 24 W during the ascent (which holds 2.0 s of samples)
    assert s["ascent/work_pos_J"] == pytest.approx(64.0 * 2.0, rel=1e-12)
    assert s["ascent/wheel_energy_share_mech"] == pytest.approx(40.0 / 64.0)
    assert s["ascent/cot_mech"] == pytest.approx(64.0 * 2.0 / (20.0 * 9.81 * 2.0), rel=1e-12)
    assert s["tracking_rmse_lin_mps"] == 0.0
    nested = segment_metrics(log, SEGMENTS)
    assert nested["descent"]["legs_lifted_fraction"] == 0.0
    assert set(nested) == set(SEGMENTS)


def test_unreached_segment_is_nan_not_zero():
    s = summarize(stairs_log(), {"beyond": (10.0, 12.0)})
    assert s["beyond/num_samples"] == 0
    assert np.isnan(s["beyond/cot_mech"])
    assert np.isnan(s["beyond/legs_lifted_fraction"])
    assert s["beyond/step_events"] == 0
    assert all(np.isfinite(v) for k, v in s.items() if "/" not in k)


def test_heading_frame_tracking():
    # yawed by 90 deg, moving along world +y: forward speed 1 m/s in the heading frame
    t = np.linspace(0.0, 1.0, 11)
    quat = np.tile([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)], (t.size, 1))
    vel = np.tile([0.0, 1.0, 0.0], (t.size, 1))
    cmd = np.tile([0.8, 0.0, 0.1], (t.size, 1))
    log = TrajectoryLog.from_arrays(t, base_quat=quat, base_lin_vel=vel, command=cmd)
    np.testing.assert_allclose(heading_velocity(log), np.tile([1.0, 0.0], (t.size, 1)), atol=1e-12)
    s = summarize(log, mass=1.0)
    assert s["mean_forward_speed_mps"] == pytest.approx(1.0)
    assert s["tracking_rmse_lin_mps"] == pytest.approx(0.2)
    assert s["tracking_rmse_yaw_radps"] == pytest.approx(0.1)


def test_segments_completed_counts_only_segments_whose_end_was_reached():
    from atros_wbc.compare import segments_completed

    log = stairs_log().slice_time(0.0, 4.5)  # base x from 0 to 4.5 m
    done = segments_completed(log, SEGMENTS)
    completed = {k: v for k, v in done.items() if k.endswith("/completed")}
    assert completed == {"approach/completed": 1, "ascent/completed": 1, "descent/completed": 0}
    # the trailing (rear) wheel centres sit 0.19-0.2 m behind the base at the stance pose: the
    # ascent (ending at x = 4 m) is complete only when they have passed its end
    assert done["ascent/time_to_end_s"] == pytest.approx(4.2, abs=0.02)
    assert math.isnan(done["descent/time_to_end_s"])
    rear_behind = segments_completed(stairs_log().slice_time(0.0, 4.1), SEGMENTS)
    assert rear_behind["ascent/completed"] == 0  # the base has passed 4 m, the rear pair not
    short = segments_completed(stairs_log().slice_time(0.0, 1.99), SEGMENTS)
    assert {v for k, v in short.items() if k.endswith("/completed")} == {0}
    won = segments_completed(stairs_log().slice_time(0.0, 4.1), SEGMENTS, success=True)
    assert {v for k, v in won.items() if k.endswith("/completed")} == {1}


def test_the_shipped_hybrid_descends_the_stairs_on_its_wheels():
    """MuJoCo, the shipped policy, the 5 x 13 cm descent: wheels leave the ground at the edges
    (drops: at least one per edge) but no leg lifts a wheel."""
    from atros_wbc.evaluation import evaluate
    from atros_wbc.sim.scenarios import make_scenario

    segments = make_scenario("stairs_down", seed=0).segments
    (hybrid,) = evaluate("stairs_down", ["hybrid"], 1, seed=0)
    assert hybrid.success
    s = summarize(hybrid.log, segments)
    assert s["descent/legs_lifted_fraction"] <= 0.05
    assert s["descent/step_events"] == 0
    assert s["descent/wheel_drop_fraction"] > 0.05  # wheels roll off the 5 edges
    assert s["descent/drop_events"] >= 5
