"""Terrain grid and sub-terrain generators: layout, determinism, measured geometry, validation."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from atros_wbc.robot.constants import WHEEL_RADIUS
from atros_wbc.sim.heightmap import HeightMap, Terrain
from atros_wbc.sim.scene import add_terrain
from atros_wbc.sim.terrain_grid import column_types, generate_terrain
from atros_wbc.sim.terrain_tiles import (
    OUTER_RING_MIN,
    STAIRS_CURRICULUM,
    STAIRS_TRACKING_CURRICULUM,
    SUB_TERRAINS,
    TERRAIN_MIXES,
    BoxTile,
    TerrainConfig,
    grid_config,
    stair_riser,
)
from atros_wbc.sim.terrain_types import (
    BOX_TERRAINS,
    CONTACT_PROFILES,
    TERRAIN_TYPES,
    terrain_type_index,
)

CFG = TerrainConfig()
N = CFG.tile_samples
RES = CFG.resolution
SIDE = N * RES  # tile side [m]
MID = SIDE / 2 + 0.013  # a line across the tile centre, off every box edge (edges lie on RES)
ALL = TerrainConfig(
    num_levels=4, num_cols=len(TERRAIN_TYPES), proportions=TERRAIN_MIXES["curriculum-all"]
)


@pytest.fixture(scope="module")
def grid():
    return generate_terrain(CFG, seed=0)


@pytest.fixture(scope="module")
def all_grid():
    """Every terrain type in one column each (curbs are not in the default proportions)."""
    return generate_terrain(ALL, seed=0)


def tile(
    name: str, difficulty: float, seed: int = 7, config: TerrainConfig = CFG
) -> np.ndarray | BoxTile:
    return SUB_TERRAINS[name](difficulty, np.random.default_rng(seed), N, RES, config)


def tile_terrain(
    name: str, difficulty: float, seed: int = 7, config: TerrainConfig = CFG
) -> Terrain:
    """The tile as a :class:`Terrain` in tile-local coordinates (box tiles: height field plus
    boxes, as generate_terrain places them)."""
    t = tile(name, difficulty, seed, config)
    if isinstance(t, BoxTile):
        return Terrain(HeightMap(t.heights, RES), t.boxes)
    return Terrain(HeightMap(t, RES))


def profile(terrain: Terrain, y: float = MID, step: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """``terrain.height_at`` every ``step`` [m] along x across the tile at ``y``; the points sit
    half a step off the RES grid, so no point lies on a box edge."""
    x = np.arange(step / 2, SIDE, step)
    return x, terrain.height_at(x, np.full_like(x, y))


def risers(profile: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Indices i (jump between samples i and i + 1) and heights of the jumps of a 1-D profile."""
    jumps = np.diff(profile.astype(float))
    idx = np.flatnonzero(np.abs(jumps) > tol)
    return idx, jumps[idx]


def vertical_edges(terrain: Terrain, y: float = MID) -> tuple[np.ndarray, np.ndarray]:
    """Every height change along the line at ``y``: its x [m] and height [m]. Asserts each is
    vertical: no change is spread over two 1 mm intervals, it sits on a box edge (a multiple
    of RES), and 0.1 mm either side of that edge the height already differs by all of it."""
    x, h = profile(terrain, y)
    idx, jumps = risers(h)
    assert np.all(np.diff(idx) > 1), "a height change spread over more than 1 mm"
    edges = np.round((x[idx] + x[idx + 1]) / 2 / RES) * RES
    np.testing.assert_allclose(edges, (x[idx] + x[idx + 1]) / 2, atol=1e-9)
    yy = np.full_like(edges, y)
    sides = terrain.height_at(edges + 1e-4, yy) - terrain.height_at(edges - 1e-4, yy)
    np.testing.assert_allclose(sides, jumps, atol=1e-6)
    return edges, jumps


def ray_heights(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height [m] of the first surface a vertical ray from z = 5 m meets on a MuJoCo model of
    ``terrain`` alone (height field plus box geoms, :func:`add_terrain`)."""
    spec = mujoco.MjSpec()
    add_terrain(spec, terrain)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, np.int32)
    out = np.empty(len(x))
    for k, (px, py) in enumerate(zip(x, y, strict=True)):
        start = np.array([px, py, 5.0])
        d = mujoco.mj_ray(model, data, start, np.array([0, 0, -1.0]), None, 1, -1, geom)
        assert d >= 0 and geom[0] >= 0
        out[k] = 5.0 - d
    return out


# --------------------------------------------------------------------------------------------
# Grid layout
# --------------------------------------------------------------------------------------------
def test_default_grid_has_levels_as_rows_and_every_type(grid):
    assert grid.tile_types.shape == (10, 20)
    assert grid.tile_types.size >= 200
    # every type with a positive default proportion (all but curbs)
    positive = {terrain_type_index(k) for k, v in CFG.proportions.items() if v > 0}
    assert positive == set(range(len(TERRAIN_TYPES))) - {terrain_type_index("curbs")}
    assert set(grid.tile_types.ravel()) == positive
    # every row holds the same column types; rows differ only by difficulty
    assert np.all(grid.tile_types == grid.tile_types[0])
    np.testing.assert_allclose(grid.tile_difficulty, np.arange(10) / 9)
    # columns by proportion: 2 flat, 4 grass, 3 + 3 stairs, 2 + 2 slopes, 4 rough, no curbs
    counts = np.bincount(grid.tile_types[0], minlength=len(TERRAIN_TYPES))
    assert list(counts) == [2, 4, 3, 3, 2, 2, 4, 0]
    # whole map: border + 10 x 20 tiles of 8 m at 5 cm
    assert grid.heightmap is grid.terrain.heightmap
    assert grid.heightmap.shape == (2 * 120 + 20 * 160 + 1, 2 * 120 + 10 * 160 + 1)
    assert grid.terrain.extent == pytest.approx((0.0, 92.0, 0.0, 172.0))
    assert grid.heightmap.heights.dtype == np.float32
    # boxes on the flat and stair tiles only, each box carrying its tile's index as group
    box_tiles = {
        i * grid.num_cols + j
        for i in range(grid.num_levels)
        for j in range(grid.num_cols)
        if grid.type_name(i, j) in BOX_TERRAINS
    }
    assert len(box_tiles) == 10 * (2 + 6)  # 2 flat, 3 stairs up, 3 stairs down columns
    assert set(np.unique(grid.terrain.boxes.group)) == box_tiles


def test_curriculum_all_mix_gives_every_type_its_columns(all_grid):
    # 8 types sharing 20 columns equally: 2.5 each, floored to 2 (16 columns); the 4 left go by
    # largest remainder, all tied at 0.5, so in TERRAIN_TYPES order to the first four types
    counts = np.bincount(column_types(TERRAIN_MIXES["curriculum-all"], 20), minlength=8)
    assert list(counts) == [3, 3, 3, 3, 2, 2, 2, 2]
    # one column per type when there are as many columns as types
    assert list(all_grid.tile_types[0]) == list(range(len(TERRAIN_TYPES)))
    assert all_grid.type_name(0, terrain_type_index("curbs")) == "curbs"


@pytest.mark.parametrize("which", ["grid", "all_grid"])
def test_border_is_flat_and_tile_edges_meet(request, which):
    g = request.getfixturevalue(which)
    cfg, terrain = g.config, g.terrain
    h = terrain.heightmap.heights
    nb, n, res = cfg.border_samples, cfg.tile_samples, cfg.resolution
    assert np.all(h[:nb] == 0) and np.all(h[-nb:] == 0)
    assert np.all(h[:, :nb] == 0) and np.all(h[:, -nb:] == 0)
    # no box reaches into the border
    boxes = terrain.boxes
    assert np.all(boxes.lo >= cfg.border - 1e-9)
    assert boxes.hi[:, 0].max() <= cfg.border + g.num_levels * cfg.tile_size + 1e-9
    assert boxes.hi[:, 1].max() <= cfg.border + g.num_cols * cfg.tile_size + 1e-9
    along = np.arange(2 * n - 1) * res / 2  # the first to the last sample, every half sample
    first, last = np.zeros_like(along), np.full_like(along, (n - 1) * res)
    for i in range(g.num_levels):
        for j in range(g.num_cols):
            x0, y0 = cfg.border + i * cfg.tile_size, cfg.border + j * cfg.tile_size
            # the ground (height field and boxes) along the tile's outer ring of samples
            rx = x0 + np.concatenate([along, along, first, last])
            ry = y0 + np.concatenate([first, last, along, along])
            ring = terrain.height_at(rx, ry)
            name = g.type_name(i, j)
            if name in ("flat", "slope_up", "slope_down", *BOX_TERRAINS):
                assert np.all(ring == 0.0), (i, j, name)
            elif name == "grass":
                assert np.abs(ring).max() <= cfg.max_grass_roughness + cfg.max_grass_pit_depth
            else:
                assert np.abs(ring).max() <= cfg.max_obstacle_height + 0.02
            if name in BOX_TERRAINS:
                # the height field: 0 on the tile's first row and column, under the boxes elsewhere
                t = h[nb + j * n : nb + (j + 1) * n, nb + i * n : nb + (i + 1) * n]
                assert np.all(t[0] == 0.0) and np.all(t[:, 0] == 0.0)
                tops = boxes.top[boxes.group == i * g.num_cols + j]
                assert t[1:, 1:].max() < tops.min(), (i, j, name)


def test_same_seed_is_bit_identical_other_seed_differs(grid):
    again = generate_terrain(CFG, seed=0)
    assert again.heightmap.heights.tobytes() == grid.heightmap.heights.tobytes()
    assert again.terrain.equals(grid.terrain)
    np.testing.assert_array_equal(again.tile_origins, grid.tile_origins)
    other = generate_terrain(CFG, seed=1)
    assert not np.array_equal(other.heightmap.heights, grid.heightmap.heights)
    # only the random types change: stairs with other treads (other boxes), grass, rough
    assert not other.terrain.boxes.equals(grid.terrain.boxes)
    assert np.array_equal(other.tile_types, grid.tile_types)


def test_tile_origins_are_tile_centres_on_the_ground(grid):
    o = grid.tile_origins
    assert o.shape == (10, 20, 3)
    np.testing.assert_allclose(o[:, 0, 0], 6.0 + 8.0 * (np.arange(10) + 0.5))
    np.testing.assert_allclose(o[0, :, 1], 6.0 + 8.0 * (np.arange(20) + 0.5))
    np.testing.assert_allclose(o[..., 2], grid.terrain.height_at(o[..., 0], o[..., 1]))
    level, col = grid.tile_of(o[..., 0], o[..., 1])
    np.testing.assert_array_equal(level, np.arange(10)[:, None] + 0 * col)
    np.testing.assert_array_equal(col, np.arange(20)[None, :] + 0 * level)
    # centre heights: raised platform on stairs_down, pit on slope_up, level on flat
    types = list(grid.tile_types[0])
    j_down = types.index(terrain_type_index("stairs_down"))
    j_slope_up = types.index(terrain_type_index("slope_up"))
    j_flat = types.index(terrain_type_index("flat"))
    # stairs_down at difficulty 1: a whole number of 22 cm risers; 6 to 9 of them, as the
    # 2.45 m from the platform edge (1.25 m) to the outer ring's 0.3 m take 0.40-0.25 m treads
    steps = o[9, j_down, 2] / 0.22
    assert steps == pytest.approx(round(steps), abs=1e-4) and 6 <= round(steps) <= 9
    run = 8.0 / 2 - RES - 2.5 / 2 - 0.25  # centre to the nearer edge ring, less the platform
    assert o[9, j_slope_up, 2] == pytest.approx(-np.tan(np.radians(25.0)) * run, abs=1e-5)
    assert o[9, j_flat, 2] == 0.0
    # difficulty 0 is level everywhere but on the stairs, whose risers start at 2 cm
    for j, k in enumerate(types):
        name = TERRAIN_TYPES[k]
        if name in ("stairs_up", "stairs_down"):
            steps = o[0, j, 2] / CFG.min_stair_height
            assert abs(steps) == pytest.approx(round(abs(steps)), abs=1e-4)
            assert 6 <= round(abs(steps)) <= 9
            assert np.sign(steps) == (1 if name == "stairs_down" else -1)
        else:
            assert o[0, j, 2] == 0.0, name


def test_tile_of_and_type_name(grid):
    level, col = grid.tile_of(np.array([0.0, 6.0, 13.99, 85.99, 86.0, 50.0]), np.full(6, 7.0))
    np.testing.assert_array_equal(level, [-1, 0, 0, 9, -1, 5])
    np.testing.assert_array_equal(col, [-1, 0, 0, 0, -1, 0])
    assert grid.type_name(3, 0) == "flat"
    assert grid.type_name(3, 19) == "rough"
    assert grid.contact_profile(0, 2) == CONTACT_PROFILES["grass"]
    with pytest.raises(IndexError):
        grid.type_name(10, 0)


def test_column_types_give_every_positive_type_a_column():
    cols = column_types({"flat": 0.96, "grass": 0.01, "rough": 0.03}, 5)
    assert len(cols) == 5
    counts = np.bincount(cols, minlength=len(TERRAIN_TYPES))
    assert counts[terrain_type_index("grass")] == 1
    assert counts[terrain_type_index("rough")] == 1
    assert counts[terrain_type_index("flat")] == 3
    assert counts.sum() == counts[[0, 1, 6]].sum()  # zero-proportion types get none
    assert list(column_types({"slope_up": 1.0}, 3)) == [4, 4, 4]
    assert list(column_types({"curbs": 1.0}, 2)) == [7, 7]


@pytest.mark.parametrize(
    ("proportions", "columns"),
    [
        # 20 columns x (0.1, 0.05, 0.4, 0.25, 0.05, 0.05, 0, 0.1): whole numbers, no rounding
        (STAIRS_CURRICULUM, (2, 1, 8, 5, 1, 1, 0, 2)),
        # 20 x (0.2, 0.15, 0.35, 0.2, 0.05, 0.05): whole numbers; no rough, no curbs
        (STAIRS_TRACKING_CURRICULUM, (4, 3, 7, 4, 1, 1, 0, 0)),
    ],
    ids=["curriculum-stairs", "curriculum-stairs-flat"],
)
def test_stairs_curricula_are_mostly_stairs_and_reach_18_cm_risers(proportions, columns):
    cfg = TerrainConfig(proportions=proportions)
    counts = np.bincount(column_types(cfg.proportions, cfg.num_cols), minlength=len(TERRAIN_TYPES))
    assert tuple(counts) == columns  # in TERRAIN_TYPES order; no rough tiles
    named = dict(zip(TERRAIN_TYPES, counts, strict=True))
    assert named["stairs_up"] + named["stairs_down"] > cfg.num_cols / 2
    # the scenario's 13 cm risers lie inside the curriculum, which goes on past 18 cm
    risers = np.array([stair_riser(d, cfg) for d in cfg.difficulties])
    assert risers.max() >= 0.18 and risers.min() == pytest.approx(0.02)
    assert np.any(np.abs(risers - 0.13) < 0.015)


# --------------------------------------------------------------------------------------------
# Sub-terrains: measured geometry
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_stair_height_grows_strictly_with_difficulty(name):
    difficulties = np.linspace(0.0, 1.0, 11)
    steps = []
    for d in difficulties:
        _, jumps = vertical_edges(tile_terrain(name, d))
        np.testing.assert_allclose(np.abs(jumps), np.abs(jumps[0]), atol=1e-6)  # one riser a tile
        steps.append(abs(jumps[0]))
        # the boxes: terrace levels one riser apart, from the outer ring at 0
        levels = np.unique(tile(name, d).boxes.top)
        assert 0.0 in levels
        np.testing.assert_allclose(np.diff(levels), steps[-1], atol=1e-6)
    assert np.all(np.diff(steps) > 0)
    np.testing.assert_allclose(steps, 0.02 + difficulties * (0.22 - 0.02), atol=1e-6)
    np.testing.assert_allclose(steps, [stair_riser(d, CFG) for d in difficulties], atol=1e-12)
    assert steps[0] == pytest.approx(CFG.min_stair_height) and steps[-1] >= 0.22 - 1e-6


PYRAMIDS = dataclasses.replace(CFG, narrow_flight_share=0.0)
"""Stairs up as full pyramids only (no narrow flights)."""
FLIGHTS = dataclasses.replace(CFG, narrow_flight_share=1.0)
"""Stairs up as narrow flights only."""


@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_stairs_are_crisp_pyramids_with_treads_in_range(name):
    sign = 1.0 if name == "stairs_down" else -1.0
    centres = (np.arange(N) + 0.5) * RES  # cell centres: symmetric about the tile centre
    gx, gy = np.meshgrid(centres, centres)
    seen = set()
    for seed in range(8):
        terrain = tile_terrain(name, 1.0, seed, PYRAMIDS)
        g = terrain.height_at(gx, gy)
        assert np.array_equal(g, g.T) and np.array_equal(g, g[::-1, ::-1])  # a square pyramid
        edges, jumps = vertical_edges(terrain)  # every riser vertical in terrain.height_at
        np.testing.assert_allclose(np.abs(jumps), 0.22, atol=1e-6)
        up, down = edges[edges < SIDE / 2], edges[edges > SIDE / 2]
        assert len(up) == len(down)
        # toward the centre: to the platform
        assert np.all(np.sign(jumps[edges < SIDE / 2]) == sign)
        treads = np.concatenate([np.diff(up), np.diff(down)])
        np.testing.assert_allclose(treads, treads[0], atol=1e-9)  # one tread a tile
        assert 0.25 - 1e-9 <= treads[0] <= 0.40 + 1e-9
        assert treads[0] / RES == pytest.approx(round(treads[0] / RES), abs=1e-6)
        seen.add(round(treads[0], 2))
        # central platform exactly platform_size wide, at the top (or bottom) of len(up) steps
        assert down[0] - up[-1] == pytest.approx(CFG.platform_size, abs=1e-9)
        centre = terrain.height_at(SIDE / 2, SIDE / 2)
        assert centre == pytest.approx(sign * 0.22 * len(up), abs=1e-6)
        boxes = tile(name, 1.0, seed, PYRAMIDS).boxes
        assert len(boxes) == 1 + 4 * len(up)  # platform + a ring per level
        # outer ring at z = 0, at least OUTER_RING_MIN wide and no room for two more treads
        x, h = profile(terrain)
        assert np.all(h[(x < up[0]) | (x > down[-1])] == 0.0)
        assert OUTER_RING_MIN - 1e-9 <= up[0] < OUTER_RING_MIN + 2 * treads[0]
        np.testing.assert_allclose(SIDE - down[-1], up[0], atol=1e-9)
    assert len(seen) >= 2  # the tread is drawn per tile


CFG_ZERO_SHARE = dataclasses.replace(PYRAMIDS, short_flight_share=0.0, short_flight_steps=(1, 2))
"""Short flights configured but off: must change nothing."""


@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_short_flights_end_on_wide_landings_in_their_share(name):
    """short_flight_share 1: every stair tile has 3-5 risers (drawn per tile) and a flat
    landing at z = 0 from the outermost riser to the tile edge; the share splits tiles as set,
    and share 0 leaves the default tiles bit-identical (no extra draw)."""
    short = dataclasses.replace(PYRAMIDS, short_flight_share=1.0)
    counts = set()
    for seed in range(8):
        terrain = tile_terrain(name, 1.0, seed, short)
        edges, _ = vertical_edges(terrain)
        up = edges[edges < SIDE / 2]
        counts.add(len(up))
        assert 3 <= len(up) <= 5
        x, h = profile(terrain)
        assert np.all(h[x < up[0]] == 0.0)
        assert up[0] >= SIDE / 2 - CFG.platform_size / 2 - 5 * 0.40 - 1e-9  # >= 1.0 m landing
    assert len(counts) >= 2  # the count is drawn per tile
    half = dataclasses.replace(PYRAMIDS, short_flight_share=0.5)
    n_short = sum(len(tile(name, 1.0, seed, half).boxes) <= 1 + 4 * 5 for seed in range(40))
    assert 10 <= n_short <= 30
    for seed in range(4):
        a, b = tile(name, 0.5, seed, PYRAMIDS), tile(name, 0.5, seed, CFG_ZERO_SHARE)
        assert np.array_equal(a.heights, b.heights)
        assert np.array_equal(a.boxes.top, b.boxes.top)


def test_stairs_landings_grid_cuts_half_the_stair_flights():
    base = generate_terrain(grid_config("curriculum-stairs"), seed=3)
    landings = generate_terrain(grid_config("curriculum-stairs-landings"), seed=3)
    assert grid_config("curriculum-stairs-landings").short_flight_share == 0.5
    assert np.array_equal(base.tile_types, landings.tile_types)
    assert len(landings.terrain.boxes) < len(base.terrain.boxes)


def test_narrow_flights_climb_out_of_the_pit_between_walls():
    """Narrow flights: each side of the pit platform one straight flight of vertical risers,
    narrow_flight_width wide, between walls at z = 0; the share of such tiles is as set."""
    widths = set()
    for seed in range(6):
        terrain = tile_terrain("stairs_up", 1.0, seed, FLIGHTS)
        pyramid = tile_terrain("stairs_up", 1.0, seed, PYRAMIDS)
        # along a flight (through the centre) the same risers as the full pyramid
        e_flight, j_flight = vertical_edges(terrain, y=MID)
        e_pyr, j_pyr = vertical_edges(pyramid, y=MID)
        np.testing.assert_allclose(e_flight, e_pyr, atol=1e-9)
        np.testing.assert_allclose(j_flight, j_pyr, atol=1e-9)
        # across a flight, outside the platform: a trench, walls up to z = 0 either side
        x_cross = SIDE / 2 + CFG.platform_size / 2 + 0.3 + 0.013
        y = np.arange(0.0005, SIDE, 0.001)
        h = terrain.height_at(np.full_like(y, x_cross), y)
        inside = h < 0.0
        width = (inside.sum()) * 0.001
        assert 1.0 - 2e-3 <= width <= 2.0 + 2e-3
        widths.add(round(width, 2))
        assert np.all(h[~inside] == 0.0)
        rows = np.flatnonzero(inside)
        assert np.all(np.diff(rows) == 1)  # one trench, centred on the flight
        assert (y[rows[0]] + y[rows[-1]]) / 2 == pytest.approx(SIDE / 2, abs=1e-3)
        # the platform is the whole pit square
        c = SIDE / 2 + CFG.platform_size / 2 - 0.01
        assert terrain.height_at(c, c) == pyramid.height_at(c, c) < 0.0
    assert len(widths) >= 2  # the width is drawn per tile
    shares = [(tile("stairs_up", 1.0, seed).boxes.top == 0.0).sum() > 4 for seed in range(200)]
    assert abs(np.mean(shares) - CFG.narrow_flight_share) < 0.08


@pytest.mark.parametrize("name", [t for t in BOX_TERRAINS if t != "flat"])  # flat: no riser
def test_box_tiles_in_mujoco_equal_height_at_and_risers_are_vertical(name):
    """A MuJoCo model of the tile (height field + box geoms): vertical ray casts give
    terrain.height_at, and 0.5 mm either side of every riser they differ by all of it."""
    terrain = tile_terrain(name, 1.0, seed=3)
    edges, jumps = vertical_edges(terrain)
    assert len(edges) >= 4
    pts = np.random.default_rng(0).uniform(0.0, SIDE, (600, 2))
    x = np.concatenate([pts[:, 0], edges - 5e-4, edges + 5e-4])
    y = np.concatenate([pts[:, 1], np.full(2 * len(edges), MID)])
    ray = ray_heights(terrain, x, y)
    np.testing.assert_allclose(ray, terrain.height_at(x, y), atol=1e-4)
    k = len(edges)
    np.testing.assert_allclose(ray[-k:] - ray[-2 * k : -k], jumps, atol=1e-4)


def test_curbs_grow_with_difficulty_on_a_level_outer_ring_with_vertical_risers():
    difficulties = np.linspace(0.0, 1.0, 11)
    band = np.random.default_rng(1).uniform(0.0, 1.0, (2, 400))
    signs = set()
    for seed in range(6):
        base_edges, base_jumps = vertical_edges(tile_terrain("curbs", 1.0, seed))
        tallest = []
        for d in difficulties:
            terrain = tile_terrain("curbs", d, seed)
            edges, jumps = vertical_edges(terrain)  # every riser vertical in terrain.height_at
            if d == 0.0:
                assert len(edges) == 0 and np.all(profile(terrain)[1] == 0.0)
                tallest.append(0.0)
                continue
            # the same curbs at every difficulty (draws independent of it), heights in proportion
            np.testing.assert_allclose(edges, base_edges, atol=1e-9)
            np.testing.assert_allclose(jumps, d * base_jumps, atol=1e-6)
            tallest.append(np.abs(jumps).max())
            # the outer ring, OUTER_RING_MIN wide all round the tile, is at z = 0
            u, v = band[0] * SIDE, band[1] * OUTER_RING_MIN
            rx = np.concatenate([u, u, v, SIDE - v])
            ry = np.concatenate([v, SIDE - v, u, u])
            assert np.all(terrain.height_at(rx, ry) == 0.0), (seed, d)
        assert np.all(np.diff(tallest) > 0)
        # at difficulty 1 every curb is U(0.5, 1) of max_curb_height, up or down
        assert np.all(np.abs(base_jumps) >= 0.5 * CFG.max_curb_height - 1e-9)
        assert np.all(np.abs(base_jumps) <= CFG.max_curb_height + 1e-9)
        # square terraces: the profile mirrors about the centre
        up, down = base_edges[base_edges < SIDE / 2], base_edges[base_edges > SIDE / 2]
        np.testing.assert_allclose(up, SIDE - down[::-1], atol=1e-9)
        np.testing.assert_allclose(base_jumps[: len(up)], -base_jumps[len(up) :][::-1], atol=1e-9)
        signs |= set(np.sign(base_jumps[len(up) :]))  # walking out: a step up or down
        # platform_size central platform, terraces curb_tread deep, the outer ring at least
        # OUTER_RING_MIN wide and too narrow for another terrace
        assert down[0] - up[-1] == pytest.approx(CFG.platform_size, abs=1e-9)
        depths = np.diff(down)
        assert len(depths) >= 1
        assert np.all((depths >= 0.6 - 1e-9) & (depths <= 1.2 + 1e-9))
        assert OUTER_RING_MIN - 1e-9 <= SIDE - down[-1] < OUTER_RING_MIN + CFG.curb_tread[1]
    assert signs == {-1.0, 1.0}


@pytest.mark.parametrize(("name", "sign"), [("slope_up", -1.0), ("slope_down", 1.0)])
def test_slope_angle_is_measured_from_the_array(name, sign):
    for d in (0.2, 0.6, 1.0):
        h = tile(name, d).astype(float)
        gradient = np.diff(h[N // 2]) / RES
        angle = np.degrees(np.arctan(np.abs(gradient).max()))
        assert angle == pytest.approx(d * CFG.max_slope_deg, abs=1.0)
        # ramps are planar: one gradient magnitude wherever it slopes
        sloped = np.abs(gradient) > 1e-4
        np.testing.assert_allclose(np.abs(gradient[sloped]), np.tan(np.radians(25 * d)), rtol=2e-3)
        assert sign * h[N // 2, N // 2] > 0.5 * d
    assert np.all(tile("slope_up", 0.0) == 0.0)


def test_grass_amplitude_grows_with_difficulty_and_stays_shallow():
    difficulties = np.linspace(0.0, 1.0, 11)
    for seed in range(3):
        ptp = [np.ptp(tile("grass", d, seed)) for d in difficulties]
        assert ptp[0] == 0.0
        assert np.all(np.diff(ptp) >= 0) and ptp[-1] > ptp[1]
        h = tile("grass", 1.0, seed)
        # surface 6 cm peak-to-peak plus pits up to 5 cm deep
        assert 0.05 <= np.ptp(h) <= CFG.max_grass_roughness + CFG.max_grass_pit_depth + 1e-6
        assert h.max() <= CFG.max_grass_roughness
        assert abs(h.mean()) < 0.01
        # gentle: 95 % of the surface slopes less than 5 degrees
        slope = np.hypot(*np.gradient(h.astype(float), RES))
        assert np.degrees(np.arctan(np.percentile(slope, 95))) < 5.0
    assert not np.array_equal(tile("grass", 0.7, 0), tile("grass", 0.7, 1))


def test_rough_obstacles_grow_with_difficulty():
    difficulties = np.linspace(0.0, 1.0, 11)
    ptp = [np.ptp(tile("rough", d)) for d in difficulties]
    assert ptp[0] == 0.0
    assert np.all(np.diff(ptp) >= 0) and ptp[-1] > ptp[1]
    h = tile("rough", 1.0).astype(float)
    assert 0.2 <= np.ptp(h) <= 2 * CFG.max_obstacle_height + 0.02 + 1e-6
    assert np.abs(h).max() <= CFG.max_obstacle_height + 0.02
    # crisp block edges: jumps of several cm between neighbouring samples
    assert np.abs(np.diff(h, axis=1)).max() > 0.1
    # flat spawn pad of platform_size around the centre
    half = round(CFG.platform_size / 2 / RES)
    assert np.all(h[N // 2 - half + 1 : N // 2 + half, N // 2 - half + 1 : N // 2 + half] == 0)


@pytest.mark.parametrize("name", TERRAIN_TYPES)
def test_generators_return_float32_tiles_and_check_difficulty(name):
    t = tile(name, 0.5)
    if name in BOX_TERRAINS:
        assert isinstance(t, BoxTile)
        h, b = t.heights, t.boxes
        assert h.shape == (N, N) and h.dtype == np.float32
        # the height field: 0 on the first row and column, below every box top elsewhere
        assert np.all(h[0] == 0.0) and np.all(h[:, 0] == 0.0)
        assert h[1:, 1:].max() < b.top.min()
        # the boxes cover the tile once: inside it, every cell centre under a box, the areas
        # summing to the tile's; each reaches below the lowest top (none floats)
        assert b.lo.min() >= 0.0 and b.hi.max() <= SIDE + 1e-9
        centres = (np.arange(N) + 0.5) * RES
        assert np.all(np.isfinite(b.top_at(*np.meshgrid(centres, centres))))
        assert np.prod(b.hi - b.lo, axis=1).sum() == pytest.approx(SIDE * SIDE)
        assert np.all(b.bottom < b.top.min())
    else:
        assert isinstance(t, np.ndarray)
        assert t.shape == (N, N) and t.dtype == np.float32
    for bad in (-0.01, 1.01, float("nan")):
        with pytest.raises(ValueError, match="difficulty"):
            tile(name, bad)


def test_heightmap_height_at_is_mujocos_triangulated_surface():
    # one cell, only the far corner raised: the triangles (00, 10, 11) and (00, 01, 11) give
    # min(tx, ty) (bilinear interpolation would give tx * ty)
    unit = HeightMap(np.array([[0.0, 0.0], [0.0, 1.0]], np.float32), 1.0)
    tx, ty = np.array([0.5, 0.25, 0.75, 0.9]), np.array([0.5, 0.75, 0.25, 0.1])
    np.testing.assert_allclose(unit.height_at(tx, ty), np.minimum(tx, ty), atol=1e-6)
    # a random map: the height query equals vertical ray casts on MuJoCo's height field
    rng = np.random.default_rng(0)
    hm = HeightMap(rng.uniform(-0.2, 0.2, (7, 9)).astype(np.float32), 0.5, (-1.0, 2.0))
    x_min, x_max, y_min, y_max = hm.extent
    x, y = rng.uniform(x_min, x_max, 300), rng.uniform(y_min, y_max, 300)
    np.testing.assert_allclose(ray_heights(Terrain(hm), x, y), hm.height_at(x, y), atol=1e-5)


# --------------------------------------------------------------------------------------------
# Contact profiles, names and validation
# --------------------------------------------------------------------------------------------
def test_contact_profiles():
    assert set(CONTACT_PROFILES) == set(TERRAIN_TYPES)
    hard, grass = CONTACT_PROFILES["stairs_up"], CONTACT_PROFILES["grass"]
    assert (hard.friction, hard.solref, hard.rolling_resistance) == ((0.6, 1.0), (0.02, 1.0), 0.015)
    assert CONTACT_PROFILES["curbs"] == hard
    assert grass.solref[0] > hard.solref[0]  # softer
    assert grass.friction[0] < hard.friction[0] and grass.friction[1] > hard.friction[1]
    assert grass.rolling_resistance >= 4 * hard.rolling_resistance
    assert grass.rolling_friction() == pytest.approx(0.08 * WHEEL_RADIUS)


def test_terrain_type_index():
    assert [terrain_type_index(n) for n in TERRAIN_TYPES] == list(range(8))
    assert set(BOX_TERRAINS) == {"flat", "stairs_up", "stairs_down", "curbs"} <= set(TERRAIN_TYPES)
    with pytest.raises(ValueError, match="stairs_down") as err:
        terrain_type_index("lava")
    assert "lava" in str(err.value) and all(n in str(err.value) for n in TERRAIN_TYPES)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"num_levels": 0}, "num_levels"),
        ({"num_cols": 0}, "num_cols"),
        ({"resolution": 0.0}, "resolution"),
        ({"tile_size": 8.01}, "tile_size"),
        ({"border": -1.0}, "border"),
        ({"proportions": {"flat": 1.0, "ice": 0.5}}, "proportions"),
        ({"proportions": {"flat": -0.1, "grass": 1.0}}, "proportions"),
        ({"proportions": {"flat": 0.0}}, "proportions"),
        ({"stair_tread": (0.26, 0.29)}, "stair_tread"),
        ({"stair_tread": (0.35, 0.25)}, "stair_tread"),
        ({"max_slope_deg": 90.0}, "max_slope_deg"),
        ({"max_stair_height": -0.1}, "max_stair_height"),
        ({"min_stair_height": -0.01}, "min_stair_height"),
        ({"min_stair_height": 0.25}, "min_stair_height"),
        ({"max_curb_height": -0.1}, "max_curb_height"),
        ({"curb_tread": (0.61, 0.64)}, "curb_tread"),
        ({"curb_tread": (1.2, 0.6)}, "curb_tread"),
        ({"platform_size": 8.0}, "platform_size"),
        ({"short_flight_share": 1.5}, "short_flight_share"),
        ({"short_flight_steps": (4, 3)}, "short_flight_steps"),
        ({"short_flight_steps": (0, 3)}, "short_flight_steps"),
    ],
)
def test_config_validation_names_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CFG, **changes)


def test_unknown_proportion_type_lists_valid_types():
    with pytest.raises(ValueError) as err:
        TerrainConfig(proportions={"ice": 1.0})
    assert all(n in str(err.value) for n in TERRAIN_TYPES)


def test_small_grid_and_bad_seed():
    cfg = TerrainConfig(num_levels=1, num_cols=1, tile_size=4.0, border=1.0, platform_size=1.0)
    g = generate_terrain(cfg, seed=3)
    assert g.heightmap.shape == (121, 121)
    assert g.tile_types.shape == (1, 1) and g.tile_difficulty.tolist() == [0.0]
    with pytest.raises(ValueError, match="seed"):
        generate_terrain(cfg, seed=-1)
