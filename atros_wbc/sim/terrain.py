"""Terrain: height maps, box geometry, the sub-terrain generators and the terrain grid.

A :class:`Terrain` is the one description of the ground used by everything: a
:class:`HeightMap` for what is continuous (grass, slopes, rough ground) and
:class:`~atros_wbc.sim.boxes.Boxes` for edges (stairs, curbs: vertical risers, flat treads).
MuJoCo height fields and box geoms are written from it (:mod:`atros_wbc.sim.scene`,
:mod:`atros_wbc.sim.ground`); height scans, clearances, spawn heights and the terrain profile
are read from it, and the two agree with a ray cast on the compiled model. World frame: x
forward, y left, z up; heights in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from atros_wbc.arrays import Array, is_tensor, namespace
from atros_wbc.robot.constants import GRAVITY, WHEEL_RADIUS
from atros_wbc.sim.boxes import Boxes, raster_top, terraces


@dataclass(frozen=True)
class HeightMap:
    """Ground heights on a regular grid.

    ``heights[iy, ix]`` [m] is the ground height at world ``(origin[0] + ix * resolution,
    origin[1] + iy * resolution)``. Between samples the ground is linear on MuJoCo's two
    triangles per cell (:meth:`height_at`).
    """

    heights: np.ndarray  # (ny, nx) float32 [m]
    resolution: float  # [m]
    origin: tuple[float, float] = (0.0, 0.0)  # world (x, y) of heights[0, 0] [m]

    def __post_init__(self) -> None:
        if self.heights.ndim != 2 or min(self.heights.shape) < 2:
            raise ValueError(
                f"heights must be a 2-D grid of at least 2x2, got {self.heights.shape}"
            )
        if not self.resolution > 0:
            raise ValueError(f"resolution must be positive, got {self.resolution}")
        if not np.all(np.isfinite(self.heights)):
            raise ValueError("heights contain NaN or inf")

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` [m] covered by the samples."""
        ny, nx = self.heights.shape
        x0, y0 = self.origin
        return x0, x0 + (nx - 1) * self.resolution, y0, y0 + (ny - 1) * self.resolution

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height [m] at world points ``x, y`` (any equal shapes), on MuJoCo's own
        surface: each cell is split into two triangles along the diagonal from sample
        ``(ix, iy)`` to ``(ix + 1, iy + 1)`` and the height is linear on each. Points outside
        the map take the height of the nearest border point."""
        return surface_height(self.heights, self.origin, self.resolution, x, y)


def surface_height(
    heights: Array, origin: tuple[float, float], resolution: float, x: Array, y: Array
) -> Array:
    """:meth:`HeightMap.height_at` of the samples ``heights (ny, nx)`` [m]: NumPy arrays, or
    torch tensors on one device (``x, y`` and ``heights`` alike)."""
    xp = namespace(heights, x)
    if xp is np:
        x, y = np.asarray(x), np.asarray(y)
    ny, nx = heights.shape
    fx = xp.clip((x - origin[0]) / resolution, 0.0, nx - 1.000001)
    fy = xp.clip((y - origin[1]) / resolution, 0.0, ny - 1.000001)
    ix = xp.astype(fx, xp.int64)
    iy = xp.astype(fy, xp.int64)
    tx = fx - ix
    ty = fy - iy
    h = heights
    h00, h11 = h[iy, ix], h[iy + 1, ix + 1]
    lower = tx >= ty  # the triangle (00, 10, 11)
    side = xp.where(lower, h[iy, ix + 1], h[iy + 1, ix])
    a = xp.where(lower, tx, ty)
    b = xp.where(lower, ty, tx)
    return h00 + a * (side - h00) + b * (h11 - side)


def flat_heightmap(
    size_x: float, size_y: float, resolution: float, origin=(0.0, 0.0), z: float = 0.0
) -> HeightMap:
    """A level height map of ``size_x x size_y`` metres at height ``z``."""
    nx = round(size_x / resolution) + 1
    ny = round(size_y / resolution) + 1
    return HeightMap(np.full((ny, nx), z, dtype=np.float32), resolution, origin)


@dataclass(frozen=True, eq=False)
class Terrain:
    """The ground: a height map (continuous surfaces) and boxes (edges) on it.

    The ground height at a point is the higher of the height map's surface and the highest box
    top there, exactly as MuJoCo sees the height field and the box geoms. The height map also
    defines the world's extent.
    """

    heightmap: HeightMap
    boxes: Boxes = field(default_factory=Boxes.empty)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        return self.heightmap.extent

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height [m] at world points ``x, y`` (any equal shapes; torch tensors are
        answered on their device by :meth:`on_device`'s copy).

        Inside a cell of :attr:`_resolved` the answer is one lookup; on cell edges, off the
        boxes and where the height field may rise above them, it is the full query."""
        if is_tensor(x):
            return self.on_device(x.device).height_at(x, y)
        if len(self.boxes) == 0:
            return self.heightmap.height_at(x, y)
        resolved = self._resolved
        if resolved is None:
            return self._full_height(x, y)
        tops, origin, res = resolved
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        fx = (x - origin[0]) / res
        fy = (y - origin[1]) / res
        ix = np.floor(fx).astype(np.intp)
        iy = np.floor(fy).astype(np.intp)
        ny, nx = tops.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.array(tops[np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)], dtype=float)
        edge = 1e-9  # a point on a cell edge also touches the neighbour cell
        slow = ~inside | np.isnan(out)
        slow |= (fx - ix < edge) | (fx - ix > 1 - edge) | (fy - iy < edge) | (fy - iy > 1 - edge)
        if slow.any():
            out[slow] = self._full_height(x[slow], y[slow])
        return out

    def _full_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.maximum(self.heightmap.height_at(x, y), self.boxes.top_at(x, y))

    def on_device(self, device) -> DeviceTerrain:
        """This terrain's height query on a torch ``device`` (built once per device)."""
        copies = self.__dict__.setdefault("_device_copies", {})
        key = str(device)
        if key not in copies:
            copies[key] = DeviceTerrain.of(self, device)
        return copies[key]

    @cached_property
    def _resolved(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(tops (ny, nx) float32, origin (2,), resolution)``: on the box raster's cells
        (when they are the height map's own cells), the box top where the height field lies
        at or below it over the whole cell (all four corner samples), NaN elsewhere."""
        raster = self.boxes._raster
        hm = self.heightmap
        if raster is None or abs(raster[2] - hm.resolution) > 1e-12:
            return None
        tops, origin, res = raster
        offset = (origin - np.asarray(hm.origin)) / res
        if np.abs(offset - np.rint(offset)).max() > 1e-6:
            return None
        ox, oy = (int(v) for v in np.rint(offset))
        ny, nx = tops.shape
        if ox < 0 or oy < 0 or oy + ny + 1 > hm.shape[0] or ox + nx + 1 > hm.shape[1]:
            return None
        h = hm.heights[oy : oy + ny + 1, ox : ox + nx + 1]
        corners = np.maximum(np.maximum(h[:-1, :-1], h[:-1, 1:]), np.maximum(h[1:, :-1], h[1:, 1:]))
        return np.where(corners <= tops, tops, np.float32(np.nan)), origin, res

    def box_tops_at_samples(self) -> np.ndarray:
        """``(ny, nx)`` highest box top [m] over every height-map sample (-inf where none)."""
        hm = self.heightmap
        ny, nx = hm.shape
        x = hm.origin[0] + np.arange(nx) * hm.resolution
        y = hm.origin[1] + np.arange(ny) * hm.resolution
        tops = np.empty((ny, nx), dtype=np.float32)
        for row in range(0, ny, 256):  # in bands: the grid has millions of samples
            gx, gy = np.meshgrid(x, y[row : row + 256])
            tops[row : row + 256] = self.boxes.top_at(gx, gy)
        return tops

    def sampled(self) -> Terrain:
        """The boxes burnt into the height map at its samples (no boxes left): the sampled
        representation this project used before box geometry, in which a riser becomes a
        ramp one sample wide. For speed comparisons only (``experiments/benchmark.py
        terrain``)."""
        hm = self.heightmap
        heights = np.maximum(hm.heights, self.box_tops_at_samples())
        return Terrain(HeightMap(heights, hm.resolution, hm.origin))

    def equals(self, other: Terrain) -> bool:
        a, b = self.heightmap, other.heightmap
        return (
            a.resolution == b.resolution
            and tuple(a.origin) == tuple(b.origin)
            and np.array_equal(a.heights, b.heights)
            and self.boxes.equals(other.boxes)
        )


# ---------------------------------------------------------------------------------------------
# Terrain types and their ground contact
# ---------------------------------------------------------------------------------------------
TERRAIN_TYPES: tuple[str, ...] = (
    "flat",
    "grass",
    "stairs_up",
    "stairs_down",
    "slope_up",
    "slope_down",
    "rough",
    "curbs",
)
"""Sub-terrain types. Up/down is seen from the robot leaving the tile centre: ``stairs_up`` and
``slope_up`` have the centre in a pit and climb outward, ``*_down`` have a raised centre and
descend outward. ``rough`` is discrete rectangular obstacles on small roughness; ``curbs`` are
single steps up and down of random height, wide terraces apart. Flat tiles, stairs and curbs
are boxes (:data:`BOX_TERRAINS`: vertical risers, flat treads), the others height fields."""

BOX_TERRAINS: tuple[str, ...] = ("flat", "stairs_up", "stairs_down", "curbs")
"""The terrain types built from box geoms (on the grid; ``terrain="flat"`` is a plane)."""


STEP_TERRAINS: tuple[str, ...] = ("stairs_up", "stairs_down", "curbs")
"""The terrain types with vertical risers (``CommandConfig.stair_speed`` applies on them)."""


@dataclass(frozen=True, eq=False)
class DeviceTerrain:
    """A :class:`Terrain`'s height query on a torch device: the height-map samples and the
    boxes (their exact top raster, or the boxes themselves for small sets) as tensors there.
    :meth:`height_at` is the terrain's full query (height map and boxes, the higher), which
    :meth:`Terrain.height_at`'s cell shortcut equals."""

    heights: Array  # (ny, nx) [m]
    origin: tuple[float, float]
    resolution: float
    raster: tuple[Array, tuple[float, float], float] | None  # box tops per cell
    boxes: tuple[Array, Array, Array] | None  # lo (k, 2), hi (k, 2), top (k,), no raster

    @classmethod
    def of(cls, terrain: Terrain, device) -> DeviceTerrain:
        import torch

        on = lambda a: torch.as_tensor(np.asarray(a), device=device)  # noqa: E731
        hm, boxes = terrain.heightmap, terrain.boxes
        raster = brute = None
        if len(boxes):
            if boxes._raster is not None:
                tops, origin, res = boxes._raster
                raster = (on(tops), tuple(float(v) for v in origin), float(res))
            else:
                brute = (on(boxes.lo), on(boxes.hi), on(boxes.top))
        origin = (float(hm.origin[0]), float(hm.origin[1]))
        return cls(on(hm.heights), origin, float(hm.resolution), raster, brute)

    def height_at(self, x: Array, y: Array) -> Array:
        """Ground height [m] at world points ``x, y`` (tensors of equal shapes, this device)."""
        h = surface_height(self.heights, self.origin, self.resolution, x, y)
        if self.raster is not None:
            tops, origin, res = self.raster
            return namespace(h).maximum(h, raster_top(tops, origin, res, x, y))
        if self.boxes is not None:
            lo, hi, top = self.boxes
            inside = (x[..., None] >= lo[:, 0]) & (x[..., None] <= hi[:, 0])
            inside &= (y[..., None] >= lo[:, 1]) & (y[..., None] <= hi[:, 1])
            xp = namespace(h)
            tops = xp.max(xp.where(inside, top, -np.inf), axis=-1)
            return xp.maximum(h, tops)
        return h


def terrain_type_index(name: str) -> int:
    """Index of terrain type ``name`` in :data:`TERRAIN_TYPES` (``ValueError`` if unknown)."""
    try:
        return TERRAIN_TYPES.index(name)
    except ValueError:
        valid = ", ".join(TERRAIN_TYPES)
        raise ValueError(f"unknown terrain type {name!r}; valid types: {valid}") from None


@dataclass(frozen=True)
class ContactProfile:
    """Ground contact parameters of one terrain type.

    * ``friction``: ``(low, high)`` range of the sliding (Coulomb) friction coefficient μ
      (dimensionless); every environment draws its μ uniformly from it (domain randomisation).
    * ``solref``: MuJoCo ``solref = (timeconst [s], dampratio [-])`` of the ground contacts. The
      contact behaves like a mass-spring-damper with that time constant: a larger time constant
      is a softer ground (deeper penetration, slower push-back); ``dampratio = 1`` is critically
      damped. MuJoCo needs ``timeconst >= 2 * timestep``.
    * ``rolling_resistance``: tyre rolling-resistance coefficient c_rr (dimensionless): a wheel
      pressed on the ground with normal force N [N] is resisted by F = c_rr * N [N] while rolling.
      :meth:`rolling_friction` converts it to MuJoCo's rolling friction coefficient [m].
    """

    friction: tuple[float, float]
    solref: tuple[float, float]
    rolling_resistance: float

    def __post_init__(self) -> None:
        lo, hi = self.friction
        if not 0.0 < lo <= hi:
            raise ValueError(f"friction must be a range 0 < low <= high, got {self.friction}")
        if not (self.solref[0] > 0.0 and self.solref[1] > 0.0):
            raise ValueError(f"solref (timeconst, dampratio) must be positive, got {self.solref}")
        if not self.rolling_resistance >= 0.0:
            raise ValueError(f"rolling_resistance must be >= 0, got {self.rolling_resistance}")

    def rolling_friction(self, wheel_radius: float = WHEEL_RADIUS) -> float:
        """MuJoCo rolling friction coefficient [m] for a wheel of ``wheel_radius`` [m].

        MuJoCo limits the rolling torque to ``mu_roll * N``; the rolling-resistance force
        ``c_rr * N`` acting at the contact has the moment ``c_rr * N * r`` about the wheel axle,
        so ``mu_roll = c_rr * r``.
        """
        return self.rolling_resistance * wheel_radius

    def wheel_friction_loss(self, robot_mass: float, wheel_radius: float = WHEEL_RADIUS) -> float:
        """Wheel-joint friction loss [N m] equal to the tyre's rolling resistance at the
        nominal wheel load (``robot_mass`` [kg] shared by four wheels)."""
        return self.rolling_friction(wheel_radius) * robot_mass * GRAVITY / 4


HARD_GROUND = ContactProfile(friction=(0.6, 1.0), solref=(0.02, 1.0), rolling_resistance=0.015)
"""Hard ground (concrete, asphalt, stairs, blocks): MuJoCo's default stiff contact (0.02 s,
critically damped) and c_rr = 0.015, the upper end of the 0.010-0.015 usually quoted for
pneumatic tyres on concrete or asphalt (e.g. The Engineering ToolBox, "Rolling Resistance")."""

GRASS_GROUND = ContactProfile(friction=(0.4, 1.1), solref=(0.05, 1.0), rolling_resistance=0.08)
"""Grass/turf: softer contact (time constant 0.05 s, 2.5x the hard ground's), a wider friction
range (wet to dry grass) and c_rr = 0.08, about 5x pavement. Published tyre tables give
c_rr = 0.04-0.08 on medium-hard soil or loose gravel against 0.010-0.015 on concrete (e.g. The
Engineering ToolBox, "Rolling Resistance"; Wong, "Theory of Ground Vehicles"); a small hard
0.086 m wheel sinking into turf sits at the upper end, hence 0.08."""

CONTACT_PROFILES: dict[str, ContactProfile] = {
    name: (GRASS_GROUND if name == "grass" else HARD_GROUND) for name in TERRAIN_TYPES
}
"""Contact profile of every terrain type: grass is soft, everything else is hard ground."""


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


def generate_terrain(config: TerrainConfig = TerrainConfig(), seed: int = 0) -> TerrainGrid:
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
