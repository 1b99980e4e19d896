"""The batched environment: layout, action mapping, determinism, resets, curriculum, faults."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest
import torch

from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.state import yaw_of
from atros_wbc.sim import make_env
from atros_wbc.sim.config import (
    DRIVE_TRAIN_ERRORS,
    TERRAIN_CHOICES,
    ObservationConfig,
    RandomizationConfig,
)
from atros_wbc.sim.env import wheel_spread
from atros_wbc.sim.observations import (
    POLICY_DIM,
    POLICY_SLICES,
    POLICY_TERMS,
    critic_terms,
    term_slices,
)
from atros_wbc.sim.randomization import randomize
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.sim.terrain_tiles import stair_riser
from atros_wbc.sim.terrain_types import TERRAIN_TYPES

QUIET = {"randomization": {"enabled": False}, "observations": {"noise": False}}


@pytest.fixture(scope="module")
def flat_env():
    env = make_env(8, terrain="flat", seed=3, **QUIET)
    yield env
    env.close()


def test_observation_layout_matches_the_documented_spec(flat_env):
    env = flat_env
    assert [name for name, _ in POLICY_TERMS] == [
        "command",
        "base_ang_vel",
        "projected_gravity",
        "joint_pos",
        "joint_vel",
        "last_action",
    ]
    assert POLICY_DIM == 57
    action = torch.full((8, 16), 0.2)
    obs, *_ = env.step(action)
    first = obs["policy"].numpy().copy()
    obs, *_ = env.step(-action)
    policy = obs["policy"].numpy()
    s = POLICY_SLICES
    np.testing.assert_allclose(policy[:, s["command"]], env.commands * (2.0, 2.0, 0.25), rtol=1e-6)
    np.testing.assert_allclose(policy[:, s["base_ang_vel"]], env.state.base_ang_vel_b * 0.25, 1e-5)
    gravity = policy[:, s["projected_gravity"]]
    np.testing.assert_allclose(np.linalg.norm(gravity, axis=1), 1.0, rtol=1e-5)
    assert np.all(gravity[:, 2] < -0.9)
    joint_pos = policy[:, s["joint_pos"]]
    np.testing.assert_array_equal(joint_pos[:, C.WHEEL_IDS], 0.0)
    np.testing.assert_allclose(
        joint_pos[:, C.LEG_IDS], (env.state.q - C.DEFAULT_JOINT_POS)[:, C.LEG_IDS], atol=1e-6
    )
    np.testing.assert_allclose(policy[:, s["joint_vel"]], env.state.dq * 0.05, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(policy[:, s["last_action"]], -0.2)
    history = obs["history"].numpy().reshape(8, 6, 57)
    np.testing.assert_array_equal(history[:, -1], policy)  # newest last
    np.testing.assert_array_equal(history[:, -2], first)  # oldest first
    cdim = POLICY_DIM + sum(d for _, d in critic_terms(ObservationConfig()))
    assert obs["critic"].shape == (8, cdim)
    np.testing.assert_allclose(obs["critic"][:, :POLICY_DIM], policy, atol=1e-6)  # noise off
    np.testing.assert_allclose(obs["velocity_target"], env.state.base_lin_vel_b, atol=1e-6)


def test_actions_go_through_the_foundation_action_mapping(flat_env):
    env = flat_env
    action = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (8, 16)))
    env.step(action)
    np.testing.assert_allclose(env.sim.prev_ctrl, action_to_ctrl(action.numpy()))
    np.testing.assert_allclose(env.sim._control[:, 0], action_to_ctrl(action.numpy()))  # no delay
    gains = env.sim.models[0].actuator_gainprm[:, 0]
    np.testing.assert_allclose(gains[C.LEG_IDS], C.POLICY_KP[C.LEG_IDS])
    np.testing.assert_allclose(gains[C.WHEEL_IDS], C.POLICY_KD[C.WHEEL_IDS])


def test_actuation_delay_holds_the_previous_targets():
    env = make_env(4, terrain="flat", seed=0, randomization={"delay_steps": (2, 2)})
    a0, a1 = torch.zeros(4, 16), torch.full((4, 16), 0.5)
    env.step(a0)
    env.step(a1)
    control = env.sim._control  # (envs, substeps, actuators) of the last step
    np.testing.assert_allclose(control[:, :2], action_to_ctrl(a0.numpy())[:, None, :].repeat(2, 1))
    np.testing.assert_allclose(control[:, 2:], action_to_ctrl(a1.numpy())[:, None, :].repeat(2, 1))
    env.close()


def test_same_seed_same_rollout_bit_identical():
    def run() -> list[np.ndarray]:
        env = make_env(16, terrain="curriculum", seed=11)
        gen = torch.Generator().manual_seed(5)
        out = []
        for _ in range(200):
            obs, *_ = env.step(torch.randn(16, 16, generator=gen) * 0.5)
            out.append(torch.cat([obs["policy"], obs["critic"]], dim=1).numpy())
        env.close()
        return out

    first, second = run(), run()
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def test_nan_in_one_environment_resets_only_that_one():
    env = make_env(6, terrain="flat", seed=1)
    for _ in range(3):
        env.step(torch.zeros(6, 16))
    env.sim.qvel[2, 7] = np.nan
    obs, reward, done, extras = env.step(torch.zeros(6, 16))
    assert env.fault_count == 1
    assert extras["log"]["/faults/diverged_resets"] == 1.0
    assert done.tolist() == [False, False, True, False, False, False]
    assert bool(extras["time_outs"][2])  # a fault truncates, it is not a fall
    lengths = env.episode_length_buf.tolist()
    assert lengths[2] == 0 and all(n == 4 for i, n in enumerate(lengths) if i != 2)
    for group in obs.values():
        assert torch.isfinite(group).all()
    assert np.isfinite(env.sim.state).all()
    env.close()


def test_touching_wheels_mark_where_the_next_stride_starts_and_a_reset_restarts_it():
    """``liftoff_xy`` (steering_stride's origin) holds each touching wheel's centre, and a
    reset restarts all four of its robot's wheels where they now stand (an episode's first
    stride is not measured from where the last one ended)."""
    env = make_env(4, terrain="flat", seed=2, **QUIET)
    rng = np.random.default_rng(0)
    for _ in range(15):
        env.step(torch.from_numpy(rng.uniform(-1.5, 1.5, (4, 16)).astype(np.float32)))
        touching = env.state.wheel_contact
        np.testing.assert_array_equal(env.liftoff_xy[touching], env.state.wheel_pos[touching, :2])
    env.sim.qvel[2, 7] = np.nan  # a fault resets robot 2
    env.step(torch.zeros(4, 16))
    np.testing.assert_array_equal(env.liftoff_xy[2], env.state.wheel_pos[2, :, :2])
    assert "liftoff_xy" in env.state_dict()["buffers"]  # resumed with the rest
    env.close()


def test_a_nan_action_resets_its_environment_that_step_even_with_a_whole_step_of_delay():
    env = make_env(4, terrain="flat", seed=1)
    env.domain.delay[:] = env.cfg.decimation  # the new targets reach the motors next step only
    for _ in range(3):
        env.step(torch.zeros(4, 16))
    actions = torch.zeros(4, 16)
    actions[1, 5] = float("nan")
    obs, reward, done, extras = env.step(actions)
    assert done.tolist() == [False, True, False, False] and extras["terminal"]["diverged"][1]
    assert torch.isfinite(reward).all()
    for group in obs.values():
        assert torch.isfinite(group).all()
    obs, reward, done, _ = env.step(torch.zeros(4, 16))  # and nothing of it is left a step later
    assert np.isfinite(env.sim.state).all() and torch.isfinite(reward).all() and not done.any()
    env.close()


def test_time_outs_and_episode_sums_are_reported():
    env = make_env(4, terrain="flat", seed=2, episode_length_s=0.2, **QUIET)  # 10 steps
    for _ in range(10):
        obs, reward, done, extras = env.step(torch.zeros(4, 16))
    assert done.all() and extras["time_outs"].all()
    logged = extras["log"]
    assert set(f"/episode_reward/{n}" for n in env.episode_sums) <= set(logged)
    assert logged["/episode_reward/tracking_lin_vel"] > 0
    assert env.episode_length_buf.tolist() == [0, 0, 0, 0]
    env.close()


def test_terrain_curriculum_promotes_and_demotes():
    env = make_env(4, terrain="curriculum", seed=4)
    env.terrain_level[:] = (3, 3, 3, env.grid.num_levels - 1)
    spawn = env.spawn_xy.copy()
    env.commands[:] = (1.0, 0.0, 0.0)
    # env 0 walked 5 m (> half a tile): up; env 1 walked 1 m of the 20 m commanded: down;
    # env 2 walked 6 m (> 4 m, < 10 m half-commanded): up; env 3 solved the top level
    moved = np.array([[5.0, 0.0], [1.0, 0.0], [0.0, 6.0], [4.5, 0.0]])
    env.sim.qpos[:, :2] = spawn + moved
    env._read_state()
    env._update_curriculum(np.arange(4))
    assert env.terrain_level[:3].tolist() == [4, 2, 4]
    assert 0 <= env.terrain_level[3] < env.grid.num_levels
    env.close()
    # a shorter promotion distance (stair stages): 2.5 m of 2 promotes, 1.5 m demotes
    short = make_env(2, terrain="curriculum", seed=4, curriculum={"promote_distance": 2.0})
    short.terrain_level[:] = 3
    short.commands[:] = (1.0, 0.0, 0.0)
    short.sim.qpos[:, :2] = short.spawn_xy + np.array([[2.5, 0.0], [1.5, 0.0]])
    short._read_state()
    short._update_curriculum(np.arange(2))
    assert short.terrain_level.tolist() == [4, 2]
    short.close()
    with pytest.raises(ValueError, match="promote_distance"):
        make_env(1, terrain="curriculum", curriculum={"promote_distance": -1.0})


def test_on_steps_follows_each_environments_tile_through_resets():
    """The reward's step-tile flag is the tile type of each environment's curriculum cell,
    after construction and after a reset moved it to another column."""
    from atros_wbc.sim.terrain_types import STEP_TERRAINS

    env = make_env(16, terrain="curriculum-stairs-flat", seed=5, **QUIET)

    def types() -> list[str]:
        idx = env.grid.tile_types[env.terrain_level, env.terrain_col]
        return [TERRAIN_TYPES[i] for i in idx]

    assert env.on_steps.tolist() == [name in STEP_TERRAINS for name in types()]
    assert 0 < env.on_steps.sum() < 16  # both kinds in the batch
    column = [TERRAIN_TYPES[i] for i in env.grid.tile_types[0]]  # one type per column
    stairs = column.index("stairs_up")
    flat = column.index("flat")
    env.terrain_col[:2] = (flat, stairs)
    env._reset_envs(np.arange(2), first=True)
    assert env.on_steps[:2].tolist() == [False, True]
    env.close()


def test_command_curriculum_pools_moving_episodes_before_it_widens_the_ranges():
    """The command ranges widen when the episodes that ended under a moving command tracked
    well, pooled until a quarter of the environments have ended one: an episode that stood
    still under a zero or turn-in-place command (perfect zero-velocity tracking) never counts,
    and a single reset does not decide. The pool survives a checkpoint."""
    env = make_env(8, terrain="curriculum", seed=4)
    length = env.cfg.episode_length_s
    sums = env.episode_sums["tracking_lin_vel"]

    def end(ids: list[int], command: tuple[float, float, float], share: float) -> None:
        env.commands[ids] = command
        sums[ids] = share * length  # weight 1: the tracking reward's share of its maximum
        env._update_curriculum(np.array(ids))

    end([0, 1, 2, 3], (0.0, 0.0, 1.0), 1.0)  # turned in place: perfect linear tracking
    end([4, 5, 6, 7], (0.0, 0.0, 0.0), 1.0)  # stood still
    assert env.command_progress == 0.0 and env._command_tally[1] == 0.0
    end([0], (1.0, 0.0, 0.0), 0.95)  # one moving episode: 1 of the 2 pooled
    assert env.command_progress == 0.0 and env._command_tally[1] == 1.0
    saved = env.state_dict()
    end([1], (0.5, 0.3, 0.0), 0.85)  # the second: mean 0.9 > 0.8, widen once, empty the pool
    assert env.command_progress == pytest.approx(0.1)
    assert env._command_tally.tolist() == [0.0, 0.0]
    end([2, 3], (1.0, 0.0, 0.0), 0.5)  # tracked badly: no widening
    assert env.command_progress == pytest.approx(0.1)
    env.load_state_dict(saved)
    np.testing.assert_array_equal(env._command_tally, [0.95, 1.0])
    env.close()


def test_terrain_window_follows_the_robot_and_matches_the_height_map():
    env = make_env(2, terrain="rough", seed=6, **QUIET)
    model, data = env.sim.models[0], mujoco.MjData(env.sim.models[0])
    target = env.spawn_xy[0] + (3.0, -2.5)  # beyond the 2 m recentring distance
    env.sim.qpos[0, :2] = target
    env._read_state()
    assert env.ground.follow(env.state.base_pos[:, :2]).tolist() == [0]
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    points = target + rng.uniform(-1.5, 1.5, (30, 2))
    geomid = np.zeros(1, np.int32)
    ground = model.geom("ground").id
    body = model.body("base").id
    hits = 0
    for x, y in points:
        start, down = np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0])
        dist = mujoco.mj_ray(model, data, start, down, None, 1, body, geomid)
        assert geomid[0] == ground, "the ray must hit the terrain window under the robot"
        assert 5.0 - dist == pytest.approx(env.ground.height_at(x, y), abs=0.01)
        hits += 1
    assert hits == len(points)
    env.close()


def test_domain_randomization_changes_models_within_ranges():
    env = make_env(32, terrain="grass", seed=7)
    base = env.sim.models[0].body("base").id
    masses = np.array([m.body_mass.sum() for m in env.sim.models])
    assert masses.std() > 0.1
    nominal = env._nominal.mass.sum()
    assert np.all(masses > 0.9 * (nominal - 6.9) + 6.9 * 0.9 - 1.0 - 1e-9)
    frictions = np.array([m.geom_friction[env._nominal.ground_geoms[0], 0] for m in env.sim.models])
    np.testing.assert_allclose(frictions, env.domain.friction)
    assert frictions.min() >= 0.4 and frictions.max() <= 1.1  # grass profile
    assert set(np.unique(env.domain.delay)) <= set(range(5))
    coms = np.array([m.body_ipos[base] for m in env.sim.models]) - env._nominal.ipos[base]
    np.testing.assert_allclose(coms, env.domain.com_offset)
    # rolling resistance: grass c_rr x the robot's own weight per wheel x radius (the static
    # terrain body's mass must not count)
    robot = env._nominal.robot_bodies
    for m in env.sim.models[:4]:
        load = m.body_mass[robot].sum() * C.GRAVITY / 4
        np.testing.assert_allclose(m.dof_frictionloss[6 + C.WHEEL_IDS], 0.08 * load * 0.086)
    env.close()


def test_drive_train_randomization_draws_per_joint_and_wheel_and_leaves_the_rest_alone():
    """Friction loss, damping and armature per joint and the tyre radius per wheel are drawn
    within their ranges (wheel friction on top of the tyre's rolling loss, the broad phase's
    bounds following the radius); off (the default), the models keep the MJCF's values and the
    other draws are bit-identical, so runs made before the fields replay."""
    legs, wheels = 6 + C.LEG_IDS, 6 + C.WHEEL_IDS
    plain = make_env(16, terrain="flat", seed=7)
    drawn = make_env(16, terrain="flat", seed=7, randomization=DRIVE_TRAIN_ERRORS)
    nominal = plain._nominal
    tyres = nominal.wheel_geoms
    for m in plain.sim.models:
        np.testing.assert_array_equal(m.dof_frictionloss[legs], nominal.dof_frictionloss[legs])
        np.testing.assert_array_equal(m.dof_damping, nominal.dof_damping)
        np.testing.assert_array_equal(m.dof_armature, nominal.dof_armature)
        np.testing.assert_array_equal(m.geom_size[tyres, 0], 0.086)
    rolling = np.array([m.dof_frictionloss[wheels] for m in plain.sim.models])
    friction = np.array([m.dof_frictionloss for m in drawn.sim.models])
    damping = np.array([m.dof_damping for m in drawn.sim.models])
    armature = np.array([m.dof_armature[6:] for m in drawn.sim.models]) / nominal.dof_armature[6:]
    radius = np.array([m.geom_size[tyres, 0] for m in drawn.sim.models])
    assert friction[:, legs].min() >= 0.05 and friction[:, legs].max() <= 0.4
    extra = friction[:, wheels] - rolling  # same masses drawn: same rolling loss
    assert extra.min() >= 0.0 and extra.max() <= 0.3 and extra.std() > 0.05
    assert damping[:, legs].min() >= 0.05 and damping[:, legs].max() <= 0.3
    assert damping[:, wheels].max() <= 0.01
    assert armature.min() >= 0.8 and armature.max() <= 1.2
    assert np.abs(radius - 0.086).max() <= 0.002 and radius.std() > 5e-4
    assert len(np.unique(np.round(friction[0, legs], 9))) == legs.size  # one draw per joint
    for m in drawn.sim.models:
        r, h = m.geom_size[tyres, 0], m.geom_size[tyres, 1]
        np.testing.assert_allclose(m.geom_rbound[tyres], np.hypot(r, h))
        np.testing.assert_allclose(m.geom_aabb[tyres, 3:], np.stack([r, r, h], axis=1))
    # an environment's draws before its drive train's are the same numbers (the first one's:
    # the later ones follow the earlier ones' drive-train draws in the stream)
    a, b = plain.sim.models[0], drawn.sim.models[0]
    np.testing.assert_array_equal(a.body_mass, b.body_mass)
    np.testing.assert_array_equal(a.actuator_gainprm, b.actuator_gainprm)
    plain.close()
    drawn.close()


def test_a_drawn_tyre_radius_is_what_the_contacts_see():
    """The radius is physics, not a label: in the same state, each tyre's contact with the
    ground is deeper by exactly the radius drawn over the nominal one."""
    env = make_env(1, terrain="flat", seed=1, **QUIET)
    for _ in range(50):
        env.step(torch.zeros(1, 16))
    model = env.sim.models[0]
    data = mujoco.MjData(model)
    mujoco.mj_setState(
        model, data, np.asarray(env.sim.state[0]), mujoco.mjtState.mjSTATE_FULLPHYSICS
    )
    tyres = env._nominal.wheel_geoms

    def depth(offset: float) -> np.ndarray:
        """Deepest contact of each tyre [m] with the radius ``offset`` [m] drawn."""
        cfg = RandomizationConfig(wheel_radius_m=(offset, offset))
        randomize([model], np.array([0]), ["flat"], env.domain, env._nominal, cfg, env.rng)
        mujoco.mj_forward(model, data)
        contacts = data.contact[: data.ncon]
        return np.array(
            [-min(c.dist for c in contacts if tyre in (c.geom1, c.geom2)) for tyre in tyres]
        )

    np.testing.assert_allclose(depth(0.002) - depth(0.0), 0.002, atol=1e-6)
    np.testing.assert_allclose(depth(0.0015) - depth(0.0005), 0.001, atol=1e-6)
    env.close()


def test_spin_commands_turn_in_place_with_no_heading():
    """``spin_fraction`` of the moving commands hold vx = vy = 0 and a yaw rate of either sign
    between ``spin_min_rate`` and the yaw range's bound, not steered by a heading."""
    env = make_env(
        400,
        terrain="flat",
        seed=2,
        commands={"spin_fraction": 0.5, "heading_fraction": 0.5, "standing_fraction": 0.0},
        **QUIET,
    )
    c = env.commands
    spin = (c[:, 0] == 0.0) & (c[:, 1] == 0.0)
    assert 0.4 < spin.mean() < 0.6
    rate = np.abs(c[spin, 2])
    bound = abs(env._command_ranges()[2]).max()
    assert rate.min() >= 0.3 and rate.max() <= bound
    assert 0.3 < (c[spin, 2] > 0).mean() < 0.7
    assert not env.heading_mode[spin].any()
    assert env.heading_mode[~spin].mean() > 0.3
    env.close()
    with pytest.raises(ValueError, match="spin_fraction"):
        make_env(2, terrain="flat", commands={"spin_fraction": 1.5})


def assert_share_off_draws_as_before(num_envs: int, shares: dict, name: str) -> None:
    """With the command share ``name`` at 0 the draw and every command are those of ``shares``
    without it."""
    before = make_env(num_envs, terrain="flat", seed=2, commands=shares, **QUIET)
    off = make_env(num_envs, terrain="flat", seed=2, commands={**shares, name: 0.0}, **QUIET)
    np.testing.assert_array_equal(before.commands, off.commands)
    before.close()
    off.close()


def test_drive_commands_have_no_sideways_part_and_keep_their_speed_turn_and_heading():
    """``drive_fraction`` of the moving commands: vy = 0, vx and the yaw rate as drawn (some
    steered by a heading), beside the spins and the sideways commands of the same draw; with
    the share 0 the draw and every command are as before."""
    shares = {"spin_fraction": 0.2, "lateral_fraction": 0.3, "heading_fraction": 0.5,
              "standing_fraction": 0.0}  # fmt: skip
    env = make_env(600, terrain="flat", seed=2, commands={**shares, "drive_fraction": 0.3}, **QUIET)
    c = env.commands
    spin = (c[:, 0] == 0.0) & (c[:, 1] == 0.0)
    sideways = (c[:, 0] == 0.0) & (c[:, 2] == 0.0)
    drive = (c[:, 1] == 0.0) & ~spin
    assert 0.24 < drive.mean() < 0.36 and 0.24 < sideways.mean() < 0.36
    assert 0.15 < spin.mean() < 0.25
    assert np.abs(c[drive, 0]).max() > 1.2 and np.abs(c[drive, 2]).max() > 0.8
    assert 0.3 < env.heading_mode[drive].mean() < 0.7
    rest = ~spin & ~sideways & ~drive
    assert (np.abs(c[rest, 1]) > 0.0).all()  # the others as drawn, a sideways part included
    env.close()
    assert_share_off_draws_as_before(600, shares, "drive_fraction")


def test_straight_commands_drive_with_no_sideways_part_no_turn_and_no_heading():
    """``straight_fraction`` of the moving commands: vx as drawn, vy = 0, no yaw rate and no
    heading to steer to, beside the other shares of the same draw, which keep theirs; with the
    share 0 the draw and every command are as before."""
    shares = {"spin_fraction": 0.15, "lateral_fraction": 0.35, "drive_fraction": 0.25,
              "heading_fraction": 0.5, "standing_fraction": 0.0}  # fmt: skip
    env = make_env(800, terrain="flat", seed=2, commands={**shares, "straight_fraction": 0.15},
                   **QUIET)  # fmt: skip
    c = env.commands
    straight = (c[:, 1] == 0.0) & (c[:, 2] == 0.0) & (c[:, 0] != 0.0)
    assert 0.10 < straight.mean() < 0.20
    assert np.abs(c[straight, 0]).max() > 1.2 and not env.heading_mode[straight].any()
    spin = (c[:, 0] == 0.0) & (c[:, 1] == 0.0)
    sideways = (c[:, 0] == 0.0) & (c[:, 2] == 0.0)
    drive = (c[:, 1] == 0.0) & ~spin & ~straight
    assert 0.10 < spin.mean() < 0.20 and 0.29 < sideways.mean() < 0.41
    assert 0.19 < drive.mean() < 0.31
    env.close()
    assert_share_off_draws_as_before(800, shares, "straight_fraction")


def test_turn_drive_commands_turn_at_speed_with_no_sideways_part_and_no_heading():
    """``turn_drive_fraction`` of the moving commands: |vx| from ``turn_drive_min_speed`` to the
    vx bound and |yaw rate| from ``spin_min_rate`` to the yaw bound, both signs, vy = 0, no
    heading; the other shares of the same draw keep theirs, and with the share 0 the draw and
    every command are as before."""
    shares = {"spin_fraction": 0.15, "lateral_fraction": 0.3, "drive_fraction": 0.25,
              "heading_fraction": 0.5, "standing_fraction": 0.0}  # fmt: skip
    env = make_env(800, terrain="flat", seed=2, commands={**shares, "turn_drive_fraction": 0.2,
                   "turn_drive_min_speed": 1.0}, **QUIET)  # fmt: skip
    c = env.commands
    fast_turn = (np.abs(c[:, 0]) >= 1.0) & (np.abs(c[:, 2]) >= 0.3) & (c[:, 1] == 0.0)
    turning = fast_turn & ~env.heading_mode  # the drive commands' own fast turns hold headings
    assert 0.15 < turning.mean() < 0.30  # 0.2 and the unheaded drive commands' share of them
    ranges = env._command_ranges()
    assert np.abs(c[turning, 0]).max() <= abs(ranges[0]).max()
    assert np.abs(c[turning, 2]).max() <= abs(ranges[2]).max()
    assert 0.3 < (c[turning, 0] > 0).mean() < 0.7 and 0.3 < (c[turning, 2] > 0).mean() < 0.7
    spin = (c[:, 0] == 0.0) & (c[:, 1] == 0.0)
    sideways = (c[:, 0] == 0.0) & (c[:, 2] == 0.0)
    assert 0.10 < spin.mean() < 0.20 and 0.24 < sideways.mean() < 0.36
    env.close()
    assert_share_off_draws_as_before(800, shares, "turn_drive_fraction")
    with pytest.raises(ValueError, match="turn_drive_min_speed"):
        make_env(2, terrain="flat", commands={"turn_drive_min_speed": 2.5})
    with pytest.raises(ValueError, match="turn_drive_fraction must be <= 1"):
        make_env(2, terrain="flat", commands={"drive_fraction": 0.6, "turn_drive_fraction": 0.5})


def test_lateral_commands_move_sideways_with_no_heading_beside_the_spins():
    """``lateral_fraction`` of the moving commands hold vx = 0, no yaw rate and |vy| between
    ``lateral_min_speed`` and the vy range's bound, either sign, not steered by a heading; the
    turns in place keep their share of the same draw."""
    env = make_env(
        600,
        terrain="flat",
        seed=2,
        commands={
            "spin_fraction": 0.2,
            "lateral_fraction": 0.3,
            "heading_fraction": 0.5,
            "standing_fraction": 0.0,
        },
        **QUIET,
    )
    c = env.commands
    sideways = (c[:, 0] == 0.0) & (c[:, 2] == 0.0)
    spin = (c[:, 0] == 0.0) & (c[:, 1] == 0.0)
    assert 0.24 < sideways.mean() < 0.36 and 0.15 < spin.mean() < 0.25
    speed = np.abs(c[sideways, 1])
    assert speed.min() >= 0.2 and speed.max() <= abs(env._command_ranges()[1]).max()
    assert 0.3 < (c[sideways, 1] > 0).mean() < 0.7
    assert not env.heading_mode[sideways].any()
    env.close()
    for bad, match in (
        ({"lateral_fraction": -0.1}, "lateral_fraction"),
        ({"spin_fraction": 0.6, "lateral_fraction": 0.5}, "spin_fraction \\+ lateral_fraction"),
        ({"lateral_fraction": 0.6, "drive_fraction": 0.5}, "\\+ turn_drive_fraction must be <= 1"),
        ({"drive_fraction": 0.6, "straight_fraction": 0.5}, "\\+ turn_drive_fraction must be <= 1"),
        ({"lateral_min_speed": 2.0}, "lateral_min_speed"),
    ):
        with pytest.raises(ValueError, match=match):
            make_env(2, terrain="flat", commands=bad)


def test_a_new_command_drops_the_heading_a_stair_command_held():
    """With no heading commands of its own (``heading_fraction`` 0), a robot given a stair
    command (heading held square to the risers) and then another command on another tile
    follows that command's yaw rate, not the old heading."""
    env = make_env(
        8,
        terrain="curriculum-stairs-flat",
        seed=6,
        commands={"stair_speed": (0.3, 0.8), "standing_fraction": 0.0},
        **QUIET,
    )
    column = [TERRAIN_TYPES[i] for i in env.grid.tile_types[0]]
    ids = np.arange(8)
    env.terrain_col[:] = column.index("stairs_up")
    env._resample_commands(ids)
    assert env.heading_mode.all()  # every robot holds its flight's heading
    env.terrain_col[:] = column.index("flat")
    env._resample_commands(ids)
    assert not env.heading_mode.any()
    drawn = env.commands[:, 2].copy()
    env._steer_headings()
    np.testing.assert_array_equal(env.commands[:, 2], drawn)
    env.close()


def test_scenario_env_starts_at_the_scenario_and_follows_its_commands():
    env = make_env(2, scenario="stairs_backward", seed=0)
    scenario = make_scenario("stairs_backward")
    np.testing.assert_allclose(env.spawn_xy, np.tile(scenario.start_xy, (2, 1)))
    for _ in range(60):
        env.step(torch.zeros(2, 16))
    yaw = yaw_of(env.state.base_quat)  # the yaw rate holds the course heading
    np.testing.assert_allclose(env.commands, scenario.command(np.full(2, 60 * 0.02), yaw))
    assert env.commands[0, 0] < 0  # backwards in the body frame
    assert np.all(np.abs(env.commands[:, 2]) > 0)  # the robot drifted off pi a little
    env.close()


def test_unknown_names_list_the_valid_ones():
    valid = "valid terrains: " + ", ".join(TERRAIN_CHOICES)  # the mixes, then the types
    assert {"curriculum-stairs-flat", "grass"} <= set(TERRAIN_CHOICES)
    with pytest.raises(ValueError, match=re.escape(valid)):
        make_env(1, terrain="lava")
    with pytest.raises(ValueError, match="valid scenarios: flat, grass, stairs"):
        make_env(1, scenario="moon")
    with pytest.raises(ValueError, match="unknown config field 'bogus'"):
        make_env(1, bogus=3)


def _current_rss_mb() -> float:
    """The process's resident memory now [MB] (Linux /proc; elsewhere the peak, converted
    from getrusage's unit: bytes on macOS, KiB on Linux)."""
    import resource
    import sys

    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024


@pytest.mark.slow
def test_1024_environments_random_steps_no_crash_bounded_memory():
    """1024 environments on the full curriculum, 300 random-action steps (with resets):
    finite observations and rewards, and resident memory (now, not the process peak) grows by
    under 100 MB between step 100 and the end."""
    env = make_env(1024, terrain="curriculum", seed=9)
    gen = torch.Generator().manual_seed(0)
    rss = []
    dones = 0
    for step in range(300):
        obs, reward, done, extras = env.step(torch.randn(1024, 16, generator=gen))
        dones += int(done.sum())
        if step in (100, 299):
            rss.append(_current_rss_mb())
    assert torch.isfinite(obs["critic"]).all() and torch.isfinite(reward).all()
    assert dones > 0  # resets happened along the way (22 with this seed)
    assert rss[1] - rss[0] < 100, f"memory grew from {rss[0]:.0f} to {rss[1]:.0f} MB"
    assert rss[1] < 4096
    env.close()


def test_batched_env_and_per_env_reference_compute_the_same_observations():
    from atros_wbc.sim.reference_env import SyncVectorEnv

    env = make_env(3, terrain="rough", seed=8, **QUIET)
    vector = SyncVectorEnv.like(env)
    rng = np.random.default_rng(1)
    for _ in range(5):
        action = rng.uniform(-0.5, 0.5, (3, 16))
        obs, reward, _ = vector.step(action)
        batched, batched_reward, *_ = env.step(torch.from_numpy(action))
    # same physics up to the solver's warm start, same observation and reward functions
    np.testing.assert_allclose(obs["policy"], batched["policy"].numpy(), atol=2e-3)
    np.testing.assert_allclose(obs["critic"], batched["critic"].numpy(), atol=2e-2)
    np.testing.assert_allclose(reward, batched_reward.numpy(), atol=2e-3)
    env.close()


def test_wheel_riser_sees_the_first_stair_riser_only_within_reach():
    """Drive the stairs course on the wheels alone (legs at the default pose): the terrain's
    riser near each wheel is 0 on the approach and the full 13 cm once the riser lies within
    RISER_REACH of a front wheel centre, while the rear wheels still see none."""
    from atros_wbc.sim.sim_state import RISER_REACH

    env = make_env(1, scenario="stairs", seed=0, **QUIET)
    riser_x = make_scenario("stairs").segments["ascent"][0]
    action = torch.zeros(1, 16)
    action[0, torch.from_numpy(C.WHEEL_MASK)] = 1.2  # 6 rad/s, about 0.5 m/s
    approach, at_riser = [], []
    for _ in range(230):
        env.step(action)
        front_x = env.state.wheel_pos[0, :2, 0]
        riser = env.state.wheel_riser[0]
        if front_x.max() < riser_x - RISER_REACH - 0.06:
            approach.append(riser)
        elif np.all(front_x > riser_x - RISER_REACH + 0.01):
            at_riser.append(riser)
    env.close()
    assert len(approach) > 100 and len(at_riser) > 3
    assert np.all(np.array(approach) == 0.0)
    at_riser = np.array(at_riser)
    np.testing.assert_allclose(at_riser[:, :2], 0.13, atol=0.005)
    np.testing.assert_array_equal(at_riser[:, 2:], 0.0)


def test_heading_commands_steer_the_yaw_rate_toward_a_held_heading():
    from atros_wbc.sim.scenarios import heading_rate

    env = make_env(
        6, terrain="flat", seed=5, commands={"heading_fraction": 1.0, "standing_fraction": 0.0}
    )
    assert env.heading_mode.all()
    for _ in range(10):
        env.step(torch.zeros(6, 16))
    yaw = yaw_of(env.state.base_quat)
    limit = abs(env._command_ranges()[2]).max()
    np.testing.assert_allclose(env.commands[:, 2], heading_rate(env.heading_target, yaw, limit))
    env.close()
    plain = make_env(4, terrain="flat", seed=5)  # default: yaw-rate commands only
    assert not plain.heading_mode.any()
    plain.close()


def test_critic_sees_the_last_push_in_the_body_frame():
    """A push is a world-frame velocity change; the critic gets it rotated by the robot's
    heading (so that the left-right mirror of the critic observation is exact)."""
    env = make_env(16, terrain="flat", seed=11, randomization={"push_interval_s": 0.4})
    cols = term_slices(critic_terms(ObservationConfig()), POLICY_DIM)["push_velocity"]
    seen = 0
    for _ in range(40):
        obs, *_ = env.step(torch.zeros(16, 16))
        pushed = np.flatnonzero(np.abs(env.push_velocity).sum(axis=1) > 0)
        yaw = yaw_of(env.state.base_quat[pushed])
        world = env.push_velocity[pushed]
        body_x = np.cos(yaw) * world[:, 0] + np.sin(yaw) * world[:, 1]
        body_y = -np.sin(yaw) * world[:, 0] + np.cos(yaw) * world[:, 1]
        got = obs["critic"][pushed][:, cols].numpy()
        np.testing.assert_allclose(got[:, 0], body_x, atol=0.03)  # roll/pitch stay small
        np.testing.assert_allclose(got[:, 1], body_y, atol=0.03)
        seen += pushed.size
    assert seen > 16  # pushes happened, and the robots face many headings
    assert np.ptp(yaw_of(env.state.base_quat)) > 1.0
    env.close()


def test_riser_starts_put_the_trailing_pair_at_rest_against_a_riser():
    """riser_start_share 1: every stair-up reset with a moving stair command starts at rest,
    square to the flight, the trailing tyres 1 cm before a riser, the leading pair on the level
    above, no tyre inside a step; those episodes leave the curriculum level unchanged."""
    env = make_env(
        24,
        terrain="curriculum-stairs",
        seed=8,
        curriculum={"riser_start_share": 1.0, "max_init_level": 6},
        commands={"stair_speed": (0.3, 0.8)},
    )
    starts = np.flatnonzero(env._riser_start)
    types = env.grid.tile_types[env.terrain_level, env.terrain_col]
    stairs_up = TERRAIN_TYPES.index("stairs_up")
    eligible = (types == stairs_up) & env.heading_mode & (np.abs(env.commands[:, 0]) > 0)
    assert starts.size >= 4 and set(starts) <= set(np.flatnonzero(eligible))
    data = mujoco.MjData(env.sim.models[0])
    wheels = [env.sim.models[0].body(name).id for name in C.WHEEL_BODY_NAMES]
    tyre = np.linspace(-C.WHEEL_RADIUS, C.WHEEL_RADIUS, 9)
    for i in starts:
        data.qpos[:] = env.sim.qpos[i]
        mujoco.mj_kinematics(env.sim.models[0], data)
        centre = data.xpos[wheels]  # (4, 3) world
        yaw = yaw_of(env.sim.qpos[i, 3:7][None])[0]
        sign = 1.0 if env.commands[i, 0] > 0 else -1.0
        travel = sign * np.array([np.cos(yaw), np.sin(yaw)])
        assert abs(np.sin(2 * yaw)) < 1e-9  # square to the world-axis flights
        trailing = ~C.FRONT_LEGS if sign > 0 else C.FRONT_LEGS
        riser = stair_riser(env.grid.config.difficulties[env.terrain_level[i]], env.grid.config)
        for w in range(4):
            xy = centre[w, :2] + tyre[:, None] * travel
            under = env.ground.height_at(xy[:, 0], xy[:, 1]).max()
            # above the ground, not inside a step; with the reset's joint noise, and a tyre
            # straddling a tread's edge, a wheel may start up to a riser and 10 cm high
            assert -1e-9 <= centre[w, 2] - C.WHEEL_RADIUS - under < riser + 0.1
        gaps = []  # m, from each trailing tyre's front to the riser ahead of it
        for w in np.flatnonzero(trailing):
            ray = centre[w, :2] + np.arange(0.0, 0.5, 0.002)[:, None] * travel
            rise = env.ground.height_at(ray[:, 0], ray[:, 1]) - env.ground.height_at(*ray[0])
            gaps.append(0.002 * np.argmax(rise > 0.5 * riser) - C.WHEEL_RADIUS)
        # the pair 1 cm away on average (the reset's joint noise moves each wheel a few cm)
        assert 0.0 <= np.mean(gaps) <= 0.02 and -0.03 <= min(gaps) and max(gaps) <= 0.05
        lead = env.ground.height_at(centre[~trailing, 0], centre[~trailing, 1]).mean()
        assert lead - env.ground.height_at(centre[trailing, 0], centre[trailing, 1]).mean() > (
            0.5 * riser
        )
    assert np.all(env.sim.qvel[starts] == 0.0)
    # a riser start's episode neither promotes nor demotes, however far it went
    levels = env.terrain_level.copy()
    env.sim.qpos[:, :2] = env.spawn_xy + np.array([3.0, 0.0])
    env._read_state()
    env._update_curriculum(np.arange(env.num_envs))
    assert np.array_equal(env.terrain_level[starts], levels[starts])
    others = np.setdiff1d(np.arange(env.num_envs), starts)
    assert np.any(env.terrain_level[others] != levels[others])
    env.close()
    with pytest.raises(ValueError, match="riser_start_share"):
        make_env(1, terrain="curriculum-stairs", curriculum={"riser_start_share": 1.5})


def test_wheel_spread_is_the_default_poses_wheelbase_when_standing(flat_env):
    """The reward input ``wheel_spread``: front pair ahead of the rear pair along the heading,
    0.386 m at the default pose (FR/FL 0.186 m ahead of the base, RR/RL 0.200 m behind)."""
    flat_env.step(torch.zeros(flat_env.num_envs, C.NUM_JOINTS))
    spread = wheel_spread(flat_env.state)
    assert spread == pytest.approx(np.full(flat_env.num_envs, 0.386), abs=0.02)
