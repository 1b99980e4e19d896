"""Height maps and ground-height queries: :class:`HeightMap` (samples on a regular grid, the
surface MuJoCo's height field has), :class:`Terrain` (a height map for what is continuous, grass,
slopes, rough ground, plus :class:`~atros_wbc.sim.boxes.Boxes` for edges, stairs and curbs:
vertical risers, flat treads) and :class:`DeviceTerrain` (the same query on a torch device).

A :class:`Terrain` is the one description of the ground used by everything. MuJoCo height fields
and box geoms are written from it (:mod:`atros_wbc.sim.scene`, :mod:`atros_wbc.sim.ground`);
height scans, clearances, spawn heights and the terrain profile are read from it, and the two
agree with a ray cast on the compiled model. World frame: x forward, y left, z up; heights in
metres. The terrain types are in :mod:`atros_wbc.sim.terrain_types`, the tiles that build a
training grid in :mod:`atros_wbc.sim.terrain_tiles`, the grid in :mod:`atros_wbc.sim.terrain_grid`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from atros_wbc.arrays import Array, is_tensor, namespace
from atros_wbc.sim.boxes import Boxes, raster_top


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
