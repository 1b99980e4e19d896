"""The terrain grid: tiles of increasing difficulty along x and terrain types along y
(:class:`TerrainGrid`), generated from a :class:`~atros_wbc.sim.terrain_tiles.TerrainConfig`
and a seed (:func:`generate_terrain`), the columns' types (:func:`column_types`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atros_wbc.sim.boxes import Boxes
from atros_wbc.sim.heightmap import HeightMap, Terrain
from atros_wbc.sim.terrain_tiles import SUB_TERRAINS, BoxTile, TerrainConfig
from atros_wbc.sim.terrain_types import CONTACT_PROFILES, TERRAIN_TYPES, ContactProfile


# ---------------------------------------------------------------------------------------------
# The terrain grid
# ---------------------------------------------------------------------------------------------
def column_types(proportions: dict[str, float], num_cols: int) -> np.ndarray:
    """``(num_cols,)`` terrain type indices of the columns, in contiguous bands in
    :data:`TERRAIN_TYPES` order.

    Column counts are the proportions times ``num_cols`` rounded by largest remainder; when
    ``num_cols`` is at least the number of types with a positive proportion, each of them gets
    at least one column (taken from the type with the most columns). For the default
    proportions and 20 columns this equals legged_gym's cumulative-band assignment.
    """
    share = np.array([float(proportions.get(name, 0.0)) for name in TERRAIN_TYPES])
    share = share / share.sum()
    quota = share * num_cols
    counts = np.floor(quota).astype(int)
    order = np.argsort(-(quota - counts), kind="stable")
    counts[order[: num_cols - counts.sum()]] += 1
    positive = share > 0
    if num_cols >= positive.sum():
        for k in np.flatnonzero(positive & (counts == 0)):
            counts[np.argmax(counts)] -= 1
            counts[k] += 1
    return np.repeat(np.arange(len(TERRAIN_TYPES)), counts)


@dataclass(frozen=True, eq=False)
class TerrainGrid:
    """A generated training terrain: tiles of increasing difficulty along x, types along y.

    Tile ``(level i, column j)`` covers world ``x in [border + i * tile_size, border + (i + 1) *
    tile_size)`` and ``y in [border + j * tile_size, border + (j + 1) * tile_size)`` [m]; the
    height map starts at world (0, 0), the outer corner of the flat border.
    """

    terrain: Terrain
    """The whole grid including the border: height map and box geometry."""
    config: TerrainConfig
    tile_types: np.ndarray
    """``(num_levels, num_cols)`` int indices into TERRAIN_TYPES."""
    tile_difficulty: np.ndarray
    """``(num_levels,)`` difficulty in [0, 1] of each row."""
    tile_origins: np.ndarray
    """``(num_levels, num_cols, 3)`` world spawn point of each tile [m]: the tile centre, z on
    the ground there."""

    @property
    def heightmap(self) -> HeightMap:
        """The height-field part of :attr:`terrain`."""
        return self.terrain.heightmap

    @property
    def num_levels(self) -> int:
        return self.tile_types.shape[0]

    @property
    def num_cols(self) -> int:
        return self.tile_types.shape[1]

    def tile_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(level, col)`` int arrays of the tiles holding world points ``x, y`` [m] (equal
        shapes); both are -1 for points outside the tiles (on the border or off the map)."""
        cfg = self.config
        level = np.floor((np.asarray(x, float) - cfg.border) / cfg.tile_size).astype(np.intp)
        col = np.floor((np.asarray(y, float) - cfg.border) / cfg.tile_size).astype(np.intp)
        inside = (level >= 0) & (level < self.num_levels) & (col >= 0) & (col < self.num_cols)
        return np.where(inside, level, -1), np.where(inside, col, -1)

    def type_name(self, level: int, col: int) -> str:
        """Terrain type name of tile ``(level, col)`` (``IndexError`` outside the grid)."""
        if not (0 <= level < self.num_levels and 0 <= col < self.num_cols):
            raise IndexError(
                f"tile ({level}, {col}) outside the {self.num_levels} x {self.num_cols} grid"
            )
        return TERRAIN_TYPES[int(self.tile_types[level, col])]

    def contact_profile(self, level: int, col: int) -> ContactProfile:
        """Ground contact parameters of tile ``(level, col)``."""
        return CONTACT_PROFILES[self.type_name(level, col)]


DEFAULT_CONFIG = TerrainConfig()
"""``generate_terrain``'s default: ``TerrainConfig``'s defaults, the ``curriculum`` grid."""


def generate_terrain(config: TerrainConfig = DEFAULT_CONFIG, seed: int = 0) -> TerrainGrid:
    """Generate the terrain grid of ``config``; the same ``seed`` (>= 0) gives bit-identical
    heights and boxes. Each tile draws from its own generator seeded by ``(seed, level, col)``.
    Box tiles' boxes carry the tile's index ``level * num_cols + col`` as their group."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    n, nb = config.tile_samples, config.border_samples
    levels, cols = config.num_levels, config.num_cols
    heights = np.zeros((2 * nb + cols * n + 1, 2 * nb + levels * n + 1), np.float32)
    types = np.tile(column_types(config.proportions, cols), (levels, 1))
    difficulty = config.difficulties
    boxes = []
    for i in range(levels):
        for j in range(cols):
            rng = np.random.default_rng([int(seed), i, j])
            generator = SUB_TERRAINS[TERRAIN_TYPES[types[i, j]]]
            tile = generator(float(difficulty[i]), rng, n, config.resolution, config)
            if isinstance(tile, BoxTile):
                x0 = config.border + i * config.tile_size
                y0 = config.border + j * config.tile_size
                boxes.append(tile.boxes.shifted(x0, y0, group=i * cols + j))
                tile = tile.heights
            heights[nb + j * n : nb + (j + 1) * n, nb + i * n : nb + (i + 1) * n] = tile
    terrain = Terrain(HeightMap(heights, config.resolution, (0.0, 0.0)), Boxes.concat(boxes))
    cx = config.border + (np.arange(levels) + 0.5) * config.tile_size
    cy = config.border + (np.arange(cols) + 0.5) * config.tile_size
    x, y = np.meshgrid(cx, cy, indexing="ij")
    origins = np.stack([x, y, terrain.height_at(x, y)], axis=-1)
    return TerrainGrid(terrain, config, types, difficulty, origins)
