"""One ground truth: the height query agrees with MuJoCo's compiled geometry (ray casts), box
risers are vertical, robots stand on every terrain type, and the re-posed box pool collides as a
freshly compiled model of the same boxes does."""

import copy

import mujoco
import numpy as np
import pytest
import torch

from atros_wbc.robot.constants import NUM_JOINTS
from atros_wbc.robot.model import compile_model, load_robot_spec
from atros_wbc.sim import make_env
from atros_wbc.sim.ground import CONTACT_REACH, Ground
from atros_wbc.sim.scenarios import STAIR_SCENARIOS, StairGeometry, make_scenario
from atros_wbc.sim.scene import add_terrain
from atros_wbc.sim.terrain_grid import generate_terrain
from atros_wbc.sim.terrain_tiles import TerrainConfig
from atros_wbc.sim.terrain_types import BOX_TERRAINS, TERRAIN_TYPES

ALL_TYPES = TerrainConfig(
    num_levels=3, num_cols=len(TERRAIN_TYPES), proportions=dict.fromkeys(TERRAIN_TYPES, 1.0)
)
FAR = np.array([-500.0, -500.0])  # where the robot is parked while rays are cast


def build_world():
    """A grid of every terrain type and one model whose ground follows it."""
    grid = generate_terrain(ALL_TYPES, seed=3)
    ground = Ground(grid.terrain)
    spec = load_robot_spec()
    ground.add_to_spec(spec)
    model = compile_model(spec, "pd")
    ground.bind([model])
    return grid, ground, model


@pytest.fixture(scope="module")
def world():
    return build_world()


def ray_heights(model: mujoco.MjModel, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height of the first surface a vertical ray from z = 10 m meets at each point."""
    data = mujoco.MjData(model)
    data.qpos[:2] = FAR
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, np.int32)
    out = np.empty(len(x))
    for i, (px, py) in enumerate(zip(x, y, strict=True)):
        d = mujoco.mj_ray(
            model, data, np.array([px, py, 10.0]), np.array([0, 0, -1.0]), None, 1, -1, geom
        )
        out[i] = 10.0 - d if d >= 0 else -np.inf
    return out


def window_points(ground: Ground, centre: np.ndarray, rng: np.random.Generator, count: int):
    """``count`` random points a robot at the box window's centre can touch, plus points 1-9 mm
    either side of every box edge there."""
    reach = ground.box_recenter_m + 0.55
    pts = centre + rng.uniform(-reach, reach, (count, 2))
    h = ground.box_half
    local = ground.boxes.overlapping(
        *(centre[0] + np.array([-reach, reach])), *(centre[1] + np.array([-reach, reach]))
    )
    edges = []
    for lo, hi in zip(local.lo, local.hi, strict=True):
        for axis in (0, 1):
            for edge in (lo[axis], hi[axis]):
                if abs(edge - centre[axis]) >= h - 0.01:
                    continue  # clipped to the window: no real edge
                for offset in (-0.009, -0.004, -0.001, 0.001, 0.004, 0.009):
                    p = rng.uniform(-reach, reach, 2) + centre
                    p[axis] = edge + offset
                    edges.append(p)
    return np.vstack([pts, *([np.array(edges)] if edges else [])])


@pytest.mark.parametrize("name", TERRAIN_TYPES)
def test_ray_cast_equals_height_query_on_every_terrain_type(world, name):
    grid, ground, model = world
    rng = np.random.default_rng(0)
    col = list(grid.tile_types[0]).index(TERRAIN_TYPES.index(name))
    checked = near_edge = 0
    for level in range(grid.num_levels):
        centre = grid.tile_origins[level, col, :2] + rng.uniform(-3.0, 3.0, 2)
        ground.recenter(np.array([0]), centre[None])
        pts = window_points(ground, centre, rng, 400)
        ray = ray_heights(model, pts[:, 0], pts[:, 1])
        query = ground.height_at(pts[:, 0], pts[:, 1])
        np.testing.assert_allclose(ray, query, atol=1e-3, err_msg=f"{name} level {level}")
        checked += len(pts)
        near_edge += len(pts) - 400
    assert checked >= 1000
    if name in BOX_TERRAINS and name != "flat":  # a flat tile has no riser
        assert near_edge >= 100


def test_box_riser_is_one_vertical_jump(world):
    grid, ground, model = world
    col = list(grid.tile_types[0]).index(TERRAIN_TYPES.index("stairs_down"))
    level = grid.num_levels - 1
    cx, cy = grid.tile_origins[level, col, :2]
    half_platform = ALL_TYPES.platform_size / 2
    ground.recenter(np.array([0]), np.array([[cx + half_platform, cy]]))
    x = cx + half_platform + np.array([-0.0005, 0.0005])
    h = ray_heights(model, x, np.full(2, cy + 0.3))
    riser = ALL_TYPES.max_stair_height
    assert h[0] - h[1] == pytest.approx(riser, abs=1e-3)
    # flat on either side
    wide = ray_heights(
        model, cx + half_platform + np.array([-0.2, -0.01, 0.01, 0.2]), np.full(4, cy)
    )
    assert abs(wide[0] - wide[1]) < 1e-6 and abs(wide[2] - wide[3]) < 1e-6


@pytest.mark.parametrize("name", STAIR_SCENARIOS)
def test_stair_scenarios_are_box_risers_of_the_asked_geometry(name):
    stairs = StairGeometry(riser=0.14, tread=0.28, steps=6)
    sc = make_scenario(name, stairs=stairs)
    spec = load_robot_spec()
    add_terrain(spec, sc.terrain)
    model = compile_model(spec, "torque")
    first = sc.segments["descent" if name == "stairs_down" else "ascent"][0]
    risers = stairs.risers_from(first)
    x = np.concatenate([risers - 0.0005, risers + 0.0005])
    h = ray_heights(model, x, np.zeros_like(x))
    jumps = h[len(risers) :] - h[: len(risers)]
    sign = -1.0 if name == "stairs_down" else 1.0
    np.testing.assert_allclose(jumps, sign * 0.14, atol=1e-3)
    xs = np.linspace(-2.5, sc.goal_x + 2.5, 1500)
    ys = np.random.default_rng(1).uniform(-3.5, 3.5, xs.size)
    np.testing.assert_allclose(ray_heights(model, xs, ys), sc.terrain.height_at(xs, ys), atol=1e-3)


def test_robots_stand_on_every_terrain_type_without_penetration():
    n = 20  # one environment per column: every type
    env = make_env(n, terrain="curriculum-all", seed=5, randomization={"enabled": False})
    zeros = torch.zeros(n, NUM_JOINTS)
    for _ in range(100):  # 2 s
        env.step(zeros)
        assert not env._log.get("/episode/fall_rate", 0.0)
    st = env.state
    types = {TERRAIN_TYPES[i] for i in env.grid.tile_types[env.terrain_level, env.terrain_col]}
    assert types == set(TERRAIN_TYPES)
    assert st.base_height.min() > 0.2
    assert st.wheel_clearance.min() > -0.005
    data = mujoco.MjData(env.sim.models[0])
    for e in range(n):
        model = env.sim.models[e]
        data.qpos[:], data.qvel[:] = env.sim.qpos[e], env.sim.qvel[e]
        mujoco.mj_forward(model, data)
        depth = [-c.dist for c in data.contact[: data.ncon]]
        assert max(depth, default=0.0) < 0.005, f"env {e} penetrates {max(depth):.4f} m"
    env.close()


@pytest.mark.parametrize("after_empty_window", [False, True])
def test_reposed_pool_steps_like_a_compiled_model_of_the_same_boxes(after_empty_window):
    """The pool's geoms and refitted mid-phase tree collide exactly as MuJoCo's own compile of
    the same boxes: 1 s of a robot dropped onto a riser, both ways. Also when the pool was
    empty (a window without boxes) at the last ``mj_setConst``, as a reset's randomization
    runs it before the new window is posed: the broad phase then read the body's flags as 0."""
    grid, ground, model = build_world()  # its own: the fixture's windows move between tests
    col = list(grid.tile_types[0]).index(TERRAIN_TYPES.index("stairs_up"))
    cx, cy = grid.tile_origins[2, col, :2]
    start = np.array([cx + ALL_TYPES.platform_size / 2 + 0.1, cy + 0.2])
    if after_empty_window:
        ground.recenter(np.array([0]), FAR[None])
        assert not (model.geom_contype[ground.geom_ids(model)[1:]] > 0).any()
        mujoco.mj_setConst(model, mujoco.MjData(model))
    ground.recenter(np.array([0]), start[None])
    ids = ground.geom_ids(model)[1:]
    on = model.geom_contype[ids] > 0
    local = ground.boxes.overlapping(
        *(start[0] + np.array([-1.5, 1.5])), *(start[1] + np.array([-1.5, 1.5]))
    )
    assert on.sum() == len(local)

    ref_spec = load_robot_spec()
    for k in np.flatnonzero(on):
        g = ids[k]
        ref_spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=model.geom_pos[g],
            size=model.geom_size[g],
            condim=3,
            priority=1,
        )
    reference = compile_model(ref_spec, "pd")
    runs = []
    for m in (model, reference):
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        d.qpos[:2] = start
        d.qpos[2] = ground.height_at(start[0], start[1]) + 0.55
        mujoco.mj_forward(m, d)
        for _ in range(200):
            mujoco.mj_step(m, d)
        runs.append(d.qpos.copy())
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-6)


def test_same_seed_same_run_on_the_stair_curriculum():
    def run():
        env = make_env(6, terrain="curriculum-stairs", seed=7)
        actions = torch.from_numpy(
            np.random.default_rng(0).normal(0, 0.5, (30, 6, NUM_JOINTS))
        ).float()
        for a in actions:
            env.step(a)
        out = env.sim.state.copy()
        env.close()
        return out

    np.testing.assert_array_equal(run(), run())


def test_one_lookup_height_equals_the_full_query_on_cells_edges_and_height_fields():
    terrain = generate_terrain(ALL_TYPES, seed=3).terrain
    assert terrain._resolved is not None  # the grid's boxes sit on its own 5 cm cells
    rng = np.random.default_rng(2)
    x0, x1, y0, y1 = terrain.extent
    x, y = rng.uniform(x0, x1, 40_000), rng.uniform(y0, y1, 40_000)
    x[:8000] = np.round(x[:8000] / 0.05) * 0.05  # on cell edges: the neighbour cell counts too
    y[4000:12000] = np.round(y[4000:12000] / 0.05) * 0.05
    np.testing.assert_array_equal(terrain.height_at(x, y), terrain._full_height(x, y))
    assert terrain.height_at(x[0], y[0]) == terrain._full_height(x[:1], y[:1])[0]


def test_box_windows_of_many_robots_at_once_equal_each_window_on_its_own():
    """Re-posing many pools in one call (bucketed candidates, the batched pose and the
    summed-area test of the hidden height field) gives each model what its window asks for
    alone: the posed boxes are the set's boxes overlapping the window, clipped, and the height
    field is lowered exactly where every sample the robot can reach is under boxes. Centres
    at random, on the buckets' cell edges, on box edges and off the map."""
    grid = generate_terrain(ALL_TYPES, seed=3)
    ground = Ground(grid.terrain)
    spec = load_robot_spec()
    ground.add_to_spec(spec)
    model = compile_model(spec, "pd")
    rng = np.random.default_rng(7)
    x0, x1, y0, y1 = grid.terrain.extent
    centres = [
        np.column_stack([rng.uniform(x0 - 2, x1 + 2, 150), rng.uniform(y0 - 2, y1 + 2, 150)])
    ]
    cell, origin = ground._buckets.cell, ground._buckets.origin
    centres.append(origin + cell * rng.integers(0, 6, (40, 2)) + ground.box_half)  # cell edges
    edge = ground.boxes.lo[rng.integers(0, len(ground.boxes), 40)] + ground.box_half
    centres.append(edge)  # a window edge on a box edge: zero overlap, not posed
    tiles = grid.tile_origins[..., :2].reshape(-1, 2)
    centres.append(tiles + rng.uniform(-0.3, 0.3, tiles.shape))  # stair, pit and box tiles
    centres = np.vstack(centres)
    models = [copy.copy(model) for _ in range(len(centres))]
    ground.bind(models)
    ground.recenter_boxes(np.arange(len(centres)), centres)
    ids = ground.geom_ids(model)[1:]
    hm, h = grid.terrain.heightmap, ground.box_half
    lowered = 0
    for m, (cx, cy) in zip(models, centres, strict=True):
        local = ground.boxes.overlapping(cx - h, cx + h, cy - h, cy + h)
        on = m.geom_contype[ids] > 0
        assert on.sum() == len(local)
        posed = np.column_stack([m.geom_pos[ids][on], m.geom_size[ids][on]])
        expected = np.column_stack(
            [
                0.5 * (local.lo + local.hi),
                0.5 * (local.top + local.bottom),
                0.5 * (local.hi - local.lo),
                0.5 * (local.top - local.bottom),
            ]
        )
        key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
        np.testing.assert_array_equal(key(posed), key(expected))
        reach = ground.box_recenter_m + CONTACT_REACH + hm.resolution
        i0, j0 = (
            int(np.floor((c - reach - o) / hm.resolution))
            for c, o in zip((cx, cy), hm.origin, strict=True)
        )
        i1, j1 = (
            int(np.ceil((c + reach - o) / hm.resolution)) + 1
            for c, o in zip((cx, cy), hm.origin, strict=True)
        )
        patch = ground._hidden[max(j0, 0) : min(j1, hm.shape[0]), max(i0, 0) : min(i1, hm.shape[1])]
        hidden = patch.size > 0 and bool(patch.all())
        assert (m.body_pos[ground._ground_body, 2] < ground._low) == hidden
        lowered += hidden
    assert 0 < lowered < len(centres)
