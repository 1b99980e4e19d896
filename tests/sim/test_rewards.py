"""Each reward term's sign and value on constructed cases."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from atros_wbc.policy.config import LEGGED_STEPPING_WEIGHTS
from atros_wbc.robot import constants as C
from atros_wbc.sim import rewards as R
from atros_wbc.sim.config import DEFAULT_REWARD_WEIGHTS, RewardConfig

N = 2
CFG = RewardConfig()


def ideal() -> R.RewardInputs:
    """Env 0 and 1 both track a 1 m/s command perfectly, level, at the nominal height."""
    zeros16 = np.zeros((N, 16))
    return R.RewardInputs(
        command=np.tile([1.0, 0.0, 0.3], (N, 1)),
        base_lin_vel_b=np.tile([1.0, 0.0, 0.0], (N, 1)),
        base_ang_vel_b=np.tile([0.0, 0.0, 0.3], (N, 1)),
        projected_gravity=np.tile([0.0, 0.0, -1.0], (N, 1)),
        base_height=np.full(N, CFG.base_height_target),
        q=np.tile(C.DEFAULT_JOINT_POS, (N, 1)),
        dq=zeros16.copy(),
        dq_prev=zeros16.copy(),
        tau=zeros16.copy(),
        mech_power=zeros16.copy(),
        elec_power=zeros16.copy(),
        action=zeros16.copy(),
        last_action=zeros16.copy(),
        last_last_action=zeros16.copy(),
        wheel_contact=np.ones((N, 4), dtype=bool),
        wheel_vel=np.tile([1.0, 0.0, 0.0], (N, 4, 1)),
        wheel_axle=np.tile([0.0, 1.0, 0.0], (N, 4, 1)),
        wheel_clearance=np.zeros((N, 4)),
        wheel_force_w=np.tile([0.0, 0.0, 40.0], (N, 4, 1)),
        wheel_riser=np.zeros((N, 4)),
        wheel_spread=np.full(N, 0.39),  # m, the default pose's
        touchdown_air_time=np.zeros((N, 4)),
        touchdown_stride=np.zeros((N, 4, 2)),
        collisions=np.zeros((N, 12), dtype=bool),
        terminated=np.zeros(N, dtype=bool),
        dt=0.02,
    )


def violate(term: str, s: R.RewardInputs) -> None:
    """Make env 1 violate (or, for rewards, miss) ``term``."""
    if term in ("tracking_lin_vel", "tracking_lin_vel_fine"):
        s.base_lin_vel_b[1, 0] = 0.2
    elif term == "tracking_lat_vel":  # paid under a sideways command only
        s.command[:, 1] = s.base_lin_vel_b[:, 1] = 0.3
        s.base_lin_vel_b[1, 1] = 0.1
    elif term in ("tracking_ang_vel", "tracking_ang_vel_fine", "tracking_ang_vel_driving"):
        s.base_ang_vel_b[1, 2] = -0.5
    elif term == "lin_vel_z":
        s.base_lin_vel_b[1, 2] = 0.3
    elif term == "ang_vel_xy":
        s.base_ang_vel_b[1, :2] = (0.5, -0.4)
    elif term == "orientation":
        s.projected_gravity[1] = (0.2, 0.1, -0.97)
    elif term == "base_height":
        s.base_height[1] = 0.3
    elif term in ("joint_acc", "wheel_acc"):
        s.dq[1] = 3.0
    elif term == "joint_torques":
        s.tau[1, C.LEG_IDS] = 5.0
    elif term == "action_rate":
        s.action[1] = 0.5
    elif term == "action_smoothness":
        s.last_action[1] = 0.5
    elif term == "collision":
        s.collisions[1, 3] = True
    elif term == "foot_clearance":
        s.wheel_contact[1, 0] = False  # swinging at the ground while moving
    elif term == "joint_limits":
        s.q[1, C.CALF_IDS] = C.JOINT_RANGE[C.CALF_IDS, 1] - 0.01
    elif term == "wheel_stumble":
        s.wheel_force_w[1, 0] = (60.0, 5.0, 10.0)  # front-right tyre pushed into a riser
    elif term == "wheel_lateral_slip":
        s.wheel_vel[1, 2] = (1.0, 0.4, 0.0)
    elif term == "energy_legs":
        s.mech_power[1, C.LEG_IDS] = 4.0
    elif term == "energy_wheels":
        s.mech_power[1, C.WHEEL_IDS] = 4.0
    elif term == "electrical_legs":
        s.elec_power[1, C.LEG_IDS] = 4.0
    elif term == "electrical_wheels":
        s.elec_power[1, C.WHEEL_IDS] = 4.0
    elif term == "wheel_spread":
        s.wheel_spread[1] = 0.64  # the top-riser stalls' stretched legs
    elif term == "needless_lift":  # a wheel in the air driving straight on flat ground
        s.command[1, 2] = 0.0
        s.wheel_contact[1, 0] = False
    elif term == "termination":
        s.terminated[1] = True
    else:
        raise KeyError(term)


STEPPING = set(LEGGED_STEPPING_WEIGHTS)  # off by default; tested on their own below
REWARDS = {"tracking_lin_vel", "tracking_ang_vel", "feet_air_time", "trot_contact", "riser_lift"}
FINE_TUNING = {  # off by default, rewards a stage or the recipe turns on
    "tracking_lin_vel_fine": 0.5,
    "tracking_lat_vel": 1.0,
    "tracking_ang_vel_fine": 0.5,
    "tracking_ang_vel_driving": 0.5,
}
ELECTRICAL = {"electrical_legs": -2e-5, "electrical_wheels": -2e-5}  # off by default, penalties
SPREAD = {"wheel_spread": -10.0}  # off by default, a penalty where a stage turns it on
LIFT = {"needless_lift": -0.5}  # off by default, a penalty a recipe may turn on
STEERING = {
    "steering_trot",
    "steering_steps",
    "steering_stride",
}  # off by default, a reward the recipe turns on; tested below


def test_weights_name_existing_terms_and_penalties_are_negative():
    assert set(DEFAULT_REWARD_WEIGHTS) == set(R.REWARD_TERMS)
    weights = {**DEFAULT_REWARD_WEIGHTS, **LEGGED_STEPPING_WEIGHTS}
    for name, weight in weights.items():
        assert (weight > 0) == (name in REWARDS), name
    assert all(weight > 0 for weight in FINE_TUNING.values())
    assert all(
        DEFAULT_REWARD_WEIGHTS[name] == 0.0
        for name in STEPPING
        | STEERING
        | set(FINE_TUNING)
        | set(ELECTRICAL)
        | set(SPREAD)
        | set(LIFT)
    )


RISER = {"riser_lift", "riser_lift_trailing"}  # zero without a riser: tested on their own below


@pytest.mark.parametrize("term", sorted(set(R.REWARD_TERMS) - STEPPING - STEERING - RISER))
def test_term_sign_on_constructed_case(term):
    s = ideal()
    violate(term, s)
    values = R.REWARD_TERMS[term](s, CFG)
    assert values.shape == (N,)
    if term.startswith("tracking"):
        assert values[0] == pytest.approx(1.0)
        assert 0.0 < values[1] < values[0]
    else:
        assert values[0] == pytest.approx(0.0, abs=1e-12)
        assert values[1] > 0.0
    weighted = (
        DEFAULT_REWARD_WEIGHTS[term] or {**FINE_TUNING, **ELECTRICAL, **SPREAD, **LIFT}[term]
    ) * values
    assert weighted[1] < weighted[0]  # violating is always worse


def test_fine_yaw_kernel_pays_a_commanded_turn_as_steeply_as_the_speed_kernel():
    """A 0.5 rad/s turn made at 0.2 rad/s (0.3 short) keeps 70 % of the wide yaw kernel and
    17 % of the fine one; at 0.05 rad/s short the fine kernel keeps 95 %. Under a command with
    less yaw rate than ``steer_spin_min_rate`` it pays nothing (the wide kernel holds the yaw)."""
    s = ideal()
    s.command[:, 2] = 0.5
    s.base_ang_vel_b[:, 2] = (0.2, 0.45)
    np.testing.assert_allclose(R.tracking_ang_vel(s, CFG), np.exp(-np.array([0.09, 0.0025]) / 0.25))
    fine = R.tracking_ang_vel_fine(s, CFG)
    np.testing.assert_allclose(fine, np.exp(-np.array([0.09, 0.0025]) / 0.05))
    assert fine[0] < 0.17 and fine[1] > 0.95
    s.command[:, 2] = (-CFG.steer_spin_min_rate, 0.9 * CFG.steer_spin_min_rate)
    s.base_ang_vel_b[:, 2] = s.command[:, 2]
    np.testing.assert_allclose(R.tracking_ang_vel_fine(s, CFG), [1.0, 0.0])


def test_driving_yaw_kernel_pays_turns_at_speed_only():
    """The same fine kernel as ``tracking_ang_vel_fine`` under a turn at 1.5 m/s (forwards or
    backwards), nothing under the same turn at walking pace or in place."""
    s = ideal()
    s.command[:, 2] = 0.5
    s.base_ang_vel_b[:, 2] = 0.4
    s.command[:, 0] = (1.5, -1.5)
    fast = R.tracking_ang_vel_driving(s, CFG)
    np.testing.assert_allclose(fast, R.tracking_ang_vel_fine(s, CFG))
    assert fast[0] == pytest.approx(np.exp(-0.01 / 0.05))
    s.command[:, 0] = (0.9 * CFG.turn_drive_min_speed, 0.0)
    np.testing.assert_allclose(R.tracking_ang_vel_driving(s, CFG), [0.0, 0.0])


def test_fine_tracking_kernel_is_steep_where_the_wide_one_is_flat():
    """0.1 m/s slow costs the wide kernel (sigma 0.25) 4 %, the fine one (0.05) 18 %; at a hard
    climb's 0.8 m/s error the fine kernel pays nothing and leaves the gradient to the wide one."""
    s = ideal()
    s.base_lin_vel_b[0, 0], s.base_lin_vel_b[1, 0] = 0.9, 0.2
    wide, fine = R.tracking_lin_vel(s, CFG), R.tracking_lin_vel_fine(s, CFG)
    np.testing.assert_allclose(wide, np.exp(-np.array([0.01, 0.64]) / 0.25))
    np.testing.assert_allclose(fine, np.exp(-np.array([0.01, 0.64]) / 0.05))
    assert 1.0 - wide[0] < 0.04 and 1.0 - fine[0] > 0.18
    assert fine[1] < 1e-5 < wide[1]
    with pytest.raises(ValueError, match="tracking_fine_sigma must be > 0"):
        RewardConfig(tracking_fine_sigma=0.0)


def test_the_lateral_kernel_charges_an_ignored_sideways_command_alone():
    """Under a pure 0.5 m/s sideways command a robot that does not move sideways keeps 37 % of
    the joint kernel (the forward error is 0) and of the lateral one; the lateral kernel reads
    no forward error: 0.5 m/s too slow forwards costs it nothing."""
    s = ideal()
    s.command[:] = (0.0, 0.5, 0.0)
    s.base_lin_vel_b[:, :2] = ((0.0, 0.0), (0.5, 0.5))
    np.testing.assert_allclose(R.tracking_lin_vel(s, CFG), np.exp(-np.array([0.25, 0.25]) / 0.25))
    np.testing.assert_allclose(R.tracking_lat_vel(s, CFG), [np.exp(-1.0), 1.0])
    # below steer_lateral_min the kernel pays nothing, so standing still under a forward or
    # standing command earns nothing from it (the joint kernel tracks the small vy there)
    s.command[:] = (0.0, 0.9 * CFG.steer_lateral_min, 0.0)
    s.base_lin_vel_b[:, :2] = ((0.0, 0.0), (0.0, 0.9 * CFG.steer_lateral_min))
    np.testing.assert_allclose(R.tracking_lat_vel(s, CFG), [0.0, 0.0])


def test_energy_terms_are_the_mechanical_power_of_each_group():
    s = ideal()
    s.mech_power[:] = np.arange(16.0)
    np.testing.assert_allclose(R.energy_legs(s, CFG), np.arange(16.0)[C.LEG_IDS].sum())
    np.testing.assert_allclose(R.energy_wheels(s, CFG), np.arange(16.0)[C.WHEEL_IDS].sum())


def test_electrical_terms_are_the_motor_models_bus_power_of_each_group():
    """The electrical terms read the bus power of energy.motors' model: a hip held at 7 N m
    without moving costs alpha * 49 W there, and nothing in the mechanical term."""
    from atros_wbc.energy.motors import DEFAULT_MOTORS

    tau = np.zeros((1, 4, 16))
    tau[..., C.LEG_IDS[0]] = 7.0  # a hip holding, 4 physics steps
    dq = np.zeros((1, 4, 16))
    p = DEFAULT_MOTORS.joint_bus_power(tau, dq).mean(axis=1)
    s = ideal()
    s.elec_power[:] = p[0]
    alpha = DEFAULT_MOTORS.joule_coefficient[C.LEG_IDS[0]]
    np.testing.assert_allclose(R.electrical_legs(s, CFG), alpha * 49.0)
    np.testing.assert_allclose(R.electrical_wheels(s, CFG), 0.0)
    np.testing.assert_allclose(R.energy_legs(s, CFG), 0.0)


def test_standing_robots_draw_electrical_power_beyond_their_mechanical_power():
    """In the environment, robots holding their pose do almost no work but their legs' motors
    draw copper loss: the electrical leg power exceeds the mechanical one by alpha tau^2."""
    import torch

    from atros_wbc.energy.motors import DEFAULT_MOTORS
    from atros_wbc.sim import make_env

    env = make_env(2, terrain="flat", seed=0, randomization={"enabled": False})
    for _ in range(50):
        env.step(torch.zeros(2, 16))
    st = env.state
    legs = C.LEG_IDS
    copper = (
        DEFAULT_MOTORS.joule_coefficient * env.sim.substep_sensors[:, :, env.sensors.torque] ** 2
    ).mean(axis=1)
    elec, mech = st.elec_power[:, legs].sum(axis=1), st.mech_power[:, legs].sum(axis=1)
    # per joint max(tau dq + alpha tau^2, 0): within the mechanical power of the copper loss
    assert np.all(copper[:, legs].sum(axis=1) - mech - 1e-9 <= elec)
    assert np.all(elec <= copper[:, legs].sum(axis=1) + mech + 1e-9)
    assert np.all(elec > 3.0 * mech)  # 1 s in, the legs still sag a little (about 30 W of work)
    env.close()


def test_total_is_the_dt_scaled_weighted_sum_and_zero_weights_are_skipped():
    s = ideal()
    violate("lin_vel_z", s)
    weights = {**DEFAULT_REWARD_WEIGHTS, "energy_legs": 0.0}
    cfg = RewardConfig(weights=weights)
    total, terms = R.compute_rewards(s, cfg)
    assert "energy_legs" not in terms
    np.testing.assert_allclose(total, np.sum(list(terms.values()), axis=0))
    np.testing.assert_allclose(terms["lin_vel_z"][1], -2.0 * 0.02 * 0.3**2)


def test_air_timers_report_each_swing_once_at_touchdown():
    dt = 0.02
    air = np.zeros((1, 4))
    contact = np.ones((1, 4), dtype=bool)
    swing = contact.copy()
    swing[0, 1] = False  # wheel 1 lifts for 15 steps
    touchdowns = [R.advance_air_time(air, swing if k < 15 else contact, dt) for k in range(20)]
    landed = np.array([t[0, 1] for t in touchdowns])
    assert np.count_nonzero(landed) == 1
    assert landed[15] == pytest.approx(16 * dt)  # 15 steps in the air, seen on the 16th
    assert all(np.all(t[0, [0, 2, 3]] == 0.0) for t in touchdowns)  # standing wheels never count


def test_feet_air_time_pays_each_step_up_to_the_target_while_commanded():
    s = ideal()
    s.touchdown_air_time[0, 0] = CFG.air_time_target + 0.2  # a long step: capped
    s.touchdown_air_time[1, 0] = CFG.air_time_target - 0.2  # a short, quick one
    s.touchdown_air_time[1, 3] = 0.1  # and another wheel landing in the same step
    np.testing.assert_allclose(
        R.feet_air_time(s, CFG), [CFG.air_time_target, CFG.air_time_target - 0.1]
    )
    s.command[:, :2] = 0.0  # standing still: stepping is not paid
    np.testing.assert_allclose(R.feet_air_time(s, CFG), [0.0, 0.0])


def test_trot_contact_pays_one_diagonal_pair_on_the_ground():
    s = ideal()
    s.wheel_contact[0] = (True, False, False, True)  # FR + RL down: trot phase
    s.wheel_contact[1] = (True, True, False, False)  # both front wheels: a bound/pace, not trot
    np.testing.assert_allclose(R.trot_contact(s, CFG), [1.0, 0.0])
    s.wheel_contact[1] = (False, True, True, False)  # FL + RR: the other trot phase
    np.testing.assert_allclose(R.trot_contact(s, CFG), [1.0, 1.0])
    s.wheel_contact[:] = True  # all four down (standing) is not a trot
    np.testing.assert_allclose(R.trot_contact(s, CFG), [0.0, 0.0])


def test_steering_trot_pays_a_trot_under_lateral_and_turn_in_place_commands_only():
    s = ideal()
    s.wheel_contact[0] = (True, False, False, True)  # FR + RL down: a trot phase
    s.wheel_contact[1] = (False, True, True, False)  # FL + RR down: the other phase
    s.command[:] = (1.0, 0.0, 1.0)  # driving forwards and turning: rolling's job
    np.testing.assert_allclose(R.steering_trot(s, CFG), [0.0, 0.0])
    s.command[0] = (0.5, -0.3, 0.0)  # a sideways component
    s.command[1] = (0.2, 0.0, -0.8)  # a turn almost in place
    np.testing.assert_allclose(R.steering_trot(s, CFG), [1.0, 1.0])
    s.command[0] = (0.0, CFG.steer_lateral_min * 0.9, 0.0)  # below the lateral threshold
    s.command[1] = (0.0, 0.0, CFG.steer_spin_min_rate * 0.9)  # a turn too slow to need steps
    np.testing.assert_allclose(R.steering_trot(s, CFG), [0.0, 0.0])
    s.command[:] = (0.0, 0.5, 0.0)
    s.wheel_contact[0] = True  # rolling on all four: no steps
    s.wheel_contact[1] = (True, True, False, False)  # a bound, not a trot
    np.testing.assert_allclose(R.steering_trot(s, CFG), [0.0, 0.0])


def test_steering_steps_pay_touchdowns_under_steering_commands_only():
    s = ideal()
    s.touchdown_air_time[:, 0] = CFG.air_time_target + 0.2  # a long step: capped
    s.touchdown_air_time[:, 2] = 0.1
    s.command[0] = (0.0, 0.4, 0.0)  # sideways
    s.command[1] = (1.0, 0.0, 0.5)  # forwards, turning: rolling's job
    np.testing.assert_allclose(R.steering_steps(s, CFG), [CFG.air_time_target + 0.1, 0.0])
    s.command[1] = (0.0, 0.0, -1.0)  # a turn in place
    np.testing.assert_allclose(R.steering_steps(s, CFG), [CFG.air_time_target + 0.1] * 2)


def test_strides_are_each_swings_displacement_in_the_heading_frame_at_touchdown():
    """Wheel 1 of a robot heading along world +y (yaw 90 deg) lifts at (1, 2), swings 0.1 m to
    world -x (the robot's left) and lands: its stride is (0, +0.1) in the heading frame, once;
    a rolling wheel's travel on the ground is never a stride."""
    liftoff = np.zeros((1, 4, 2))
    wheels = np.tile([1.0, 2.0], (1, 4, 1))
    contact = np.ones((1, 4), dtype=bool)
    yaw = np.array([np.pi / 2])
    none = np.zeros((1, 4), dtype=bool)
    assert np.all(R.advance_liftoff(liftoff, wheels, contact, none, yaw) == 0.0)
    np.testing.assert_allclose(liftoff, wheels)  # the touching wheels' last ground positions
    contact[0, 1] = False
    for _ in range(5):  # wheel 1 in the air, moving; the others roll 1 cm a step along +y
        wheels[0, 1, 0] -= 0.02
        wheels[0, [0, 2, 3], 1] += 0.01
        assert np.all(R.advance_liftoff(liftoff, wheels, contact, none, yaw) == 0.0)
    np.testing.assert_allclose(liftoff[0, 1], (1.0, 2.0))
    contact[0, 1] = True
    landed = np.zeros((1, 4), dtype=bool)
    landed[0, 1] = True
    stride = R.advance_liftoff(liftoff, wheels, contact, landed, yaw)
    np.testing.assert_allclose(stride[0, 1], (0.0, 0.1), atol=1e-12)
    assert np.all(stride[0, [0, 2, 3]] == 0.0)
    np.testing.assert_allclose(liftoff[0, 1], (0.9, 2.0))  # its next stride starts here


def test_needless_lift_counts_lifted_wheels_under_straight_commands_off_step_tiles():
    """Env 0 drives straight with two wheels in the air, env 1 stands with one: 2 and 1. A
    sideways command, a turn in place or while driving (stepping is the steering terms' job, and
    a lifted wheel helps a skid-steered turn) or a step tile (where climbing lifts wheels)
    charges nothing."""
    s = ideal()
    s.command[:] = ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    s.wheel_contact[0, [0, 3]] = False
    s.wheel_contact[1, 2] = False
    np.testing.assert_allclose(R.needless_lift(s, CFG), [2.0, 1.0])
    s.command[0, 1] = CFG.steer_lateral_min  # sideways
    s.command[1, 2] = -CFG.steer_spin_min_rate  # a turn in place
    np.testing.assert_allclose(R.needless_lift(s, CFG), [0.0, 0.0])
    s.command[:] = ((1.0, 0.0, CFG.steer_spin_min_rate), (0.5, 0.0, -1.0))  # turns while driving
    np.testing.assert_allclose(R.needless_lift(s, CFG), [0.0, 0.0])
    s.command[:] = ((1.0, 0.9 * CFG.steer_lateral_min, 0.9 * CFG.steer_spin_min_rate),) * 2
    np.testing.assert_allclose(R.needless_lift(s, CFG), [2.0, 1.0])
    s.on_steps = np.array([True, False])
    np.testing.assert_allclose(R.needless_lift(s, CFG), [0.0, 1.0])


def test_steering_stride_pays_steps_to_the_commanded_side_and_charges_steps_back():
    s = ideal()
    s.command[:] = (0.0, 0.4, 0.0)  # sideways, to the left
    s.touchdown_stride[0, 0] = (0.05, 0.08)  # a step to the left (its forward part is not paid)
    s.touchdown_stride[0, 3] = (0.0, 0.5)  # a long one: capped
    s.touchdown_stride[1, 2] = (0.0, -0.06)  # a step to the right: charged
    np.testing.assert_allclose(R.steering_stride(s, CFG), [0.08 + CFG.stride_max, -0.06])
    s.command[:, 1] = -0.4  # to the right: the same strides the other way round
    np.testing.assert_allclose(R.steering_stride(s, CFG), [-0.08 - CFG.stride_max, 0.06])
    s.command[:] = (1.0, 0.9 * CFG.steer_lateral_min, 0.0)  # no sideways command: nothing
    np.testing.assert_allclose(R.steering_stride(s, CFG), [0.0, 0.0])
    s.command[:] = (0.0, 0.0, 1.0)  # a turn in place is not a sideways command either
    np.testing.assert_allclose(R.steering_stride(s, CFG), [0.0, 0.0])
    with pytest.raises(ValueError, match="stride_max"):
        RewardConfig(stride_max=0.0)


def test_step_posture_scale_scales_the_posture_penalties_on_step_tiles_only():
    s = ideal()
    for term in R.POSTURE_TERMS:  # both envs break every posture term alike
        violate(term, s)
        s.base_lin_vel_b[0], s.base_ang_vel_b[0] = s.base_lin_vel_b[1], s.base_ang_vel_b[1]
        s.projected_gravity[0], s.base_height[0] = s.projected_gravity[1], s.base_height[1]
    weights = dict.fromkeys((*R.POSTURE_TERMS, "joint_torques"), -1.0)
    s.tau[:] = 3.0  # a term outside the posture set, the same in both envs
    s.on_steps = np.array([False, True])  # env 1 on a stair tile
    config = RewardConfig(weights=weights, step_posture_scale=0.1, only_positive=False)
    _, terms = R.compute_rewards(s, config)
    for term in R.POSTURE_TERMS:
        assert terms[term][0] < 0.0, term
        assert terms[term][1] == pytest.approx(0.1 * terms[term][0], rel=1e-12), term
    assert terms["joint_torques"][1] == terms["joint_torques"][0]
    _, unscaled = R.compute_rewards(s, replace(config, step_posture_scale=1.0))
    assert all(unscaled[term][1] == unscaled[term][0] for term in R.POSTURE_TERMS)
    with pytest.raises(ValueError, match="step_posture_scale"):
        RewardConfig(step_posture_scale=1.5)


def test_stance_slip_is_the_squared_speed_of_touching_wheels():
    s = ideal()  # all four wheels touch, moving at 1 m/s
    s.wheel_contact[1, :2] = False  # env 1: two wheels swinging (their speed does not count)
    s.wheel_vel[:, 3] = (0.3, 0.4, 0.0)  # 0.5 m/s
    np.testing.assert_allclose(R.stance_slip(s, CFG), [3 + 0.25, 1 + 0.25])


def test_riser_lift_pays_the_share_of_a_near_riser_cleared():
    s = ideal()
    assert np.all(R.riser_lift(s, CFG) == 0.0)  # flat: no riser, nothing to pay
    s.wheel_riser[:, 0] = 0.13  # a 13 cm riser in reach of the front-right wheel
    s.wheel_clearance[1, 0] = 0.065  # env 1 lifted it half way, env 0 did not
    s.wheel_riser[:, 1] = 0.04  # one a tyre rolls over: never paid
    s.wheel_clearance[:, 1] = 0.04
    np.testing.assert_allclose(R.riser_lift(s, CFG), [0.0, 0.5])
    s.wheel_clearance[1, 0] = 0.3  # lifted beyond the riser: capped at 1
    assert R.riser_lift(s, CFG)[1] == pytest.approx(1.0)
    s.command[1, :2] = 0.0  # standing still is not stepping
    assert R.riser_lift(s, CFG)[1] == 0.0


def test_riser_lift_trailing_pays_the_rear_pair_forwards_and_the_front_pair_backwards():
    s = ideal()
    assert np.all(R.riser_lift_trailing(s, CFG) == 0.0)  # flat
    s.wheel_riser[:] = 0.13  # a 13 cm riser in reach of every wheel
    s.wheel_clearance[:] = [0.13, 0.0, 0.065, 0.0]  # FR cleared it, RR half way
    s.command[0, :2] = (0.5, 0.0)  # forwards: the rear pair trails
    s.command[1, :2] = (-0.5, 0.0)  # backwards: the front pair trails
    np.testing.assert_allclose(R.riser_lift_trailing(s, CFG), [0.5, 1.0])
    np.testing.assert_allclose(R.riser_lift(s, CFG), [1.5, 1.5])  # all four wheels
    assert DEFAULT_REWARD_WEIGHTS["riser_lift_trailing"] == 0.0  # a stage turns it on


def test_wheel_spread_charges_the_squared_excess_over_its_limit():
    s = ideal()
    s.wheel_spread[:] = (CFG.max_wheel_spread, CFG.max_wheel_spread + 0.14)
    assert R.wheel_spread(s, CFG) == pytest.approx([0.0, 0.14**2])


def test_a_fall_costs_its_full_termination_weight_after_the_clip():
    """The termination term is added after the clip at zero (legged_gym): a falling robot
    whose other terms sum to something small still pays the whole ``-2 x dt``; summing it
    before the clip (the old order) erased most of it."""
    s = ideal()
    s.terminated[1] = True
    s.base_lin_vel_b[1, 0] = 0.5  # tracking pays less: the shaped sum stays positive
    total, terms = R.compute_rewards(s, CFG)
    shaped = sum(v for name, v in terms.items() if name != "termination")
    assert terms["termination"][1] == pytest.approx(-2.0 * 0.02)
    assert 0.0 < shaped[1] < 2.0 * 0.02  # the case where clipping the whole sum erases a fall
    assert total[1] == pytest.approx(shaped[1] - 0.04)
    assert total[1] < 0.0  # clipping the sum would have given max(shaped - 0.04, 0) = 0
    assert total[0] == pytest.approx(max(sum(v for v in terms.values())[0], 0.0))
