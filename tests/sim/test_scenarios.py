"""Evaluation scenarios: construction, determinism, commands, and geometry measured in MuJoCo."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from atros_wbc.sim.scenarios import (
    SCENARIO_NAMES,
    STAIR_SCENARIOS,
    StairGeometry,
    make_scenario,
    stair_down_layout,
    stair_layout,
)
from atros_wbc.sim.scene import add_terrain
from atros_wbc.sim.terrain_types import CONTACT_PROFILES


def ray_heights(terrain, x: np.ndarray, y: float) -> np.ndarray:
    """Ground heights [m] under world points ``(x, y)`` from vertical MuJoCo ray casts onto a
    model of the scenario's whole terrain: its height field and its box geoms
    (:func:`add_terrain`, as the evaluation scene)."""
    spec = mujoco.MjSpec()
    add_terrain(spec, terrain)
    model = spec.compile()
    assert model.ngeom == 1 + len(terrain.boxes)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    top = 5.0
    geom = np.zeros(1, np.int32)
    heights = np.empty(len(x))
    for k, xk in enumerate(x):
        dist = mujoco.mj_ray(
            model, data, np.array([xk, y, top]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom
        )
        assert dist > 0 and 0 <= geom[0] < model.ngeom  # the height field (0) or a box
        heights[k] = top - dist
    return heights


def detect_risers(x: np.ndarray, h: np.ndarray, tol: float = 1e-3):
    """Risers of a sampled profile: groups of consecutive intervals where the height changes;
    returns their x centres [m] and total height changes [m]."""
    changing = np.abs(np.diff(h)) > tol
    centres, rises = [], []
    k = 0
    while k < len(changing):
        if not changing[k]:
            k += 1
            continue
        start = k
        while k < len(changing) and changing[k]:
            k += 1
        centres.append(0.5 * (x[start] + x[k]))
        rises.append(h[k] - h[start])
    return np.array(centres), np.array(rises)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
@pytest.mark.parametrize("seed", [0, 1])
def test_every_scenario_builds_on_a_large_enough_level_start(name, seed):
    sc = make_scenario(name, seed=seed)
    hm = sc.terrain.heightmap
    assert sc.name == name
    assert hm.resolution == 0.05 and hm.heights.dtype == np.float32
    assert sc.terrain_type == ("grass" if name == "grass" else "flat")
    assert sc.terrain_type in CONTACT_PROFILES
    # box geoms exactly on the stair courses
    assert (len(sc.terrain.boxes) > 0) == (name in STAIR_SCENARIOS)
    x_min, x_max, y_min, y_max = sc.terrain.extent
    assert sc.terrain.extent == hm.extent
    sx, sy = sc.start_xy
    assert x_min <= sx - 2.0 and x_max >= sc.goal_x + 2.0
    assert y_min <= sy - 3.0 and y_max >= sy + 3.0
    assert sx < sc.goal_x < x_max
    # level ground over a 1 m square around the start
    gx, gy = np.meshgrid(np.linspace(sx - 0.5, sx + 0.5, 21), np.linspace(sy - 0.5, sy + 0.5, 21))
    ground = sc.terrain.height_at(gx, gy)
    assert np.ptp(ground) <= 1e-3
    assert sc.start_height == pytest.approx(float(ground.mean()), abs=1e-3)
    assert sc.start_height == 0.0  # every course starts at z = 0 (grass: on its level pad)
    # time for the course at the commanded speed, plus margin
    travel = (sc.goal_x - sx) / abs(sc.speed)
    assert travel + sc.ramp < sc.duration < 3 * travel
    # segments tile [start, goal] in driving order
    bounds = list(sc.segments.values())
    assert bounds[0][0] == pytest.approx(sx) and bounds[-1][1] == pytest.approx(sc.goal_x)
    for (_, end), (start, _) in itertools.pairwise(bounds):
        assert end == pytest.approx(start)


def test_default_speeds_and_seed_dependence():
    speeds = {name: make_scenario(name).speed for name in SCENARIO_NAMES}
    assert speeds == {
        "flat": 1.0,
        "grass": 1.0,
        "stairs": 0.5,
        "stairs_backward": -0.5,
        "stairs_down": 0.5,
        "slope": 0.7,
        "turn": 1.0,
    }
    for name in SCENARIO_NAMES:
        a, b = make_scenario(name, seed=0), make_scenario(name, seed=1)
        same = np.array_equal(a.terrain.heightmap.heights, b.terrain.heightmap.heights)
        assert same == (name != "grass"), name
        assert a.terrain.boxes.equals(b.terrain.boxes), name  # boxes never depend on the seed
        assert a.terrain.equals(b.terrain) == (name != "grass")
        assert (a == b) == (name != "grass")
    grass = make_scenario("grass", seed=0).terrain.heightmap.heights
    assert 0.02 <= np.ptp(grass) <= 0.06 * 0.7 + 0.05 * 0.7 + 1e-6
    flat = make_scenario("flat").terrain
    assert flat.heightmap.heights.max() == 0.0 and flat.heightmap.heights.min() == 0.0
    assert len(flat.boxes) == 0


def test_unknown_scenario_and_bad_arguments():
    with pytest.raises(ValueError, match="unknown scenario") as err:
        make_scenario("ice_rink")
    assert all(name in str(err.value) for name in SCENARIO_NAMES)
    for speed in (0.0, -0.5, float("nan")):
        with pytest.raises(ValueError, match="speed"):
            make_scenario("flat", speed=speed)
    with pytest.raises(ValueError, match="seed"):
        make_scenario("flat", seed=-1)
    # a stair geometry applies to the stair scenarios only
    for name in set(SCENARIO_NAMES) - set(STAIR_SCENARIOS):
        with pytest.raises(ValueError, match="stair") as err:
            make_scenario(name, stairs=StairGeometry())
        assert name in str(err.value)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"riser": 0.005}, "riser"),
        ({"riser": 0.35}, "riser"),
        ({"riser": float("nan")}, "riser"),
        ({"tread": 0.1}, "tread"),
        ({"tread": 2.0}, "tread"),
        ({"tread": float("inf")}, "tread"),
        ({"steps": 0}, "steps"),
        ({"steps": 21}, "steps"),
        ({"steps": 2.5}, "steps"),
        ({"steps": True}, "steps"),
    ],
)
def test_stair_geometry_rejects_impossible_values_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        StairGeometry(**changes)


def test_stair_layouts_follow_the_geometry():
    default = StairGeometry()
    assert (default.riser, default.tread, default.steps) == (0.13, 0.30, 5)
    assert stair_layout() == stair_layout(default)
    # 2 m approach, 4 treads of 0.30 m up, 2 m landing, 4 down, 2 m run-out
    expected = [(0.0, 2.0), (2.0, 3.2), (3.2, 5.2), (5.2, 6.4), (6.4, 8.4)]
    np.testing.assert_allclose(list(stair_layout().values()), expected, atol=1e-12)
    assert list(stair_layout()) == ["approach", "ascent", "landing", "descent", "runout"]
    np.testing.assert_allclose(
        list(stair_down_layout().values()), [(0.0, 2.0), (2.0, 3.2), (3.2, 5.2)], atol=1e-12
    )
    # 8 treads of 0.25 m: the flight is 7 * 0.25 = 1.75 m long
    long = StairGeometry(riser=0.1, tread=0.25, steps=8)
    layout = stair_layout(long)
    assert layout["ascent"] == pytest.approx((2.0, 3.75))
    assert layout["descent"] == pytest.approx((5.75, 7.5))
    assert stair_down_layout(long)["runout"] == pytest.approx((3.75, 5.75))
    np.testing.assert_allclose(long.risers_from(2.0), 2.0 + 0.25 * np.arange(8))
    sc = make_scenario("stairs", stairs=long)
    assert sc.segments == layout and sc.goal_x == pytest.approx(7.5 + 2.0)
    assert sc.terrain.height_at(4.5, 0.0) == pytest.approx(8 * 0.1)  # the landing


def test_stairs_have_13_cm_risers_measured_by_mujoco_ray_casts():
    sc = make_scenario("stairs")
    # every 2 cm, 1 cm off the risers (they stand at whole multiples of 2 cm)
    x = np.arange(0.01, sc.goal_x, 0.02)
    h = ray_heights(sc.terrain, x, y=0.013)
    # ray casts agree with the terrain's height query (height field and boxes)
    np.testing.assert_allclose(h, sc.terrain.height_at(x, np.full_like(x, 0.013)), atol=1e-4)
    centres, rises = detect_risers(x, h)
    assert len(rises) == 10
    # box risers are vertical: each whole rise falls between two neighbouring 2 cm samples
    assert np.count_nonzero(np.abs(np.diff(h)) > 1e-3) == 10
    np.testing.assert_allclose(rises[:5], 0.13, atol=1e-4)
    np.testing.assert_allclose(rises[5:], -0.13, atol=1e-4)
    treads = np.concatenate([np.diff(centres[:5]), np.diff(centres[5:])])
    np.testing.assert_allclose(treads, 0.30, atol=1e-6)
    landing = centres[5] - centres[4]
    assert landing == pytest.approx(2.0, abs=1e-6)
    # 2 m approach and run-out at ground level, the landing 5 risers up
    assert centres[0] == pytest.approx(2.0, abs=1e-6)
    assert sc.goal_x - centres[-1] == pytest.approx(2.0, abs=1e-6)
    assert h[x < centres[0]].max() == pytest.approx(0.0, abs=1e-4)
    assert h[x < centres[0]].min() == pytest.approx(0.0, abs=1e-4)
    assert h[(x > centres[4]) & (x < centres[5])] == pytest.approx(0.65, abs=1e-4)
    # flat treads: one level between neighbouring risers
    for a, b, level in zip(centres[:4], centres[1:5], 0.13 * np.arange(1, 5), strict=True):
        np.testing.assert_allclose(h[(x > a) & (x < b)], level, atol=1e-4)
    # the risers lie in the ascent and descent segments
    a0, a1 = sc.segments["ascent"]
    d0, d1 = sc.segments["descent"]
    assert np.all((centres[:5] > a0 - 0.1) & (centres[:5] < a1 + 0.1))
    assert np.all((centres[5:] > d0 - 0.1) & (centres[5:] < d1 + 0.1))
    # a straight band 4 m wide across the path; beside it the ground stays at approach level
    side = ray_heights(sc.terrain, np.array([4.2]), y=2.5)
    mid = ray_heights(sc.terrain, np.array([4.2]), y=-1.9)
    assert side[0] == pytest.approx(0.0, abs=1e-4) and mid[0] == pytest.approx(0.65, abs=1e-4)
    # the band's side is a vertical wall too: 1 mm either side of y = 2 m
    wall = [ray_heights(sc.terrain, np.array([4.2]), y=y)[0] for y in (1.9995, 2.0005)]
    assert wall == pytest.approx([0.65, 0.0], abs=1e-4)


def test_stairs_down_descends_the_same_five_risers_from_the_start_level():
    sc, full = make_scenario("stairs_down"), make_scenario("stairs")
    x = np.arange(0.01, sc.goal_x, 0.02)  # 1 cm off the risers
    h = ray_heights(sc.terrain, x, y=-0.27)
    np.testing.assert_allclose(h, sc.terrain.height_at(x, np.full_like(x, -0.27)), atol=1e-4)
    centres, rises = detect_risers(x, h)
    np.testing.assert_allclose(rises, -0.13, atol=1e-4)
    assert len(rises) == 5
    assert np.count_nonzero(np.abs(np.diff(h)) > 1e-3) == 5  # vertical: one interval each
    np.testing.assert_allclose(np.diff(centres), 0.30, atol=1e-6)
    assert centres[0] == pytest.approx(2.0, abs=1e-6)
    assert sc.goal_x - centres[-1] == pytest.approx(2.0, abs=1e-6)
    assert h[x < centres[0]] == pytest.approx(0.0, abs=1e-4)  # the start level, on boxes
    assert h[x > centres[-1]] == pytest.approx(-0.65, abs=1e-4)
    # the lowest level is the height field, all at -steps * riser; the boxes carry z = 0 ...
    hm = sc.terrain.heightmap
    assert hm.heights.min() == hm.heights.max() == pytest.approx(-0.65)
    assert sc.terrain.boxes.top.max() == 0.0 and sc.terrain.boxes.top.min() == pytest.approx(-0.52)
    # ... and the side areas beyond |y| = 2 m, at z = 0 the whole length of the map
    x_min, x_max, y_min, y_max = sc.terrain.extent
    for y in (y_min + 0.01, -2.1, 2.1, y_max - 0.01):
        side = ray_heights(sc.terrain, np.linspace(x_min + 0.01, x_max - 0.01, 50), y=y)
        np.testing.assert_allclose(side, 0.0, atol=1e-4)
    wall = [ray_heights(sc.terrain, np.array([4.0]), y=y)[0] for y in (1.9995, 2.0005)]
    assert wall == pytest.approx([-0.65, 0.0], abs=1e-4)
    # the same steps as the full course's descent, shifted to start at the top level
    d0, d1 = sc.segments["descent"]
    f0, f1 = full.segments["descent"]
    assert d1 - d0 == pytest.approx(f1 - f0)
    assert np.all((centres > d0 - 0.1) & (centres < d1 + 0.1))


def test_stairs_backward_faces_minus_x_and_moves_plus_x():
    fwd, back = make_scenario("stairs"), make_scenario("stairs_backward")
    assert np.array_equal(back.terrain.heightmap.heights, fwd.terrain.heightmap.heights)
    assert back.terrain.heightmap.origin == fwd.terrain.heightmap.origin
    assert back.terrain.equals(fwd.terrain) and len(back.terrain.boxes) == 5
    assert back.segments == fwd.segments and back.goal_x == fwd.goal_x
    assert back.start_yaw == pytest.approx(np.pi) and fwd.start_yaw == 0.0
    v = back.command(np.array([5.0]))[0]
    assert v[0] == pytest.approx(-0.5)
    c, s = np.cos(back.start_yaw), np.sin(back.start_yaw)
    world = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
    assert world[0] == pytest.approx(0.5) and world[1] == pytest.approx(0.0, abs=1e-12)
    assert make_scenario("stairs_backward", speed=0.3).speed == pytest.approx(-0.3)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_commands_ramp_from_zero_to_the_speed(name):
    sc = make_scenario(name)
    t = np.array([-1.0, 0.0, 0.25 * sc.ramp, 0.5 * sc.ramp, sc.ramp, 3.0, sc.duration])
    cmd = sc.command(t)
    assert cmd.shape == (7, 3)
    np.testing.assert_allclose(cmd[:, 0], sc.speed * np.array([0, 0, 0.25, 0.5, 1, 1, 1]))
    np.testing.assert_array_equal(cmd[:, 1:], 0.0)
    grid = sc.command(np.linspace(0, 4, 12).reshape(3, 4))
    assert grid.shape == (3, 4, 3)
    assert np.all(np.diff(np.abs(grid[..., 0]).ravel()) >= 0)
    assert sc.ramp == pytest.approx(1.0)


def test_slope_ramps_are_20_degrees():
    sc = make_scenario("slope")
    x = np.arange(0.0, sc.goal_x, 0.05)
    h = ray_heights(sc.terrain, x, y=0.013)
    # MuJoCo's triangulated height field is the height query's surface
    np.testing.assert_allclose(h, sc.terrain.height_at(x, np.full_like(x, 0.013)), atol=1e-4)
    assert len(sc.terrain.boxes) == 0
    angle = np.degrees(np.arctan(np.diff(h) / 0.05))
    up = (x[:-1] > 2.05) & (x[:-1] < 3.95)
    down = (x[:-1] > 6.05) & (x[:-1] < 7.95)
    np.testing.assert_allclose(angle[up], 20.0, atol=0.1)
    np.testing.assert_allclose(angle[down], -20.0, atol=0.1)
    plateau = h[(x > 4.05) & (x < 5.95)]
    np.testing.assert_allclose(plateau, 2.0 * np.tan(np.radians(20.0)), atol=1e-3)
    assert np.all(h[x < 1.95] == pytest.approx(0.0, abs=1e-4))
    assert np.all(h[x > 8.05] == pytest.approx(0.0, abs=1e-4))


def test_speed_override_scales_duration():
    slow, fast = make_scenario("flat"), make_scenario("flat", speed=2.0)
    assert fast.speed == 2.0
    assert fast.duration - fast.ramp == pytest.approx((slow.duration - slow.ramp) / 2)


def test_heading_hold_steers_back_to_the_course_heading():
    from atros_wbc.sim.scenarios import HEADING_GAIN, HEADING_MAX_RATE

    forward, backward = make_scenario("flat"), make_scenario("stairs_backward")
    t = np.array([5.0, 5.0, 5.0])
    yaw = np.array([0.1, -0.2, 2.0])  # left of the heading, right of it, far off
    rate = forward.command(t, yaw)[:, 2]
    np.testing.assert_allclose(rate, [-0.1 * HEADING_GAIN, 0.2 * HEADING_GAIN, -HEADING_MAX_RATE])
    # facing -x (start_yaw = pi): the error wraps through +-pi
    rate = backward.command(t, np.array([np.pi - 0.1, -np.pi + 0.1, np.pi]))[:, 2]
    np.testing.assert_allclose(rate, [0.1 * HEADING_GAIN, -0.1 * HEADING_GAIN, 0.0], atol=1e-12)
    np.testing.assert_array_equal(forward.command(t)[:, 2], 0.0)  # no yaw given: no steering


def test_turn_switches_the_held_heading_left_and_right():
    from atros_wbc.sim.scenarios import RAMP_TIME, TURN_HEADINGS, TURN_MAX_RATE, Scenario

    turn = make_scenario("turn")
    first, second = turn.headings[0][0], turn.headings[1][0]
    assert first == pytest.approx(RAMP_TIME / 2 + TURN_HEADINGS[0][0] / 1.0)
    np.testing.assert_allclose(
        turn.heading(np.array([0.0, first - 1e-6, first, second])), [0, 0, np.pi / 4, -np.pi / 4]
    )
    # at heading 0: nothing before the first change, then a left turn at the larger rate limit
    rate = turn.command(np.array([first - 0.1, first, second]), np.zeros(3))[:, 2]
    np.testing.assert_allclose(rate, [0.0, np.pi / 4, -np.pi / 4])
    assert turn.command(np.array([second]), np.array([1.0]))[0, 2] == -TURN_MAX_RATE
    from atros_wbc.sim.config import CommandConfig

    assert TURN_MAX_RATE == CommandConfig().initial_ranges[2][1]  # inside the trained range
    # half the speed: the same path, the changes twice as late, the longer time limit
    slow = make_scenario("turn", speed=0.5)
    assert slow.headings[1][0] - RAMP_TIME / 2 == pytest.approx(2 * (second - RAMP_TIME / 2))
    assert slow.duration > make_scenario("flat", speed=0.5).duration
    base = make_scenario("flat")
    kwargs = {f: getattr(base, f) for f in ("name", "terrain", "terrain_type", "start_xy")}
    kwargs |= {f: getattr(base, f) for f in ("start_yaw", "duration", "goal_x", "segments")}
    with pytest.raises(ValueError, match="time order"):
        Scenario(**kwargs, speed=1.0, headings=((3.0, 0.5), (2.0, 0.0)))
    with pytest.raises(ValueError, match="max_yaw_rate"):
        Scenario(**kwargs, speed=1.0, max_yaw_rate=0.0)


def test_the_wbc_drives_the_turn_course_tracking_its_yaw_rate():
    """MuJoCo + the whole-body controller (skid steer): the weave is driven, the yaw rate
    follows the heading commands (the learned policies' turning: docs/training-log.md), in
    three of four seeded episodes at least. Seed 0 collapses in the last hard turn (about
    0.8 rad/s at 1 m/s, 0.5 m before the goal) in some processes and not in others: the
    QP's last-bit differences between processes (docs/baseline.md) decide it, so the
    collapse is a margin of the skid-steering mode, counted here rather than hidden."""
    from atros_wbc.energy import summarize
    from atros_wbc.evaluation import evaluate

    runs = evaluate("turn", ["wbc-drive"], 4, seed=0)
    assert sum(r.success for r in runs) >= 3
    for run in (r for r in runs if r.success):
        s = summarize(run.log)
        assert s["tracking_rmse_yaw_radps"] < 0.3
        assert np.abs(run.log.command[:, 2]).max() > 0.7  # it was asked to turn hard
        yaw_turned = np.abs(run.log.base_ang_vel[:, 2]).max()
        assert yaw_turned > 0.5


def test_scenario_episodes_start_standing_still():
    from atros_wbc.robot.constants import DEFAULT_JOINT_POS, LEG_IDS
    from atros_wbc.sim import make_env
    from atros_wbc.sim.scenarios import START_OFFSET_RAD

    env = make_env(8, scenario="flat", seed=3, num_threads=1)
    qvel = env.sim.qvel
    assert np.all(qvel[:, 0:6] == 0.0)
    offsets = env.sim.qpos[:, 7 + LEG_IDS] - DEFAULT_JOINT_POS[LEG_IDS]
    assert np.all(np.abs(offsets) <= START_OFFSET_RAD)
    env.close()


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_ray_casts_equal_the_height_query_over_the_whole_map(name):
    """The scenario's MuJoCo ground (height field + boxes, :func:`add_terrain`) is the surface
    that ``Scenario.terrain.height_at`` (start heights, height scans) reads, everywhere."""
    sc = make_scenario(name)
    x_min, x_max, y_min, y_max = sc.terrain.extent
    rng = np.random.default_rng(2)
    for y in rng.uniform(y_min, y_max, 4):
        x = rng.uniform(x_min, x_max, 100)
        h = ray_heights(sc.terrain, x, y=float(y))
        np.testing.assert_allclose(h, sc.terrain.height_at(x, np.full_like(x, y)), atol=1e-4)


def test_a_payload_updates_the_mass_its_rolling_resistance_and_derived_quantities():
    """``ScenarioWorld.add_payload`` as training's randomization: 3 kg on the trunk raise the
    robot's mass, scale the wheels' rolling resistance (c_rr x load x r) with it and refresh
    MuJoCo's derived quantities (the trunk's subtree mass)."""
    from atros_wbc.robot.constants import FLOATING_BASE_NV, WHEEL_IDS
    from atros_wbc.sim.world import ScenarioWorld

    world = ScenarioWorld(make_scenario("flat"))
    wheel_dofs = FLOATING_BASE_NV + WHEEL_IDS
    mass, rolling = world.mass, world.model.dof_frictionloss[wheel_dofs].copy()
    subtree = world.model.body_subtreemass[world.model.body("base").id]
    world.add_payload(3.0)
    assert world.mass == pytest.approx(mass + 3.0)
    rolling_now = world.model.dof_frictionloss[wheel_dofs]
    np.testing.assert_allclose(rolling_now, rolling * world.mass / mass)
    assert world.model.body_subtreemass[world.model.body("base").id] == pytest.approx(subtree + 3.0)
