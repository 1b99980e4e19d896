"""Typed configuration of the Go2W locomotion environment; defaults are the paper's/peers' values.

Every field is overridable through :func:`atros_wbc.sim.make_env` keyword arguments: a top-level
field by name (``episode_length_s=10``) and a nested one with a dict (``rewards={"energy_legs":
0.0}``, ``randomization={"push_interval_s": 4.0}``). Unknown names fail with the valid ones listed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from atros_wbc.robot.constants import CONTROL_DT, DECIMATION, PHYSICS_DT, POLICY_KD, WHEEL_MASK
from atros_wbc.sim.scenarios import SCENARIO_NAMES
from atros_wbc.sim.terrain_tiles import TERRAIN_MIXES
from atros_wbc.sim.terrain_types import TERRAIN_TYPES

PHYSICS_BACKENDS: tuple[str, ...] = ("native", "warp")
"""Physics backends of the batched environment: ``native`` (``mujoco.rollout`` on CPU threads,
the default) and ``warp`` (MuJoCo Warp on a GPU or Warp's CPU device; the optional ``warp``
extra)."""

TERRAIN_CHOICES: tuple[str, ...] = (*TERRAIN_MIXES, *TERRAIN_TYPES)
"""Valid ``EnvConfig.terrain`` values: a multi-type grid (``TERRAIN_MIXES``: the full grid,
the stair-focused one), or a grid of one type ("flat" = plane)."""


@dataclass(frozen=True)
class ObservationConfig:
    """Policy observation scales and uniform noise (noise in the physical unit, before scaling)."""

    history_length: int = 6  # H frames in the "history" group
    lin_vel_scale: float = 2.0  # critic / estimator target
    ang_vel_scale: float = 0.25
    command_scale: tuple[float, float, float] = (2.0, 2.0, 0.25)
    joint_pos_scale: float = 1.0
    joint_vel_scale: float = 0.05
    noise: bool = True
    ang_vel_noise: float = 0.2  # rad/s
    gravity_noise: float = 0.05  # unit vector components
    joint_pos_noise: float = 0.01  # rad
    joint_vel_noise: float = 1.5  # rad/s
    height_scan_x: tuple[float, ...] = tuple(round(-0.8 + 0.1 * i, 3) for i in range(17))  # m, body
    height_scan_y: tuple[float, ...] = tuple(round(-0.5 + 0.1 * i, 3) for i in range(11))  # m, body
    contact_force_scale: float = 0.01  # N -> observation


@dataclass(frozen=True)
class CommandConfig:
    """Body-frame velocity commands (vx [m/s], vy [m/s], yaw rate [rad/s]), resampled per env."""

    resample_interval_s: float = 10.0
    initial_ranges: tuple[tuple[float, float], ...] = ((-1.5, 1.5), (-0.5, 0.5), (-1.0, 1.0))
    final_ranges: tuple[tuple[float, float], ...] = ((-2.0, 2.0), (-0.8, 0.8), (-1.5, 1.5))
    standing_fraction: float = 0.1  # share of commands that are exactly zero
    heading_fraction: float = 0.0  # share of moving commands that hold a random heading (the
    # yaw rate then steers toward it, scenarios.heading_rate, up to the yaw range): the robot
    # crosses the terrain in a line, as legged_gym's heading commands, instead of circling
    stair_speed: tuple[float, float] | None = None  # on stair and curb tiles (STEP_TERRAINS):
    # |vx| drawn in this range [m/s] with a random sign, no vy, and a heading held square to the
    # tile's risers (a random tile axis +- stair_heading_noise); None: the commands above
    # everywhere. Peers cap stair commands (|vx| <= 1 m/s, go2_rl_gym); the ranges above reach
    # 2 m/s sideways on a pyramid, which no blind robot climbs
    stair_heading_noise: float = 0.3  # rad
    stair_forward_share: float = 0.5  # share of those stair commands that drive forwards
    spin_fraction: float = 0.0  # share of the moving commands that turn in place: vx = vy = 0
    # and |yaw rate| uniform in [spin_min_rate, the yaw range's bound] with a random sign, no
    # heading (on step tiles too, with stair_speed: turning on a tread or a landing). A skid
    # steered robot has a dead band of yaw near zero wheel-speed difference (docs/
    # training-log.md), so a yaw command with no speed to trade is what teaches it to turn.
    # 0: no such draw (every run before the field)
    spin_min_rate: float = 0.3  # rad/s
    lateral_fraction: float = 0.0  # share of the moving commands that move sideways only:
    # vx = 0, no yaw rate, |vy| uniform in [lateral_min_speed, the vy range's bound] with a
    # random sign, no heading (not on step tiles with stair_speed: their commands have no vy).
    # Drawn independently, vy rides on a forward speed and a turn: a robot whose wheels roll
    # only along the body x axis can ignore it and lose little. 0: no such draw
    lateral_min_speed: float = 0.2  # m/s
    drive_fraction: float = 0.0  # share of the moving commands that drive with no sideways part:
    # vy = 0, vx and the yaw rate as drawn (a heading too), a joystick's usual command and the
    # tracking targets' grid. With vy drawn over +-0.8 m/s, 81 % of the other draws carry a
    # sideways part of 0.15 m/s or more (a steering command to the stepping terms). 0: no such
    # draw
    straight_fraction: float = 0.0  # share of the moving commands that drive straight: vy = 0,
    # no yaw rate, no heading, vx as drawn: where the wheels alone do the job (the recipe's
    # rolling gait; with turns and sideways motion paid for steps, a straight command is
    # otherwise a few per cent of the draws). 0: no such draw
    turn_drive_fraction: float = 0.0  # share of the moving commands that turn while driving:
    # vy = 0, |vx| uniform in [turn_drive_min_speed, the vx range's bound] and |yaw rate| in
    # [spin_min_rate, the yaw range's bound], random signs, no heading (on step tiles with
    # stair_speed the stair command replaces it). Of the drive commands (vx and the yaw rate
    # drawn over the whole ranges, 30 % of them held to a heading by the recipe) about one in
    # eight is a turn of 0.3-0.8 rad/s at 1 m/s or more, a few per cent of the commands on
    # the stair grid: the turns at speed that the recipe's polish runs track weakest. 0: no
    # such draw
    turn_drive_min_speed: float = 0.5  # m/s
    curriculum: bool = True
    curriculum_step: float = 0.1  # progress gained per promotion (0 -> initial, 1 -> final)
    curriculum_threshold: float = 0.8  # tracking reward share of its maximum that promotes
    curriculum_episodes: float = 0.25  # the decision pools the episodes that ended under a
    # moving command (a linear part) until this share of the environments have ended one: an
    # episode that stood still under a zero or turn-in-place command tracks its zero linear
    # velocity perfectly, and a single short batch of resets is noise

    def __post_init__(self) -> None:
        speed = self.stair_speed
        if speed is not None and not (0.0 <= speed[0] <= speed[1] and math.isfinite(speed[1])):
            raise ValueError(f"CommandConfig.stair_speed must be 0 <= low <= high m/s, got {speed}")
        shares = (
            "spin_fraction",
            "lateral_fraction",
            "drive_fraction",
            "straight_fraction",
            "turn_drive_fraction",
        )
        for name in ("stair_forward_share", *shares):
            share = getattr(self, name)
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"CommandConfig.{name} must be in [0, 1], got {share}")
        if sum(getattr(self, name) for name in shares) > 1.0:
            values = " + ".join(str(getattr(self, name)) for name in shares)
            raise ValueError(
                "CommandConfig.spin_fraction + lateral_fraction + drive_fraction + "
                f"straight_fraction + turn_drive_fraction must be <= 1, got {values}"
            )
        bounds = (("turn_drive_min_speed", 0, "vx"), ("lateral_min_speed", 1, "vy"))
        for name, axis, label in (*bounds, ("spin_min_rate", 2, "yaw")):
            low = getattr(self, name)
            if not (0.0 <= low <= abs(self.final_ranges[axis][1])):
                raise ValueError(
                    f"CommandConfig.{name} must be in [0, the {label} range's bound], got {low}"
                )


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomization ranges (sampled per environment at every reset)."""

    enabled: bool = True
    link_mass_scale: tuple[float, float] = (0.9, 1.1)
    payload_kg: tuple[float, float] = (-1.0, 3.0)  # added to the trunk
    com_offset_m: tuple[float, float] = (-0.03, 0.03)  # trunk COM shift per axis
    friction: tuple[float, float] | None = None  # None: the terrain type's ContactProfile range
    restitution: tuple[float, float] = (0.0, 0.2)  # via the contact damping ratio
    motor_strength: tuple[float, float] = (0.9, 1.1)  # per joint torque scale
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    delay_steps: tuple[int, int] = (0, 4)  # actuation delay in physics steps (0-20 ms), inclusive
    push_interval_s: float = 8.0
    push_velocity: float = 0.5  # max horizontal velocity change of a push [m/s]
    init_joint_offset: float = 0.1  # rad, uniform around the default pose
    init_base_velocity: float = 0.3  # m/s and rad/s, uniform per axis
    init_roll_pitch: float = 0.1  # rad
    # model errors of a real Go2W's drive train, drawn per joint (None: the model's value, no
    # draw; every run before these fields drew none of them, so their random streams hold)
    leg_friction_nm: tuple[float, float] | None = None  # Coulomb friction loss per leg joint [N m]
    # (the model: 0.2)
    wheel_friction_nm: tuple[float, float] | None = None  # bearing and gear friction loss per
    # wheel joint [N m], added to the tyre's rolling resistance (the model: 0; a geared hub motor
    # up to about 0.3)
    leg_damping: tuple[float, float] | None = None  # viscous damping per leg joint [N m s/rad]
    # (the model: 0.1)
    wheel_damping: tuple[float, float] | None = None  # per wheel joint [N m s/rad] (the model: 0)
    armature_scale: tuple[float, float] | None = None  # reflected rotor inertia per joint, times
    # the model's (0.01 kg m^2)
    wheel_radius_m: tuple[float, float] | None = None  # tyre radius offset per wheel [m] (wear,
    # pressure; the model: 0.086)


DRIVE_TRAIN_ERRORS: dict[str, tuple[float, float]] = {
    "leg_friction_nm": (0.05, 0.4),
    "wheel_friction_nm": (0.0, 0.3),
    "leg_damping": (0.05, 0.3),
    "wheel_damping": (0.0, 0.01),
    "armature_scale": (0.8, 1.2),
    "wheel_radius_m": (-0.002, 0.002),
}
"""The model errors of a real Go2W's drive train (``RandomizationConfig`` fields): friction
loss, viscous damping and rotor armature per joint, the tyre radius per wheel. The recipes
train over them and every randomized evaluation draws them (:data:`EVALUATION_RANDOMIZATION`),
so a policy is measured on the model errors it will meet, whether or not it trained on them."""

EVALUATION_RANDOMIZATION: dict = {"push_velocity": 0.0, **DRIVE_TRAIN_ERRORS}
"""The randomized condition of every policy evaluation (``RandomizationConfig`` overrides):
the default randomization (masses, payload, COM, contact, motor strength and gains, delay,
initial state) and the drive-train model errors (:data:`DRIVE_TRAIN_ERRORS`), pushes off."""


@dataclass(frozen=True)
class CurriculumConfig:
    """Terrain curriculum (legged_gym rule)."""

    enabled: bool = True
    max_init_level: int = 2  # envs start at levels 0..max_init_level
    promote_distance: float | None = None  # m from the spawn point at the episode's end that
    # promotes; None: half a tile (legged_gym). From a stair tile's central pit half a tile is
    # the whole flight (7-10 risers), so the population settles where every riser of it is
    # climbed and rarely meets higher ones; a shorter distance promotes after a few risers
    riser_start_share: float = 0.0
    """Share of the resets on ``stairs_up`` tiles with a moving stair command that start at
    rest with the trailing pair against a riser (the top riser of the flight in half of them)
    and the leading pair on the level above: the state in which a policy that climbs in motion
    can stall. Those episodes leave the curriculum levels unchanged. 0 = every reset as before."""

    def __post_init__(self) -> None:
        d = self.promote_distance
        if d is not None and not (d > 0.0 and math.isfinite(d)):
            raise ValueError(f"CurriculumConfig.promote_distance must be > 0 m or None, got {d}")
        share = self.riser_start_share
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"CurriculumConfig.riser_start_share must be in [0, 1], got {share}")


@dataclass(frozen=True)
class TerminationConfig:
    max_tilt_deg: float = 60.0  # fall when the trunk tilts past this
    min_base_height: float = 0.12  # m above the terrain under the base
    base_contact: bool = True  # fall when the trunk touches the ground
    max_joint_velocity: float = 200.0  # rad/s, beyond this the env is treated as diverged


DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    # HIMLoco structure (Go1 config), Go2W base height from HIMLoco-for-Go2W
    "tracking_lin_vel": 1.0,
    "tracking_lin_vel_fine": 0.0,  # off by default; stair stage I turns it on
    "tracking_lat_vel": 0.0,  # the lateral speed's own kernel: off by default
    "tracking_ang_vel": 0.5,
    "tracking_ang_vel_fine": 0.0,  # the yaw rate's narrow kernel: off by default
    "tracking_ang_vel_driving": 0.0,  # that kernel again under turns at speed: off by default
    "lin_vel_z": -2.0,
    "ang_vel_xy": -0.05,
    "orientation": -0.2,
    "base_height": -10.0,
    "joint_acc": -2.5e-7,
    "joint_torques": -1e-5,
    "action_rate": -0.01,
    "action_smoothness": -0.005,
    "collision": -1.0,
    "foot_clearance": -0.01,
    # stepping terms, on for the legged (wheels braked) variant only: a rolling robot should not
    # be paid for steps, and its touching wheels move by design
    "feet_air_time": 0.0,
    "trot_contact": 0.0,
    # a trot's contact pattern under lateral and turn-in-place commands: off by default, the
    # hybrid recipe turns it on (its prior for what rolling cannot do)
    "steering_trot": 0.0,
    "steering_steps": 0.0,  # feet_air_time under the same commands: off by default
    "steering_stride": 0.0,  # each step's stride to the side of a sideways command: off
    "needless_lift": 0.0,  # wheels lifted under a straight command off step tiles: off
    "stance_slip": 0.0,
    "joint_limits": -5.0,
    # a wheel rammed against a riser (fires on stairs and blocks only): lift it instead
    "wheel_stumble": -1.0,
    # a wheel lifted at a riser higher than a tyre rolls over (fires at risers only)
    "riser_lift": 0.5,
    # the same for the trailing pair alone (rear forwards, front backwards): off by default, a
    # stair stage turns it on
    "riser_lift_trailing": 0.0,
    # legs stretched apart (the front pair far ahead of the rear): off by default
    "wheel_spread": 0.0,
    # wheel terms
    "wheel_lateral_slip": -0.5,
    "wheel_acc": -2.5e-9,
    # the paper's energy-aware term: mechanical power sum |tau * dq| by group, per W. Scaled so
    # that walking where rolling would do costs about what a 0.15 m/s tracking error costs at
    # 1 m/s (the legged policy's 100 W against the hybrid's 17 W: 0.08 per s); at -2e-5 it was
    # 1/3,000 of the tracking reward while rolling (docs/policy.md "Reward scale")
    "energy_legs": -1e-3,
    "energy_wheels": -1e-3,
    # its electrical counterpart (mechanical power + copper loss, energy.motors): off by default
    "electrical_legs": 0.0,
    "electrical_wheels": 0.0,
    "termination": -2.0,
}


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms (``atros_wbc.sim.rewards``); weight 0 turns a term off."""

    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_REWARD_WEIGHTS))
    tracking_sigma: float = 0.25  # (m/s)^2 and (rad/s)^2
    tracking_fine_sigma: float = 0.05  # (m/s)^2 and (rad/s)^2, the fine kernels
    base_height_target: float = 0.40  # m above the terrain
    foot_clearance_target: float = 0.08  # m, wheel bottom above the terrain while swinging
    air_time_target: float = 0.25  # s, feet_air_time pays each swing's air time up to this
    # (a Go2 trot at about 2 Hz swings each leg about 0.25 s)
    steer_lateral_min: float = 0.15  # m/s, steering_trot: a sideways command at least this
    steer_spin_min_rate: float = 0.3  # rad/s, or a turn at least this fast
    steer_spin_max_speed: float = 0.3  # m/s, at a forward speed below this (a turn in place)
    turn_drive_min_speed: float = 1.0  # m/s, tracking_ang_vel_driving: a turn at a forward
    # speed at least this
    stride_max: float = 0.15  # m, steering_stride pays each step's sideways stride up to this
    # (a trot at 2 Hz moving 0.3 m/s sideways swings each wheel 0.15 m)
    riser_min_height: float = 0.06  # m, riser_lift: lower steps are rolled over
    # (the stair policy rolled up 5 cm risers always, 8 cm in 62 %, 10 cm never)
    stumble_ratio: float = 2.0  # wheel_stumble: horizontal / vertical contact force ratio
    # (a wheel standing on a 25 deg slope has 0.47; one climbing a riser face on friction
    # measured 0.6-1.0: the term fires only for a wheel pushed into a face without traction)
    max_wheel_spread: float = 0.5  # m, wheel_spread: front-to-rear wheel distance it allows
    # (0.39 m standing at the default pose; the top-riser stalls measured 0.64 m)
    soft_joint_limit: float = 0.9  # fraction of the joint range before joint_limits penalizes
    step_posture_scale: float = 1.0  # the posture penalties (rewards.POSTURE_TERMS) times
    # this on stair and curb tiles (1: the same everywhere)
    only_positive: bool = True  # total clipped at 0 per step (legged_gym): no reward for dying
    scale_by_dt: bool = True  # rewards x control period, as legged_gym / HIMLoco

    def __post_init__(self) -> None:
        for name in ("tracking_sigma", "tracking_fine_sigma"):
            sigma = getattr(self, name)
            if not (isinstance(sigma, (int, float)) and sigma > 0.0 and math.isfinite(sigma)):
                raise ValueError(f"RewardConfig.{name} must be > 0 (m/s)^2, got {sigma!r}")
        if not 0.0 <= self.step_posture_scale <= 1.0:
            raise ValueError(
                f"RewardConfig.step_posture_scale must be in [0, 1], got {self.step_posture_scale}"
            )
        if not (self.stride_max > 0.0 and math.isfinite(self.stride_max)):
            raise ValueError(f"RewardConfig.stride_max must be > 0 m, got {self.stride_max!r}")


@dataclass(frozen=True)
class EnvConfig:
    """The whole environment."""

    num_envs: int = 1024
    seed: int = 0
    terrain: str = "curriculum"  # TERRAIN_CHOICES; "flat" is an infinite plane (fastest)
    scenario: str | None = None  # evaluation scenario name (overrides terrain and commands)
    scenario_speed: float | None = None  # the scenario's travel speed [m/s]; None: its default
    scenario_stairs: tuple | None = None  # (riser [m], tread [m], steps) of a stair scenario
    episode_length_s: float = 20.0
    physics_dt: float = PHYSICS_DT
    decimation: int = DECIMATION
    num_threads: int = 2
    wheels_braked: bool = False  # the "legged" variant: wheel actions ignored, wheels held at 0
    wheel_brake_kd: float = 5.0  # N m s/rad, wheel velocity gain while braked
    terrain_window_m: float = 8.0  # side of the height-field window each env carries
    terrain_window_recenter_m: float = 2.0  # recentre when the base is this far from its centre
    terrain_sampled: bool = False  # benchmarks only: boxes burnt into the height field (ramps)
    observations: ObservationConfig = field(default_factory=ObservationConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        if self.terrain not in TERRAIN_CHOICES:
            raise ValueError(
                f"unknown terrain {self.terrain!r}; valid terrains: {', '.join(TERRAIN_CHOICES)}"
            )
        if self.scenario is not None and self.scenario not in SCENARIO_NAMES:
            raise ValueError(
                f"unknown scenario {self.scenario!r}; valid scenarios: {', '.join(SCENARIO_NAMES)}"
            )
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.decimation < 1:
            raise ValueError(f"decimation must be >= 1, got {self.decimation}")
        if abs(self.physics_dt * self.decimation - CONTROL_DT) > 1e-12:
            raise ValueError(
                f"physics_dt x decimation = {self.physics_dt * self.decimation} s must equal the "
                f"policy period {CONTROL_DT} s"
            )
        lo, hi = self.randomization.delay_steps
        if not 0 <= lo <= hi <= self.decimation:
            raise ValueError(f"randomization.delay_steps {lo, hi} must lie in [0, decimation]")
        if self.observations.history_length < 1:
            raise ValueError("observations.history_length must be >= 1")

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.decimation

    @property
    def motor_kd(self) -> np.ndarray:
        """Nominal motor-law damping (16,) [N m s/rad]: the policy's, or the brake on wheels."""
        return np.where(WHEEL_MASK & self.wheels_braked, self.wheel_brake_kd, POLICY_KD)

    @property
    def max_episode_length(self) -> int:
        """Episode length in policy steps."""
        return round(self.episode_length_s / self.control_dt)


def with_overrides(config: Any, overrides: dict[str, Any], path: str = "") -> Any:
    """A copy of the dataclass ``config`` with ``overrides`` applied; nested dataclasses take
    dicts, ``weights`` dicts are merged. Unknown names raise ``ValueError`` naming the field."""
    names = {f.name: f for f in dataclasses.fields(config)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        where = f"{path}{key}"
        if key not in names:
            raise ValueError(f"unknown config field {where!r}; valid: {sorted(names)}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            value = with_overrides(current, value, path=f"{where}.")
        elif key == "weights" and isinstance(value, dict):
            unknown = set(value) - set(current)
            if unknown:
                raise ValueError(
                    f"unknown reward terms {sorted(unknown)}; valid: {sorted(current)}"
                )
            value = {**current, **value}
        changes[key] = value
    return dataclasses.replace(config, **changes)
