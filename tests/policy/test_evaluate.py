"""Batched evaluation of exported policies: the course metrics and the held-command yaw response."""

from __future__ import annotations

import math

import pytest

from atros_wbc.evaluation import POLICIES_DIR
from atros_wbc.policy.evaluate import evaluate_policy, yaw_response

HYBRID = POLICIES_DIR / "hybrid"


def test_shipped_hybrid_drives_the_flat_course_at_the_commanded_speed():
    result = evaluate_policy(HYBRID, "flat", episodes=2, seed=0, speed=1.0)
    assert result["success_rate"] == 1.0 and result["fall_rate"] == 0.0
    assert result["speed_error_mps"] < 0.1  # m/s, issue 8's flat target
    assert result["flat_completed"] == 1.0
    assert math.isnan(result["stall_trailing_x_m"])  # no episode stalled
    assert math.isnan(result["stall_wheelbase_m"])
    # the estimator knows the body velocity far better than guessing zero
    assert result["estimator_velocity_rmse_mps"] < 0.3 * result["zero_predictor_rmse_mps"]


def test_yaw_response_holds_each_command_and_measures_the_steady_motion():
    rows = yaw_response(HYBRID, speed=1.0, yaw_rates=(-1.0, 0.0, 1.0), episodes=2, duration_s=4.0)
    assert [r["command_yaw_rate"] for r in rows] == [-1.0, 0.0, 1.0]
    right, straight, left = rows
    assert abs(straight["yaw_rate"]) < 0.05  # rad/s: no turn without a yaw command
    assert abs(straight["speed"] - 1.0) < 0.15  # m/s
    # the shipped policy turns both ways (0.3-0.6 rad/s held at +-1: docs/training-log.md)
    assert right["yaw_rate"] < -0.15 and left["yaw_rate"] > 0.15
    assert all(r["falls"] == 0 and abs(r["speed"] - 1.0) < 0.3 for r in rows)
    with pytest.raises(ValueError, match="settle_s"):
        yaw_response(HYBRID, duration_s=1.0, settle_s=2.0)


@pytest.mark.slow
def test_action_noise_probe_is_seeded_and_perturbs_only_when_asked():
    """The deadlock probe adds seeded Gaussian noise to the actions: same seed, same result;
    it perturbs the tracking (noise-free run differs); a negative std is refused."""
    clean = evaluate_policy(HYBRID, "flat", episodes=2, seed=0, speed=1.0)
    noisy = evaluate_policy(HYBRID, "flat", episodes=2, seed=0, speed=1.0, action_noise=0.3)
    again = evaluate_policy(HYBRID, "flat", episodes=2, seed=0, speed=1.0, action_noise=0.3)
    assert noisy == again
    assert noisy["speed_error_mps"] != clean["speed_error_mps"]
    assert noisy["fall_rate"] == 0.0  # 0.3 action units: about half the learned training noise
    # per action group: a group's noise alone perturbs; all three groups at one std are the
    # scalar std, draw for draw
    front = evaluate_policy(
        HYBRID, "flat", episodes=2, seed=0, speed=1.0, action_noise={"front_legs": 0.3}
    )
    assert front["speed_error_mps"] not in (clean["speed_error_mps"], noisy["speed_error_mps"])
    groups = {"front_legs": 0.3, "rear_legs": 0.3, "wheels": 0.3}
    assert evaluate_policy(HYBRID, "flat", episodes=2, seed=0, speed=1.0, action_noise=groups) == (
        noisy
    )
    for bad in (-0.1, {"legs": 0.1}, {"wheels": -1.0}):
        with pytest.raises(ValueError, match="action_noise"):
            evaluate_policy(HYBRID, "flat", episodes=1, action_noise=bad)


def test_reward_rates_weigh_the_energy_terms_by_the_power_the_policy_draws():
    """The hybrid rolls at 1 m/s: every weighted term's rate per second is reported, the
    tracking reward dominates, and the energy terms equal their weight times the mechanical
    power the environment measures (about 17 W rolling)."""
    from atros_wbc.policy.evaluate import reward_rates
    from atros_wbc.sim.config import DEFAULT_REWARD_WEIGHTS

    rates = reward_rates(HYBRID, episodes=2, duration_s=3.0)
    assert rates["tracking_lin_vel"] > 0.8  # of at most 1 per second
    energy = rates["energy_legs"] + rates["energy_wheels"]
    power = energy / DEFAULT_REWARD_WEIGHTS["energy_legs"]  # W, both groups share the weight
    assert 5.0 < power < 40.0
    assert abs(energy) > abs(rates["joint_torques"])  # the energy term now outweighs it
    assert "feet_air_time" not in rates  # a legged-only term, weight 0 for the hybrid
