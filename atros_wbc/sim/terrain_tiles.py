"""Terrain configuration and tile generators: :class:`TerrainConfig` (layout and difficulty
scaling of the training grid), the named grids (:data:`TERRAIN_MIXES`, :func:`grid_config`),
and the sub-terrain generators (:data:`SUB_TERRAINS`: one tile of a type at a difficulty, a
height array or a :class:`BoxTile`) with the value noise of the grass and rough tiles. The grid
that places the tiles is :mod:`atros_wbc.sim.terrain_grid`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from atros_wbc.sim.boxes import Boxes, terraces
from atros_wbc.sim.terrain_types import TERRAIN_TYPES


# ---------------------------------------------------------------------------------------------
# Configuration of the terrain grid
# ---------------------------------------------------------------------------------------------
def _default_proportions() -> dict[str, float]:
    return {
        "flat": 0.1,
        "grass": 0.2,
        "stairs_up": 0.15,
        "stairs_down": 0.15,
        "slope_up": 0.1,
        "slope_down": 0.1,
        "rough": 0.2,
    }


STAIRS_CURRICULUM: dict[str, float] = {
    "flat": 0.1,
    "grass": 0.05,
    "stairs_up": 0.4,
    "stairs_down": 0.25,
    "curbs": 0.1,
    "slope_up": 0.05,
    "slope_down": 0.05,
}
"""Proportions of the stair-focused grid (``terrain="curriculum-stairs"``): most columns climb or
descend box stairs or cross curbs, a few keep the flat, grass and slope skills; no rough
tiles."""

STAIRS_TRACKING_CURRICULUM: dict[str, float] = {
    "flat": 0.2,
    "grass": 0.15,
    "stairs_up": 0.35,
    "stairs_down": 0.2,
    "slope_up": 0.05,
    "slope_down": 0.05,
}
"""Proportions of the stair stage's fine-tuning grid (``terrain="curriculum-stairs-flat"``):
twice the flat columns and half again the grass of ``STAIRS_CURRICULUM``, so that a policy that
climbs also tracks the commanded speed on open ground; still 55 % stairs."""

TERRAIN_MIXES: dict[str, dict[str, float]] = {
    "curriculum": _default_proportions(),
    "curriculum-all": dict.fromkeys(TERRAIN_TYPES, 1.0),
    "curriculum-stairs": STAIRS_CURRICULUM,
    "curriculum-stairs-flat": STAIRS_TRACKING_CURRICULUM,
    "curriculum-stairs-landings": STAIRS_CURRICULUM,
}
"""Named multi-type grids: name -> proportions (``curriculum``: TerrainConfig's default)."""

TERRAIN_OPTIONS: dict[str, dict[str, float]] = {
    "curriculum-stairs-landings": {"short_flight_share": 0.5},
}
"""TerrainConfig fields other than the proportions, per named grid: ``curriculum-stairs-landings``
is ``curriculum-stairs`` with half the stair tiles cut to short flights of 3-5 risers between
wide landings (the top riser of a flight met with the leading pair already on flat ground)."""


def grid_config(name: str) -> TerrainConfig:
    """The TerrainConfig of the training grid ``name``: a named mix (TERRAIN_MIXES, with its
    TERRAIN_OPTIONS) or a single terrain type on every tile."""
    mix = TERRAIN_MIXES.get(name, {name: 1.0})
    return TerrainConfig(proportions=mix, **TERRAIN_OPTIONS.get(name, {}))


def _samples(value: float, resolution: float, name: str) -> int:
    """``value / resolution`` as an integer, or ``ValueError`` naming ``name`` if it is none."""
    k = round(value / resolution)
    if abs(value / resolution - k) > 1e-6:
        raise ValueError(
            f"TerrainConfig.{name} ({value} m) must be a multiple of resolution ({resolution} m)"
        )
    return k


def _tread_samples(
    tread: tuple[float, float], resolution: float, name: str = "stair_tread"
) -> tuple[int, int]:
    """The smallest and largest tread [samples] whose length lies inside ``tread`` [m]."""
    lo = max(int(np.ceil(tread[0] / resolution - 1e-6)), 1)
    hi = int(np.floor(tread[1] / resolution + 1e-6))
    if lo > hi:
        raise ValueError(
            f"TerrainConfig.{name} {tread} m holds no multiple of the resolution {resolution} m"
        )
    return lo, hi


@dataclass(frozen=True)
class TerrainConfig:
    """Layout and difficulty scaling of the training terrain grid (lengths in m, angles in deg).

    Rows are difficulty levels (row ``i`` has difficulty ``i / (num_levels - 1)``, a single row
    has difficulty 0), columns are terrain types assigned by ``proportions``. Every ``max_*`` is
    reached at difficulty 1 and scaled linearly by the difficulty.
    """

    num_levels: int = 10
    """Rows of tiles (difficulty levels), along world x."""
    num_cols: int = 20
    """Columns of tiles (terrain types), along world y."""
    tile_size: float = 8.0
    """Side of one square tile [m]; a multiple of ``resolution``."""
    resolution: float = 0.05
    """Height-map sample spacing [m]."""
    border: float = 6.0
    """Width of the flat (z = 0) border around the whole grid [m]; a multiple of resolution."""
    proportions: dict[str, float] = field(default_factory=_default_proportions)
    """Share of the columns per terrain type (keys from TERRAIN_TYPES, missing = 0)."""
    min_stair_height: float = 0.02
    """Stair riser height at difficulty 0 [m]."""
    max_stair_height: float = 0.22
    """Stair riser height at difficulty 1 [m]; linear in the difficulty in between."""
    stair_tread: tuple[float, float] = (0.25, 0.40)
    """Range of the stair tread depth [m], drawn per tile on the grid's multiples."""
    max_curb_height: float = 0.18
    """Largest curb height at difficulty 1 [m]; each curb is U(0.5, 1) of the tile's height."""
    curb_tread: tuple[float, float] = (0.6, 1.2)
    """Range of the terrace depth between two curbs [m], per terrace on the grid's multiples."""
    narrow_flight_share: float = 0.25
    """Share of the ``stairs_up`` tiles (drawn per tile) whose four flights are narrow: cut
    between walls at z = 0, so the pit is a cross of straight flights."""
    narrow_flight_width: tuple[float, float] = (1.0, 2.0)
    """Range of the width of a narrow flight [m], drawn per tile (its half on the grid's
    multiples) and at most the platform's side."""
    max_slope_deg: float = 25.0
    """Pyramid slope angle at difficulty 1 [deg]."""
    max_grass_roughness: float = 0.06
    """Peak-to-peak height of the grass surface (without pits) at difficulty 1 [m]."""
    max_grass_pit_depth: float = 0.05
    """Depth of the deepest grass pits at difficulty 1 [m]."""
    max_obstacle_height: float = 0.15
    """Rough terrain block heights are uniform in +-(difficulty * this) [m]."""
    platform_size: float = 2.5
    """Side of the flat central platform of stairs, slopes and rough tiles [m]."""
    short_flight_share: float = 0.0
    """Share of the stair tiles (``stairs_up`` and ``stairs_down``, drawn per tile) whose
    flight is cut to ``short_flight_steps`` risers, so that a wide flat landing (the outer
    ring, z = 0) follows the top riser of a climb out of the pit, as on a building's stairs; 0
    draws nothing and leaves every tile as it was."""
    short_flight_steps: tuple[int, int] = (3, 5)
    """Range (inclusive) of the risers of a short flight, drawn per tile; at most what fits."""

    def __post_init__(self) -> None:
        for name in ("num_levels", "num_cols"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"TerrainConfig.{name} must be an integer >= 1, got {value!r}")
        # num_levels, num_cols >= 1 also make num_levels * num_cols >= 1
        if not self.resolution > 0.0:
            raise ValueError(f"TerrainConfig.resolution must be positive, got {self.resolution}")
        if not self.tile_size > 0.0:
            raise ValueError(f"TerrainConfig.tile_size must be positive, got {self.tile_size}")
        if _samples(self.tile_size, self.resolution, "tile_size") < 4:
            raise ValueError("TerrainConfig.tile_size must span at least 4 samples")
        if not self.border >= 0.0:
            raise ValueError(f"TerrainConfig.border must be >= 0, got {self.border}")
        _samples(self.border, self.resolution, "border")

        unknown = [k for k in self.proportions if k not in TERRAIN_TYPES]
        if unknown:
            raise ValueError(
                f"TerrainConfig.proportions has unknown terrain types {unknown}; "
                f"valid types: {', '.join(TERRAIN_TYPES)}"
            )
        values = np.array([float(v) for v in self.proportions.values()])
        if not (np.all(np.isfinite(values)) and np.all(values >= 0.0)):
            raise ValueError(
                f"TerrainConfig.proportions must be finite and >= 0, got {self.proportions}"
            )
        if not values.sum() > 0.0:
            raise ValueError("TerrainConfig.proportions must sum to more than 0")
        object.__setattr__(self, "proportions", {k: float(v) for k, v in self.proportions.items()})

        for name in (
            "min_stair_height",
            "max_stair_height",
            "max_curb_height",
            "max_grass_roughness",
            "max_grass_pit_depth",
            "max_obstacle_height",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"TerrainConfig.{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.max_slope_deg < 90.0:
            raise ValueError(
                f"TerrainConfig.max_slope_deg must be in [0, 90), got {self.max_slope_deg}"
            )
        if len(self.stair_tread) != 2 or not 0.0 < self.stair_tread[0] <= self.stair_tread[1]:
            raise ValueError(
                f"TerrainConfig.stair_tread must be a range 0 < low <= high, got {self.stair_tread}"
            )
        _tread_samples(self.stair_tread, self.resolution)
        if self.min_stair_height > self.max_stair_height:
            raise ValueError(
                f"TerrainConfig.min_stair_height ({self.min_stair_height}) must not exceed "
                f"max_stair_height ({self.max_stair_height})"
            )
        if len(self.curb_tread) != 2 or not 0.0 < self.curb_tread[0] <= self.curb_tread[1]:
            raise ValueError(
                f"TerrainConfig.curb_tread must be a range 0 < low <= high, got {self.curb_tread}"
            )
        _tread_samples(self.curb_tread, self.resolution, "curb_tread")
        if not 0.0 <= self.narrow_flight_share <= 1.0:
            raise ValueError(
                "TerrainConfig.narrow_flight_share must be in [0, 1], got "
                f"{self.narrow_flight_share}"
            )
        width = self.narrow_flight_width
        if len(width) != 2 or not 0.0 < width[0] <= width[1]:
            raise ValueError(
                f"TerrainConfig.narrow_flight_width must be a range 0 < low <= high, got {width}"
            )
        _tread_samples((width[0] / 2, width[1] / 2), self.resolution, "narrow_flight_width")
        if not 0.0 <= self.short_flight_share <= 1.0:
            raise ValueError(
                f"TerrainConfig.short_flight_share must be in [0, 1], got {self.short_flight_share}"
            )
        lo, hi = self.short_flight_steps
        if not (isinstance(lo, (int, np.integer)) and isinstance(hi, (int, np.integer))) or not (
            1 <= lo <= hi
        ):
            raise ValueError(
                "TerrainConfig.short_flight_steps must be an integer range 1 <= low <= high, got "
                f"{self.short_flight_steps}"
            )
        if not 0.0 <= self.platform_size < self.tile_size:
            raise ValueError(
                f"TerrainConfig.platform_size must be in [0, tile_size), got {self.platform_size}"
            )

    @property
    def tile_samples(self) -> int:
        """Samples per tile side, ``n = round(tile_size / resolution)``."""
        return round(self.tile_size / self.resolution)

    @property
    def border_samples(self) -> int:
        """Samples across the border, ``round(border / resolution)``."""
        return round(self.border / self.resolution)

    @property
    def difficulties(self) -> np.ndarray:
        """``(num_levels,)`` difficulty of each row, linear from 0 to 1."""
        return np.linspace(0.0, 1.0, self.num_levels)


# ---------------------------------------------------------------------------------------------
# Sub-terrain generators: (difficulty, rng, n, resolution, config) -> (n, n) float32 heights [m],
# or for the box types (BOX_TERRAINS) a BoxTile: boxes plus the height field under them.
#
# A tile array is indexed ``[iy, ix]`` like HeightMap.heights; sample (iy, ix) lies at tile-local
# (ix * resolution, iy * resolution) [m], the tile centre at (n / 2, n / 2) samples. Every tile
# has its outer edge at (or, for grass and rough, around) z = 0, the level of the border, so
# neighbouring tiles meet without cliffs: stairs_down/slope_down rise to a raised centre,
# stairs_up/slope_up sink to a central pit, both from an outer ring at z = 0.
# ---------------------------------------------------------------------------------------------
SubTerrain = Callable[
    [float, np.random.Generator, int, float, TerrainConfig], "np.ndarray | BoxTile"
]

EDGE_RING = 0.25
"""Width of the flat z = 0 ring kept at the outer edge of slope tiles [m]."""
GRASS_OCTAVES = (1.6, 0.8, 0.4, 0.2)
"""Lattice spacings of the value-noise octaves of the grass roughness [m]."""
ROUGH_OCTAVES = (0.4, 0.2, 0.1)
"""Lattice spacings of the value-noise octaves of the small roughness of rough tiles [m]."""
GRASS_PERSISTENCE = 0.5
"""Amplitude ratio of consecutive grass octaves (fractal, 1/f-like spectrum)."""
GRASS_UNDULATION_SHARE = 0.3
"""Share of the grass height budget given to the long-wavelength undulation."""
GRASS_UNDULATION_WAVELENGTH = (6.0, 16.0)
"""Wavelength range of the two plane waves of the grass undulation [m]."""
GRASS_PIT_DENSITY = 0.1
"""Mean number of grass pits per square metre (Poisson)."""
GRASS_PIT_DIAMETER = (0.3, 0.8)
"""Diameter range of the grass pits [m]."""
OBSTACLE_DENSITY = 0.6
"""Rectangular blocks per square metre of rough tile."""
OBSTACLE_SIDE = (0.4, 1.0)
"""Side length range of the rough-terrain blocks [m]."""
ROUGH_NOISE = 0.02
"""Peak-to-peak height of the small roughness under the rough-terrain blocks at difficulty 1 [m]."""


def _check_difficulty(difficulty: float) -> None:
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")


def _chebyshev(n: int) -> np.ndarray:
    """``(n, n)`` max-norm distance [samples] of each sample from the tile centre (n/2, n/2)."""
    k = np.abs(np.arange(n) - n / 2)
    return np.maximum(k[:, None], k[None, :])


def _unit_peak_to_peak(a: np.ndarray) -> np.ndarray:
    """``a`` with zero mean and peak-to-peak 1 (zeros if ``a`` is constant)."""
    a = a - a.mean()
    span = np.ptp(a)
    return a / span if span > 0 else np.zeros_like(a)


def value_noise(rng: np.random.Generator, n: int, cell: float) -> np.ndarray:
    """``(n, n)`` smooth value noise in [-1, 1]: uniform random values on a square lattice of
    spacing ``cell`` [samples] (randomly shifted), interpolated with smoothstep weights."""
    cell = max(float(cell), 1.0)
    m = int(np.ceil(n / cell)) + 3
    lattice = rng.uniform(-1.0, 1.0, (m, m))
    shift = rng.uniform(0.0, 1.0, 2)

    def axis(offset: float) -> tuple[np.ndarray, np.ndarray]:
        u = np.arange(n) / cell + offset
        i = np.floor(u).astype(np.intp)
        t = u - i
        return i, t * t * (3.0 - 2.0 * t)

    iy, wy = axis(shift[0])
    ix, wx = axis(shift[1])
    wx = wx[None, :]
    below = lattice[np.ix_(iy, ix)] * (1 - wx) + lattice[np.ix_(iy, ix + 1)] * wx
    above = lattice[np.ix_(iy + 1, ix)] * (1 - wx) + lattice[np.ix_(iy + 1, ix + 1)] * wx
    return below * (1 - wy[:, None]) + above * wy[:, None]


def fractal_noise(
    rng: np.random.Generator,
    n: int,
    resolution: float,
    octaves: tuple[float, ...],
    persistence: float = GRASS_PERSISTENCE,
) -> np.ndarray:
    """``(n, n)`` multi-octave value noise with zero mean and peak-to-peak 1; octave ``k`` has
    lattice spacing ``octaves[k]`` [m] and amplitude ``persistence ** k``."""
    total = np.zeros((n, n))
    for k, spacing in enumerate(octaves):
        total += persistence**k * value_noise(rng, n, spacing / resolution)
    return _unit_peak_to_peak(total)


def flat_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> BoxTile:
    """Level ground at z = 0 (the difficulty changes nothing): one box the size of the tile,
    which MuJoCo collides with faster than with a height field."""
    _check_difficulty(difficulty)
    return _box_tile(n, resolution, [], [])


def grass_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> np.ndarray:
    """A grass field: fractal roughness, a gentle long-wavelength undulation and shallow pits.

    The surface is value noise of octaves :data:`GRASS_OCTAVES` (1.6 m down to 0.2 m) plus two
    plane waves of 6-16 m wavelength (:data:`GRASS_UNDULATION_SHARE` of the budget), scaled to
    a peak-to-peak height of ``difficulty * max_grass_roughness`` with zero mean. The undulation
    slopes stay well below a degree (a tilt of a few degrees would lift the tile edges decimetres
    off the neighbours'). Pits (Poisson, :data:`GRASS_PIT_DENSITY` per m², 0.3-0.8 m across,
    cosine bowls) are ``difficulty * max_grass_pit_depth * U(0.5, 1)`` deep. The random draws do
    not depend on the difficulty, so one seed gives the same field scaled by the difficulty.
    """
    _check_difficulty(difficulty)
    rough = fractal_noise(rng, n, resolution, GRASS_OCTAVES)
    coords = np.arange(n) * resolution
    x, y = coords[None, :], coords[:, None]
    waves = np.zeros((n, n))
    for _ in range(2):
        wavelength = rng.uniform(*GRASS_UNDULATION_WAVELENGTH)
        direction = rng.uniform(0.0, 2 * np.pi)
        phase = rng.uniform(0.0, 2 * np.pi)
        waves += np.cos(
            2 * np.pi / wavelength * (x * np.cos(direction) + y * np.sin(direction)) + phase
        )
    share = GRASS_UNDULATION_SHARE
    surface = _unit_peak_to_peak((1 - share) * rough + share * _unit_peak_to_peak(waves))

    pits = np.zeros((n, n))
    side = n * resolution
    for _ in range(rng.poisson(GRASS_PIT_DENSITY * side * side)):
        cx, cy = rng.uniform(0.0, side, 2)
        radius = rng.uniform(*GRASS_PIT_DIAMETER) / 2
        depth = rng.uniform(0.5, 1.0)
        lo_x, lo_y = (max(int((c - radius) / resolution), 0) for c in (cx, cy))
        hi_x, hi_y = (min(int((c + radius) / resolution) + 2, n) for c in (cx, cy))
        r = np.hypot(coords[None, lo_x:hi_x] - cx, coords[lo_y:hi_y, None] - cy)
        bowl = -depth * 0.5 * (1 + np.cos(np.pi * np.minimum(r / radius, 1.0)))
        pits[lo_y:hi_y, lo_x:hi_x] = np.minimum(pits[lo_y:hi_y, lo_x:hi_x], bowl)

    heights = difficulty * (
        config.max_grass_roughness * surface + config.max_grass_pit_depth * pits
    )
    return heights.astype(np.float32)


@dataclass(frozen=True, eq=False)
class BoxTile:
    """A box-geom sub-terrain: ``boxes`` in tile-local coordinates (the tile's sample (0, 0) at
    the origin) and the ``heights`` (n, n) of the height field under them, which stays below
    every box top except along the tile's first sample row and column, kept at the outer level
    (z = 0) so that the neighbour's height field meets the tile without a gap."""

    heights: np.ndarray
    boxes: Boxes


BOX_BASE_DEPTH = 0.1
"""How far the height field under a box tile lies below its lowest box top [m]."""
BOX_SKIRT = 0.2
"""How far box geometry reaches below the lowest ground around it [m] (so none floats)."""
OUTER_RING_MIN = 0.3
"""Narrowest outer ring (at z = 0) of stair and curb tiles [m]."""


def _box_tile(n: int, resolution: float, half_sizes: list[float], levels: list[float]) -> BoxTile:
    """Terraces (centre first, outer ring last at z = 0 to the tile edge) on a tile of ``n``
    samples, and the height field under them."""
    lowest = min([*levels, 0.0])
    half_tile = n * resolution / 2
    boxes = terraces(
        np.array([*half_sizes, half_tile]),
        np.array([*levels, 0.0]),
        (half_tile, half_tile),
        lowest - BOX_SKIRT,
    )
    heights = np.full((n, n), lowest - BOX_BASE_DEPTH, np.float32)
    heights[0, :] = 0.0
    heights[:, 0] = 0.0
    return BoxTile(heights, boxes)


def _stair_rings(
    rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> tuple[list[float], int]:
    """Half sides [m] of the central platform and of each stair ring, and the number of steps
    ``N``; the tread is drawn uniformly from the multiples of ``resolution`` inside
    ``config.stair_tread``, and the outer ring (z = 0) stays at least ``OUTER_RING_MIN`` plus
    one tread wide. In ``config.short_flight_share`` of the tiles (drawn per tile only when
    the share is positive) ``N`` is cut to a draw from ``config.short_flight_steps`` and the
    outer ring widens into a landing."""
    lo, hi = _tread_samples(config.stair_tread, resolution)
    tread = int(rng.integers(lo, hi + 1)) * resolution
    half_platform = round(config.platform_size / 2 / resolution) * resolution
    reach = n * resolution / 2 - half_platform - OUTER_RING_MIN
    steps = max(int(np.floor(reach / tread + 1e-9)), 0)
    if config.short_flight_share > 0.0 and rng.random() < config.short_flight_share:
        low, high = config.short_flight_steps
        steps = min(steps, int(rng.integers(low, high + 1)))
    return [half_platform + k * tread for k in range(steps)], steps


def stair_riser(difficulty: float, config: TerrainConfig) -> float:
    """Riser height [m] of the stair tiles at ``difficulty``: linear from ``min_stair_height``
    to ``max_stair_height``."""
    lo, hi = config.min_stair_height, config.max_stair_height
    return lo + difficulty * (hi - lo)


def stairs_up_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> BoxTile:
    """Pyramid stairs of box geoms climbing outward from a central pit platform of side
    ``platform_size``: ``N`` vertical risers of :func:`stair_riser` [m], one per tread, up to
    the outer ring at z = 0. In ``narrow_flight_share`` of the tiles (drawn per tile) the
    stairs are four narrow flights instead, ``narrow_flight_width`` wide, one up each side of
    the platform between vertical walls that rise to z = 0."""
    _check_difficulty(difficulty)
    step = stair_riser(difficulty, config)
    half_sizes, steps = _stair_rings(rng, n, resolution, config)
    tile = _box_tile(n, resolution, half_sizes, [-step * (steps - k) for k in range(steps)])
    if rng.random() >= config.narrow_flight_share or steps == 0:
        return tile
    half_width = tuple(w / 2 for w in config.narrow_flight_width)
    lo, hi = _tread_samples(half_width, resolution, "narrow_flight_width")
    edge, platform, c = n * resolution / 2, half_sizes[0], n * resolution / 2
    # half width of a flight, on the grid's multiples (box edges stay on the height map's cells)
    arm = min(int(rng.integers(lo, hi + 1)) * resolution, platform)
    bottom = float(tile.boxes.bottom.min())
    # per quadrant two boxes (overlapping in the corner) outside the flights and the platform
    quadrant_lo = np.array([[arm, platform], [platform, arm]])
    quadrant_hi = np.array([[edge, edge], [edge, edge]])
    lo_xy, hi_xy = [], []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        sign = np.array([sx, sy])
        a, b = quadrant_lo * sign, quadrant_hi * sign
        lo_xy.append(np.minimum(a, b))
        hi_xy.append(np.maximum(a, b))
    walls = Boxes(
        np.concatenate(lo_xy) + c,
        np.concatenate(hi_xy) + c,
        np.zeros(8),
        np.full(8, bottom),
    )
    return BoxTile(tile.heights, Boxes.concat([tile.boxes, walls]))


def stairs_down_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> BoxTile:
    """Pyramid stairs of box geoms descending outward from a raised central platform of side
    ``platform_size``: ``N`` vertical risers of :func:`stair_riser` [m] down to the outer ring
    at z = 0."""
    _check_difficulty(difficulty)
    step = stair_riser(difficulty, config)
    half_sizes, steps = _stair_rings(rng, n, resolution, config)
    return _box_tile(n, resolution, half_sizes, [step * (steps - k) for k in range(steps)])


def curbs_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> BoxTile:
    """Single curbs: concentric terraces ``curb_tread`` deep (drawn per terrace on the
    resolution's multiples) around a central platform of side ``platform_size``; walking out,
    each terrace edge is a vertical step up or down (sign at random) of
    ``U(0.5, 1) * difficulty * max_curb_height`` [m], and the outer ring is at z = 0. The random
    draws do not depend on the difficulty."""
    _check_difficulty(difficulty)
    lo, hi = _tread_samples(config.curb_tread, resolution, "curb_tread")
    half_platform = round(config.platform_size / 2 / resolution) * resolution
    reach = n * resolution / 2 - OUTER_RING_MIN
    half_sizes = [half_platform]
    while True:
        nxt = half_sizes[-1] + int(rng.integers(lo, hi + 1)) * resolution
        if nxt > reach:
            break
        half_sizes.append(nxt)
    # levels from the outer ring (z = 0) inward: each edge a step of random sign and height
    edges = len(half_sizes)
    heights = rng.uniform(0.5, 1.0, edges) * difficulty * config.max_curb_height
    signs = rng.choice([-1.0, 1.0], edges)
    levels = np.cumsum((signs * heights)[::-1])[::-1]  # levels[k]: terrace k (0 = centre)
    return _box_tile(n, resolution, half_sizes, [float(z) for z in levels])


def _slope_run(n: int, resolution: float, config: TerrainConfig) -> np.ndarray:
    """Horizontal distance [m] of each sample from the flat outer ring (width
    :data:`EDGE_RING`) of a pyramid slope, constant on the central platform."""
    half_platform = round(config.platform_size / 2 / resolution)
    reach = max(n / 2 - 1 - half_platform - round(EDGE_RING / resolution), 0.0)
    return (reach - np.clip(_chebyshev(n) - half_platform, 0.0, reach)) * resolution


def slope_up_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> np.ndarray:
    """Pyramid slope climbing outward at ``difficulty * max_slope_deg`` from a central pit
    platform to the outer ring at z = 0."""
    _check_difficulty(difficulty)
    gradient = np.tan(np.radians(difficulty * config.max_slope_deg))
    return (-gradient * _slope_run(n, resolution, config)).astype(np.float32)


def slope_down_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> np.ndarray:
    """Pyramid slope descending outward at ``difficulty * max_slope_deg`` from a raised central
    platform to the outer ring at z = 0."""
    _check_difficulty(difficulty)
    gradient = np.tan(np.radians(difficulty * config.max_slope_deg))
    return (gradient * _slope_run(n, resolution, config)).astype(np.float32)


def rough_terrain(
    difficulty: float, rng: np.random.Generator, n: int, resolution: float, config: TerrainConfig
) -> np.ndarray:
    """Discrete obstacles: random axis-aligned rectangular blocks (:data:`OBSTACLE_DENSITY` per
    m², sides 0.4-1.0 m, later blocks overwrite earlier ones) of heights uniform in
    ``+-difficulty * max_obstacle_height`` [m] on fine roughness of peak-to-peak
    ``difficulty * ROUGH_NOISE`` [m]; the central ``platform_size`` square is kept flat at z = 0
    as a spawn pad. The random draws do not depend on the difficulty."""
    _check_difficulty(difficulty)
    blocks = np.zeros((n, n))
    side = n * resolution
    lo, hi = (max(round(s / resolution), 1) for s in OBSTACLE_SIDE)
    for _ in range(round(OBSTACLE_DENSITY * side * side)):
        wx, wy = rng.integers(lo, hi + 1, 2)
        x0 = int(rng.integers(0, max(n - wx, 0) + 1))
        y0 = int(rng.integers(0, max(n - wy, 0) + 1))
        blocks[y0 : y0 + wy, x0 : x0 + wx] = rng.uniform(-1.0, 1.0)
    noise = fractal_noise(rng, n, resolution, ROUGH_OCTAVES)
    heights = difficulty * (config.max_obstacle_height * blocks + ROUGH_NOISE * noise)
    heights[_chebyshev(n) < round(config.platform_size / 2 / resolution)] = 0.0
    return heights.astype(np.float32)


SUB_TERRAINS: dict[str, SubTerrain] = {
    "flat": flat_terrain,
    "grass": grass_terrain,
    "stairs_up": stairs_up_terrain,
    "stairs_down": stairs_down_terrain,
    "slope_up": slope_up_terrain,
    "slope_down": slope_down_terrain,
    "rough": rough_terrain,
    "curbs": curbs_terrain,
}
"""Generator of every terrain type (box types return a :class:`BoxTile`)."""
