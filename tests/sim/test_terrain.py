"""Terrain grid and sub-terrain generators: layout, determinism, measured geometry, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from atros_wbc.robot.constants import WHEEL_RADIUS
from atros_wbc.sim.terrain import (
    CONTACT_PROFILES,
    STAIRS_CURRICULUM,
    STAIRS_TRACKING_CURRICULUM,
    SUB_TERRAINS,
    TERRAIN_TYPES,
    TerrainConfig,
    column_types,
    generate_terrain,
    terrain_type_index,
)

CFG = TerrainConfig()
N = CFG.tile_samples
RES = CFG.resolution


@pytest.fixture(scope="module")
def grid():
    return generate_terrain(CFG, seed=0)


def tile(name: str, difficulty: float, seed: int = 7) -> np.ndarray:
    return SUB_TERRAINS[name](difficulty, np.random.default_rng(seed), N, RES, CFG)


def risers(profile: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Indices i (jump between samples i and i + 1) and heights of the jumps of a 1-D profile."""
    jumps = np.diff(profile.astype(float))
    idx = np.flatnonzero(np.abs(jumps) > tol)
    return idx, jumps[idx]


# --------------------------------------------------------------------------------------------
# Grid layout
# --------------------------------------------------------------------------------------------
def test_default_grid_has_levels_as_rows_and_every_type(grid):
    assert grid.tile_types.shape == (10, 20)
    assert grid.tile_types.size >= 200
    assert set(grid.tile_types.ravel()) == set(range(len(TERRAIN_TYPES)))
    # every row holds the same column types; rows differ only by difficulty
    assert np.all(grid.tile_types == grid.tile_types[0])
    np.testing.assert_allclose(grid.tile_difficulty, np.arange(10) / 9)
    # columns by proportion: 2 flat, 4 grass, 3 + 3 stairs, 2 + 2 slopes, 4 rough
    counts = np.bincount(grid.tile_types[0], minlength=len(TERRAIN_TYPES))
    assert list(counts) == [2, 4, 3, 3, 2, 2, 4]
    # whole map: border + 10 x 20 tiles of 8 m at 5 cm
    assert grid.heightmap.shape == (2 * 120 + 20 * 160 + 1, 2 * 120 + 10 * 160 + 1)
    assert grid.heightmap.extent == pytest.approx((0.0, 92.0, 0.0, 172.0))
    assert grid.heightmap.heights.dtype == np.float32


def test_border_is_flat_and_tile_edges_meet(grid):
    h = grid.heightmap.heights
    nb = CFG.border_samples
    assert np.all(h[:nb] == 0) and np.all(h[-nb:] == 0)
    assert np.all(h[:, :nb] == 0) and np.all(h[:, -nb:] == 0)
    for i in range(grid.num_levels):
        for j in range(grid.num_cols):
            t = h[nb + j * N : nb + (j + 1) * N, nb + i * N : nb + (i + 1) * N]
            ring = np.concatenate([t[0], t[-1], t[:, 0], t[:, -1]])
            name = grid.type_name(i, j)
            if name in ("flat", "stairs_up", "stairs_down", "slope_up", "slope_down"):
                assert np.all(ring == 0.0), (i, j, name)
            elif name == "grass":
                assert np.abs(ring).max() <= CFG.max_grass_roughness + CFG.max_grass_pit_depth
            else:
                assert np.abs(ring).max() <= CFG.max_obstacle_height + 0.02


def test_same_seed_is_bit_identical_other_seed_differs(grid):
    again = generate_terrain(CFG, seed=0)
    assert again.heightmap.heights.tobytes() == grid.heightmap.heights.tobytes()
    other = generate_terrain(CFG, seed=1)
    assert not np.array_equal(other.heightmap.heights, grid.heightmap.heights)
    # only the random types change: stairs with other treads, grass, rough
    assert np.array_equal(other.tile_types, grid.tile_types)


def test_tile_origins_are_tile_centres_on_the_ground(grid):
    o = grid.tile_origins
    assert o.shape == (10, 20, 3)
    np.testing.assert_allclose(o[:, 0, 0], 6.0 + 8.0 * (np.arange(10) + 0.5))
    np.testing.assert_allclose(o[0, :, 1], 6.0 + 8.0 * (np.arange(20) + 0.5))
    np.testing.assert_allclose(o[..., 2], grid.heightmap.height_at(o[..., 0], o[..., 1]))
    level, col = grid.tile_of(o[..., 0], o[..., 1])
    np.testing.assert_array_equal(level, np.arange(10)[:, None] + 0 * col)
    np.testing.assert_array_equal(col, np.arange(20)[None, :] + 0 * level)
    # centre heights: raised platform on stairs_down, pit on slope_up, level on flat
    j_down = list(grid.tile_types[0]).index(terrain_type_index("stairs_down"))
    j_slope_up = list(grid.tile_types[0]).index(terrain_type_index("slope_up"))
    j_flat = list(grid.tile_types[0]).index(terrain_type_index("flat"))
    assert o[9, j_down, 2] >= 7 * 0.22 - 1e-5  # >= 7 steps of 22 cm (tread <= 35 cm)
    run = 8.0 / 2 - RES - 2.5 / 2 - 0.25  # centre to the nearer edge ring, less the platform
    assert o[9, j_slope_up, 2] == pytest.approx(-np.tan(np.radians(25.0)) * run, abs=1e-5)
    assert o[9, j_flat, 2] == 0.0
    assert np.all(o[0, :, 2] == 0.0)  # difficulty 0 is level everywhere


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


@pytest.mark.parametrize(
    ("proportions", "columns"),
    [
        (STAIRS_CURRICULUM, (2, 2, 9, 5, 1, 1, 0)),
        (STAIRS_TRACKING_CURRICULUM, (4, 3, 7, 4, 1, 1, 0)),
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
    risers = cfg.difficulties * cfg.max_stair_height
    assert risers.max() >= 0.18 and risers.min() == 0.0
    assert np.any(np.abs(risers - 0.13) < 0.015)


# --------------------------------------------------------------------------------------------
# Sub-terrains: measured geometry
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_stair_height_grows_strictly_with_difficulty(name):
    difficulties = np.linspace(0.1, 1.0, 10)
    steps = [np.abs(np.diff(tile(name, d), axis=1)).max() for d in difficulties]
    assert np.all(np.diff(steps) > 0)
    np.testing.assert_allclose(steps, difficulties * CFG.max_stair_height, atol=1e-6)
    assert steps[-1] >= 0.20
    assert np.all(tile(name, 0.0) == 0.0)


@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_stairs_are_crisp_pyramids_with_treads_in_range(name):
    sign = 1.0 if name == "stairs_down" else -1.0
    seen = set()
    for seed in range(8):
        h = tile(name, 1.0, seed)
        assert np.allclose(h, h.T)  # a pyramid, square-symmetric about the centre
        idx, jumps = risers(h[N // 2])
        # every riser is one jump of exactly the step height between neighbouring samples
        np.testing.assert_allclose(np.abs(jumps), 0.22, atol=1e-6)
        up = idx[idx < N // 2]
        down = idx[idx >= N // 2]
        assert np.all(np.sign(jumps[idx < N // 2]) == sign)  # toward the centre: to the platform
        treads = np.concatenate([np.diff(up), np.diff(down)]) * RES
        assert len(set(np.round(treads, 6))) == 1
        assert 0.25 - 1e-9 <= treads[0] <= 0.35 + 1e-9
        seen.add(round(treads[0], 2))
        # central platform about platform_size wide, at the top (or bottom) of len(up) steps
        assert (down[0] - up[-1]) * RES == pytest.approx(CFG.platform_size, abs=RES)
        assert h[N // 2, N // 2] == pytest.approx(sign * 0.22 * len(up), abs=1e-5)
        # outer ring at z = 0 at least one tread wide
        assert up[0] * RES >= treads[0] - RES
    assert len(seen) >= 2  # the tread is drawn per tile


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
    h = tile(name, 0.5)
    assert h.shape == (N, N) and h.dtype == np.float32
    for bad in (-0.01, 1.01, float("nan")):
        with pytest.raises(ValueError, match="difficulty"):
            tile(name, bad)


# --------------------------------------------------------------------------------------------
# Contact profiles, names and validation
# --------------------------------------------------------------------------------------------
def test_contact_profiles():
    assert set(CONTACT_PROFILES) == set(TERRAIN_TYPES)
    hard, grass = CONTACT_PROFILES["stairs_up"], CONTACT_PROFILES["grass"]
    assert (hard.friction, hard.solref, hard.rolling_resistance) == ((0.6, 1.0), (0.02, 1.0), 0.015)
    assert grass.solref[0] > hard.solref[0]  # softer
    assert grass.friction[0] < hard.friction[0] and grass.friction[1] > hard.friction[1]
    assert grass.rolling_resistance >= 4 * hard.rolling_resistance
    assert grass.rolling_friction() == pytest.approx(0.08 * WHEEL_RADIUS)


def test_terrain_type_index():
    assert [terrain_type_index(n) for n in TERRAIN_TYPES] == list(range(7))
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
        ({"platform_size": 8.0}, "platform_size"),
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
