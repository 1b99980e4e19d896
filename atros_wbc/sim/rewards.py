"""Reward terms: each a small named function of batched arrays, weighted by ``RewardConfig``.

HIMLoco's structure (velocity tracking, base height and orientation, vertical and roll-pitch
rates, joint accelerations and torques, action smoothness, collisions, foot clearance) plus wheel
terms (lateral wheel slip, wheel acceleration) and the paper's energy-aware term (mechanical power
sum |tau * dq| for the leg and the wheel groups), and its electrical counterpart (the motors' bus
power, copper loss included). Every function returns ``(N,)``; its sign is
positive for terms meant as rewards and the weight carries the sign of a penalty.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from atros_wbc.arrays import Array, constant, dot3, namespace
from atros_wbc.robot.constants import (
    FRONT_LEGS,
    JOINT_RANGE,
    LEG_IDS,
    REAR_LEGS,
    WHEEL_IDS,
    WHEEL_RADIUS,
)
from atros_wbc.sim.config import RewardConfig


@dataclass
class RewardInputs:
    """Everything the reward terms read, for ``N`` environments after one policy step.

    Frames: ``_b`` = base (body) frame, otherwise world. Joint arrays in model order.
    """

    command: np.ndarray  # (N, 3) vx, vy [m/s], yaw rate [rad/s], body frame
    base_lin_vel_b: np.ndarray  # (N, 3) m/s
    base_ang_vel_b: np.ndarray  # (N, 3) rad/s
    projected_gravity: np.ndarray  # (N, 3) unit gravity direction in the base frame
    base_height: np.ndarray  # (N,) m, base above the terrain under it
    q: np.ndarray  # (N, 16) rad
    dq: np.ndarray  # (N, 16) rad/s
    dq_prev: np.ndarray  # (N, 16) rad/s, one policy step earlier
    tau: np.ndarray  # (N, 16) N m, applied at the last physics step
    mech_power: np.ndarray  # (N, 16) W, mean over the physics steps of |tau * dq|
    elec_power: np.ndarray  # (N, 16) W, mean over the physics steps of the motors' bus power
    action: np.ndarray  # (N, 16)
    last_action: np.ndarray  # (N, 16)
    last_last_action: np.ndarray  # (N, 16)
    wheel_contact: np.ndarray  # (N, 4) bool
    wheel_vel: np.ndarray  # (N, 4, 3) m/s, wheel-centre velocity
    wheel_axle: np.ndarray  # (N, 4, 3) unit axle directions
    wheel_clearance: np.ndarray  # (N, 4) m, tyre bottom above the terrain
    wheel_force_w: np.ndarray  # (N, 4, 3) N, net ground contact force on each wheel, world
    wheel_riser: np.ndarray  # (N, 4) m, height of the highest ground near each wheel above it
    wheel_spread: np.ndarray  # (N,) m, front pair's wheel centres ahead of the rear pair's,
    # along the trunk's heading in the horizontal plane (0.39 m standing at the default pose)
    touchdown_air_time: np.ndarray  # (N, 4) s, air time of wheels that touched down this step
    touchdown_stride: np.ndarray  # (N, 4, 2) m, horizontal displacement of the wheels that
    # touched down this step since they left the ground, heading frame (x along the trunk's
    # yaw, y to its left); 0 for the others (advance_liftoff)
    collisions: np.ndarray  # (N, C) bool, non-wheel bodies touching the ground
    terminated: np.ndarray  # (N,) bool, fell this step
    dt: float  # policy period [s]
    on_steps: np.ndarray | None = None  # (N,) bool, the env's tile is a stair or curb tile
    # (STEP_TERRAINS: privileged, the reward may read it); None: none is


_c = constant
_LEG_MID = (JOINT_RANGE[LEG_IDS, 0] + JOINT_RANGE[LEG_IDS, 1]) / 2  # rad
_LEG_HALF_RANGE = (JOINT_RANGE[LEG_IDS, 1] - JOINT_RANGE[LEG_IDS, 0]) / 2  # rad

RewardFn = Callable[[RewardInputs, RewardConfig], Array]


def _lin_vel_error_sq(s: RewardInputs) -> Array:
    """``(N,)`` squared horizontal velocity error [(m/s)^2], command minus base, body frame."""
    xp = namespace(s.q)
    return xp.sum((s.command[:, :2] - s.base_lin_vel_b[:, :2]) ** 2, axis=1)


def tracking_lin_vel(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.exp(-_lin_vel_error_sq(s) / c.tracking_sigma)


def tracking_lin_vel_fine(s: RewardInputs, c: RewardConfig) -> Array:
    """``tracking_lin_vel`` with the narrower ``tracking_fine_sigma``: steep near zero error,
    where the wide kernel is flat (0.1 m/s slow costs 4 % of it at sigma 0.25, 18 % of this one
    at 0.05), and ~0 at the large errors of a hard climb, which it leaves to the wide kernel."""
    xp = namespace(s.q)
    return xp.exp(-_lin_vel_error_sq(s) / c.tracking_fine_sigma)


def tracking_lat_vel(s: RewardInputs, c: RewardConfig) -> Array:
    """The lateral speed's own kernel (``tracking_sigma``), body frame, under a sideways command
    (``|vy| >= steer_lateral_min``) only: in the joint kernel of ``tracking_lin_vel`` a sideways
    error shares one exponent with the forward error, so a robot that rolls well and never moves
    sideways keeps most of it (37 % under a pure 0.5 m/s sideways command, as much as at 0.5 m/s
    too slow forwards). Paid under every command, it paid about 0.7 per second for standing
    still under the many with little ``vy`` (the recipe's fourth run), whatever the legs did."""
    xp = namespace(s.q)
    kernel = xp.exp(-((s.command[:, 1] - s.base_lin_vel_b[:, 1]) ** 2) / c.tracking_sigma)
    return kernel * _sideways_command(s, c)


def tracking_ang_vel(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.exp(-((s.command[:, 2] - s.base_ang_vel_b[:, 2]) ** 2) / c.tracking_sigma)


def tracking_ang_vel_fine(s: RewardInputs, c: RewardConfig) -> Array:
    """``tracking_ang_vel`` with the narrower ``tracking_fine_sigma`` [(rad/s)^2], under a turn
    command only (``|yaw rate| >= steer_spin_min_rate``): the yaw kernel as steep near the
    commanded turn as ``tracking_lin_vel_fine`` is near the commanded speed. With the fine speed
    kernel alone a turn while driving (skid steering, which drags the wheels sideways and slows
    the trunk a little) costs more in the speed kernels than it earns in the wide yaw kernel
    (0.3 rad/s short of a 0.5 rad/s turn costs that kernel 30 %). Paid under every command, it
    paid for holding the yaw still under the many commands with little yaw rate: the sixth
    run's first start, with it so, turned at 0.00-0.02 of a 1 rad/s command at iterations 500
    and 750, where the fifth run turned at 0.32 and 0.63 (``screen.py --courses steer``)."""
    xp = namespace(s.q)
    turn = xp.abs(s.command[:, 2]) >= c.steer_spin_min_rate
    error = (s.command[:, 2] - s.base_ang_vel_b[:, 2]) ** 2
    return xp.exp(-error / c.tracking_fine_sigma) * turn


def tracking_ang_vel_driving(s: RewardInputs, c: RewardConfig) -> Array:
    """``tracking_ang_vel_fine`` under a turn command while driving fast only (``|yaw rate| >=
    steer_spin_min_rate`` at ``|vx| >= turn_drive_min_speed`` [m/s]): its weight adds to the fine
    yaw kernel's where skid steering is hardest, a gentle turn at speed, and leaves the turns in
    place and at walking pace as they were. The recipe's polish and its five variants turned
    weakest at 1.5 m/s and 0.5 rad/s (0.73-0.87 of the command over checkpoints), steering by
    braking the inner rear wheel while the trunk sped up; doubling the fine yaw kernel under
    every turn (variant C) lost the turns in place instead (``docs/training-log.md``)."""
    xp = namespace(s.q)
    fast = xp.abs(s.command[:, 0]) >= c.turn_drive_min_speed
    return tracking_ang_vel_fine(s, c) * fast


def lin_vel_z(s: RewardInputs, c: RewardConfig) -> Array:
    return s.base_lin_vel_b[:, 2] ** 2


def ang_vel_xy(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.sum(s.base_ang_vel_b[:, :2] ** 2, axis=1)


def orientation(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.sum(s.projected_gravity[:, :2] ** 2, axis=1)


def base_height(s: RewardInputs, c: RewardConfig) -> Array:
    return (s.base_height - c.base_height_target) ** 2


def joint_acc(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    acc = (s.dq[:, _c(LEG_IDS, s.q)] - s.dq_prev[:, _c(LEG_IDS, s.q)]) / s.dt
    return xp.sum(acc**2, axis=1)


def joint_torques(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.sum(s.tau[:, _c(LEG_IDS, s.q)] ** 2, axis=1)


def action_rate(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.sum((s.action - s.last_action) ** 2, axis=1)


def action_smoothness(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.sum((s.action - 2.0 * s.last_action + s.last_last_action) ** 2, axis=1)


def collision(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.astype(xp.sum(s.collisions, axis=1), xp.float64)


def foot_clearance(s: RewardInputs, c: RewardConfig) -> Array:
    """Swinging (airborne) wheels: squared height error times horizontal wheel speed."""
    xp = namespace(s.q)
    speed = xp.linalg.vector_norm(s.wheel_vel[:, :, :2], axis=2)
    err = (s.wheel_clearance - c.foot_clearance_target) ** 2
    return xp.sum(xp.where(s.wheel_contact, 0.0, err * speed), axis=1)


def _commanded_to_move(s: RewardInputs) -> Array:
    """``(N,)`` a horizontal command above 0.1 m/s is given (stepping terms pay only then)."""
    xp = namespace(s.q)
    return xp.linalg.vector_norm(s.command[:, :2], axis=1) > 0.1


def feet_air_time(s: RewardInputs, c: RewardConfig) -> Array:
    """Steps: at each touchdown, the swing's air time [s] up to ``air_time_target``, while a
    horizontal command is given. (legged_gym pays ``t_air - target``, which charges the short
    first steps that exploration produces; a braked-wheel Go2W trained with it stood still.)"""
    return _touchdown_air_time(s, c) * _commanded_to_move(s)


def _touchdown_air_time(s: RewardInputs, c: RewardConfig) -> Array:
    """``(N,)`` the air time [s] of the wheels that touched down this step, each capped at
    ``air_time_target``, summed."""
    xp = namespace(s.q)
    return xp.sum(xp.minimum(s.touchdown_air_time, c.air_time_target), axis=1)


def trot_contact(s: RewardInputs, c: RewardConfig) -> Array:
    """1 while exactly one diagonal pair (FR+RL or FL+RR) touches the ground and a horizontal
    command is given: a trot's contact pattern, without a gait clock."""
    xp = namespace(s.q)
    return xp.astype(_trot_phase(s) & _commanded_to_move(s), xp.float64)


def _trot_phase(s: RewardInputs) -> Array:
    """``(N,)`` exactly one diagonal pair (FR+RL or FL+RR) touches the ground."""
    fr, fl, rr, rl = (s.wheel_contact[:, i] for i in range(4))
    return (fr == rl) & (fl == rr) & (fr != fl)


def _sideways_command(s: RewardInputs, c: RewardConfig) -> Array:
    """``(N,)`` the command asks for a sideways speed of at least ``steer_lateral_min`` [m/s]."""
    xp = namespace(s.q)
    return xp.abs(s.command[:, 1]) >= c.steer_lateral_min


def _steering_command(s: RewardInputs, c: RewardConfig) -> Array:
    """``(N,)`` the command asks for what rolling wheels cannot do: a sideways speed of at
    least ``steer_lateral_min`` [m/s], or a turn of at least ``steer_spin_min_rate`` [rad/s]
    at a forward speed below ``steer_spin_max_speed`` [m/s] (a turn in place, where skid
    steering sits in its dead band)."""
    xp = namespace(s.q)
    cmd = s.command
    spin = (xp.abs(cmd[:, 0]) < c.steer_spin_max_speed) & (
        xp.abs(cmd[:, 2]) >= c.steer_spin_min_rate
    )
    return _sideways_command(s, c) | spin


def steering_trot(s: RewardInputs, c: RewardConfig) -> Array:
    """:func:`trot_contact` under a steering command only (:func:`_steering_command`): the
    hybrid's prior for the motions its wheels cannot make. A Go2W's wheels roll along the
    body x axis, so a sideways command is tracked by stepping and a turn in place by lifting
    wheels out of the skid; exploring with Gaussian noise from a rolling policy rarely finds
    a stepping gait (the recipe's first run tracked 0-1 % of a lateral command after 23 M
    samples). 0 under forward commands, however fast the turn, where rolling does the job
    (``steer_spin_max_speed`` raised past the forward range counts every turn)."""
    xp = namespace(s.q)
    return xp.astype(_trot_phase(s) & _steering_command(s, c), xp.float64)


def steering_steps(s: RewardInputs, c: RewardConfig) -> Array:
    """:func:`feet_air_time` under a steering command only (:func:`_steering_command`): at each
    touchdown the swing's air time [s] up to ``air_time_target``. A single lifted wheel earns
    it, which Gaussian exploration finds far sooner than :func:`steering_trot`'s coordinated
    diagonal pair; once a wheel lifts, a hip swinging it sideways moves the base and the
    tracking reward takes over."""
    return _touchdown_air_time(s, c) * _steering_command(s, c)


def steering_stride(s: RewardInputs, c: RewardConfig) -> Array:
    """Steps to the commanded side: at each touchdown, the wheel's stride since it left the
    ground (``touchdown_stride``) along the side of a sideways command (heading-frame y times
    the sign of ``vy``) [m], within +-``stride_max``, summed over the wheels, while ``|vy| >=
    steer_lateral_min``. A Go2W moves sideways by stepping (its wheels roll along the body x
    axis), and a step that lands to the side pays here whether or not the trunk has followed
    yet, where the tracking kernels pay only once it does (the recipe's third and fourth runs,
    paid for steps under sideways commands, tracked 0.00-0.02 of them). A stride back is charged
    as much, so a leg swung out and back earns nothing; a stance wheel that skids sideways
    earns nothing either (it is not in the air)."""
    xp = namespace(s.q)
    along = s.touchdown_stride[:, :, 1] * xp.sign(s.command[:, 1])[:, None]
    stride = xp.sum(xp.clip(along, -c.stride_max, c.stride_max), axis=1)
    return stride * _sideways_command(s, c)


def needless_lift(s: RewardInputs, c: RewardConfig) -> Array:
    """Wheels in the air where rolling does the job: the count of wheels off the ground under a
    straight command (a sideways speed below ``steer_lateral_min`` [m/s] and a yaw rate below
    ``steer_spin_min_rate`` [rad/s]; standing still included), off step tiles (``s.on_steps``:
    stairs and curbs are climbed with lifted wheels by design). The steering terms pay for
    steps where the wheels cannot make the motion; this charges the steps where they can. A
    turn is left free, in place or while driving: on the square wheelbase a skid-steered turn
    drags every wheel sideways, and a lifted wheel takes its friction out of the yaw moment
    (``docs/training-log.md``, "Why turning is hard"). A policy that has learnt to step
    sideways or to lift wheels in its turns carries the steps onto the straight (the recipe's
    fifth run, ``screen.py --courses roll``: a wheel off the ground in up to 7 % of the time
    driving straight at iterations 1,000-1,500, 51-85 % at 2,000-2,500 once it stepped
    sideways, the electrical cost of transport at 1 m/s 0.15 then 0.34; 5-8 % and 0.19 again
    at 2,900-3,000), where the energy terms charge a few hundredths per second for it."""
    xp = namespace(s.q)
    cmd = s.command
    straight = (xp.abs(cmd[:, 1]) < c.steer_lateral_min) & (
        xp.abs(cmd[:, 2]) < c.steer_spin_min_rate
    )
    if s.on_steps is not None:
        straight = straight & ~s.on_steps
    lifted = xp.sum(xp.astype(~s.wheel_contact, xp.float64), axis=1)
    return lifted * straight


def stance_slip(s: RewardInputs, c: RewardConfig) -> Array:
    """Squared horizontal speed of touching wheels [m^2/s^2]: sliding, when they are braked."""
    xp = namespace(s.q)
    speed2 = xp.sum(s.wheel_vel[:, :, :2] ** 2, axis=2)
    return xp.sum(xp.where(s.wheel_contact, speed2, 0.0), axis=1)


def wheel_stumble(s: RewardInputs, c: RewardConfig) -> Array:
    """Count of wheels pushed mostly horizontally by the ground, ``|F_xy| > stumble_ratio *
    |F_z|`` (net contact force, world frame): a tyre rammed into a riser or block face without
    the traction that would lift it (legged_gym's ``feet_stumble``, threshold 5 there)."""
    xp = namespace(s.q)
    force = s.wheel_force_w
    horizontal = xp.linalg.vector_norm(force[:, :, :2], axis=2)
    return xp.astype(
        xp.sum(horizontal > c.stumble_ratio * xp.abs(force[:, :, 2]), axis=1), xp.float64
    )


def riser_lift(s: RewardInputs, c: RewardConfig) -> Array:
    """Wheels lifted at a riser: for each wheel with ground at least ``riser_min_height``
    higher within reach (``SimState.wheel_riser``, from the terrain: privileged), the share of
    that riser its tyre bottom has cleared, in [0, 1], while a horizontal command is given.
    Rolling wheels climb steps up to about their radius; higher risers need a leg lifted, which
    a blind robot exploring with Gaussian noise rarely finds on its own. 0 on flat ground, on
    treads away from a riser and going down (the ground near a wheel is then not higher)."""
    xp = namespace(s.q)
    return xp.sum(_riser_cleared(s, c), axis=1) * _commanded_to_move(s)


def _riser_cleared(s: RewardInputs, c: RewardConfig) -> Array:
    """``(N, 4)`` share in [0, 1] of the riser within reach that each tyre bottom has cleared;
    0 for wheels with no riser higher than ``riser_min_height`` near them."""
    xp = namespace(s.q)
    riser = s.wheel_riser
    near = riser > c.riser_min_height
    cleared = xp.clip(s.wheel_clearance / xp.where(near, riser, 1.0), 0.0, 1.0)
    return xp.where(near, cleared, 0.0)


def riser_lift_trailing(s: RewardInputs, c: RewardConfig) -> Array:
    """:func:`riser_lift` of the trailing pair only: the rear wheels while the command drives
    forwards (``vx > 0``, body frame), the front wheels while it drives backwards. The trailing
    pair meets each riser with the leading pair already up and the weight on itself; on box
    stairs the shipped policies lift the leading pair and leave the trailing one against the
    last riser, so this term pays for that lift on its own weight."""
    xp = namespace(s.q)
    forward = s.command[:, :1] > 0.0
    trailing = xp.where(forward, _c(REAR_LEGS, s.q), _c(FRONT_LEGS, s.q))
    cleared = xp.where(trailing, _riser_cleared(s, c), 0.0)
    return xp.sum(cleared, axis=1) * _commanded_to_move(s)


def wheel_spread(s: RewardInputs, c: RewardConfig) -> Array:
    """Squared excess [m^2] of the front-to-rear wheel distance over ``max_wheel_spread``:
    legs stretched apart. Box-stair policies stall at the top riser in that posture (the leading
    pair driven on over the landing, the trailing pair's wheels spinning against the riser, 0.64
    m apart: ``evaluate_policy``'s ``stall_wheelbase_m``), from which a rear leg cannot lift."""
    xp = namespace(s.q)
    return xp.clip(s.wheel_spread - c.max_wheel_spread, 0.0, None) ** 2


def joint_limits(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    half = _c(_LEG_HALF_RANGE, s.q) * c.soft_joint_limit
    q = s.q[:, _c(LEG_IDS, s.q)]
    mid = _c(_LEG_MID, s.q)
    return xp.sum(xp.clip(xp.abs(q - mid) - half, 0.0, None), axis=1)


def wheel_lateral_slip(s: RewardInputs, c: RewardConfig) -> Array:
    """Squared velocity of touching wheels along their axles (sideways skidding) [m^2/s^2]."""
    xp = namespace(s.q)
    lateral = dot3(s.wheel_vel, s.wheel_axle)
    return xp.sum(xp.where(s.wheel_contact, lateral**2, 0.0), axis=1)


def wheel_acc(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    acc = (s.dq[:, _c(WHEEL_IDS, s.q)] - s.dq_prev[:, _c(WHEEL_IDS, s.q)]) / s.dt
    return xp.sum(acc**2, axis=1)


def _joint_sum(values: Array, ids: np.ndarray) -> Array:
    """``(N,)`` sum of ``values (N, 16)`` over the joints ``ids`` (model order)."""
    return namespace(values).sum(values[:, _c(ids, values)], axis=1)


def energy_legs(s: RewardInputs, c: RewardConfig) -> Array:
    """Mechanical power of the 12 leg motors, sum |tau * dq| [W] (mean over the policy step)."""
    return _joint_sum(s.mech_power, LEG_IDS)


def energy_wheels(s: RewardInputs, c: RewardConfig) -> Array:
    """Mechanical power of the 4 wheel motors, sum |tau * dq| [W]."""
    return _joint_sum(s.mech_power, WHEEL_IDS)


def electrical_legs(s: RewardInputs, c: RewardConfig) -> Array:
    """Electrical power the 12 leg motors draw [W]: mechanical power plus copper loss
    (``alpha tau^2``), generation clipped per joint, from the one motor model of
    :mod:`atros_wbc.energy.motors` (mean over the policy step). Holding torque costs here even
    where it does no work."""
    return _joint_sum(s.elec_power, LEG_IDS)


def electrical_wheels(s: RewardInputs, c: RewardConfig) -> Array:
    """Electrical power the 4 wheel motors draw [W] (as :func:`electrical_legs`)."""
    return _joint_sum(s.elec_power, WHEEL_IDS)


def termination(s: RewardInputs, c: RewardConfig) -> Array:
    xp = namespace(s.q)
    return xp.astype(s.terminated, xp.float64)


REWARD_TERMS: dict[str, RewardFn] = {
    fn.__name__: fn
    for fn in (
        tracking_lin_vel,
        tracking_lin_vel_fine,
        tracking_lat_vel,
        tracking_ang_vel,
        tracking_ang_vel_fine,
        tracking_ang_vel_driving,
        lin_vel_z,
        ang_vel_xy,
        orientation,
        base_height,
        joint_acc,
        joint_torques,
        action_rate,
        action_smoothness,
        collision,
        foot_clearance,
        feet_air_time,
        trot_contact,
        steering_trot,
        steering_steps,
        steering_stride,
        needless_lift,
        stance_slip,
        wheel_stumble,
        riser_lift,
        riser_lift_trailing,
        wheel_spread,
        joint_limits,
        wheel_lateral_slip,
        wheel_acc,
        energy_legs,
        energy_wheels,
        electrical_legs,
        electrical_wheels,
        termination,
    )
}


POSTURE_TERMS: tuple[str, ...] = ("lin_vel_z", "ang_vel_xy", "orientation", "base_height")
"""The posture penalties that ``RewardConfig.step_posture_scale`` scales on step tiles: a climb
pitches the trunk, lifts it riser by riser (0.2 m/s upwards at 0.5 m/s on 13 cm / 0.30 m
stairs) and rocks it, and at full weight these terms charge the climbing posture itself
(../shared/reference/stairs_learning.md section 9, item 4; peers scale them by 0.1 above 6 cm
risers)."""


def compute_rewards(s: RewardInputs, config: RewardConfig) -> tuple[Array, dict[str, Array]]:
    """Total reward ``(N,)`` and each weighted term ``{name: (N,)}`` (terms with weight 0 are
    skipped). Weighted terms are scaled by the policy period when ``config.scale_by_dt``, the
    :data:`POSTURE_TERMS` by ``config.step_posture_scale`` on step tiles (``s.on_steps``). With
    ``config.only_positive`` the sum of every term but ``termination`` is clipped at 0 and the
    termination term added after the clip, so a fall is never erased by the clip."""
    xp = namespace(s.q)
    scale = s.dt if config.scale_by_dt else 1.0
    terms = {
        name: weight * scale * REWARD_TERMS[name](s, config)
        for name, weight in config.weights.items()
        if weight != 0.0
    }
    if config.step_posture_scale != 1.0 and s.on_steps is not None:
        steps = xp.astype(s.on_steps, xp.float64)
        posture = 1.0 - (1.0 - config.step_posture_scale) * steps
        for name in POSTURE_TERMS:
            if name in terms:
                terms[name] = terms[name] * posture
    shaped = [value for name, value in terms.items() if name != "termination"]
    if not shaped:
        total = xp.zeros_like(s.q[:, 0])
    elif xp is np:
        total = np.sum(shaped, axis=0)
    else:
        total = xp.sum(xp.stack(shaped), axis=0)
    if config.only_positive:
        total = xp.clip(total, 0.0, None)
    if "termination" in terms:  # after the clip (legged_gym): a fall always costs its weight
        total = total + terms["termination"]
    return total, terms


def advance_air_time(air_time: Array, contact: Array, dt: float) -> Array:
    """Advance the wheels' air timers ``(N, 4)`` [s] in place by one policy period ``dt``;
    returns the air time of the wheels that touched down this step (0 for the others)."""
    xp = namespace(air_time)
    air_time += dt
    touchdown = xp.where(contact & (air_time > dt), air_time, 0.0)
    air_time[contact] = 0.0
    return touchdown


def advance_liftoff(
    liftoff_xy: Array, wheel_xy: Array, contact: Array, touchdown: Array, yaw: Array
) -> Array:
    """Advance the wheels' last ground positions ``liftoff_xy`` ``(N, 4, 2)`` [m, world] in
    place to the touching wheels' centres ``wheel_xy`` (``contact``: ``(N, 4)`` bool); returns
    the stride of the wheels that touched down this step (``touchdown``, ``(N, 4)`` bool): their
    horizontal displacement since they were last on the ground, in the heading frame of the
    trunk's yaw ``yaw`` ``(N,)`` [rad] (x forwards, y to the left), 0 for the others."""
    xp = namespace(wheel_xy)
    d = wheel_xy - liftoff_xy
    cos, sin = xp.cos(yaw)[:, None], xp.sin(yaw)[:, None]
    stride = xp.stack(
        [cos * d[..., 0] + sin * d[..., 1], cos * d[..., 1] - sin * d[..., 0]], axis=-1
    )
    liftoff_xy[contact] = wheel_xy[contact]
    return xp.where(touchdown[..., None], stride, 0.0)


def wheel_clearance(wheel_z: Array, ground_z: Array) -> Array:
    """Tyre bottom above the ground [m] from wheel-centre and ground heights ``(N, 4)``."""
    return wheel_z - WHEEL_RADIUS - ground_z
