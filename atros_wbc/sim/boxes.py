"""Box geometry of the ground: axis-aligned boxes with vertical sides and flat tops.

Stairs, curbs and other edge terrain are built from boxes, so every riser is exactly vertical
and every tread exactly flat in MuJoCo (a height field sampled every 5 cm turns a 13 cm riser
into a 69 deg ramp). World frame: x forward, y left, z up; lengths in metres.

:class:`Boxes` is the one description: the MuJoCo geoms are written from it
(:mod:`atros_wbc.sim.ground`, :mod:`atros_wbc.evaluation`) and the ground height is read from
it (:meth:`Boxes.top_at`), so a ray cast on the compiled model and the height query agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atros_wbc.arrays import Array, is_tensor, namespace

RASTER_RESOLUTIONS = (0.05, 0.025, 0.01, 0.005)
"""Cell sizes [m] tried for the exact top raster (the coarsest on which every box edge lies)."""
RASTER_MAX_CELLS = 40_000_000
"""Largest exact top raster [cells] (160 MB of float32); larger sets are queried box by box."""
BRUTE_FORCE_MAX_BOXES = 64
"""Box sets up to this size are queried box by box (no raster)."""


@dataclass(frozen=True, eq=False)
class Boxes:
    """``k`` axis-aligned boxes: box ``i`` spans ``lo[i] <= (x, y) <= hi[i]`` and
    ``bottom[i] <= z <= top[i]`` [m], world frame. Boxes may overlap; the ground height is the
    highest top over a point."""

    lo: np.ndarray  # (k, 2) float64 [m]
    hi: np.ndarray  # (k, 2) float64 [m]
    top: np.ndarray  # (k,) float64 [m]
    bottom: np.ndarray  # (k,) float64 [m]
    group: np.ndarray = field(default=None)  # type: ignore[assignment]  # (k,) int, e.g. tile
    """Which part of the world each box belongs to (a tile of the grid; 0 for a scenario): a
    window no larger than a tile meets at most four groups (:func:`pool_size`)."""

    def __post_init__(self) -> None:
        for name in ("lo", "hi", "top", "bottom"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        k = len(self.top)
        if self.group is None:
            object.__setattr__(self, "group", np.zeros(k, dtype=np.int64))
        object.__setattr__(self, "group", np.asarray(self.group, dtype=np.int64))
        shapes = (self.lo.shape, self.hi.shape, self.bottom.shape, self.group.shape)
        if shapes != ((k, 2), (k, 2), (k,), (k,)):
            raise ValueError(f"Boxes arrays disagree in shape: {shapes} for {k} tops")
        if not (np.all(np.isfinite(self.lo)) and np.all(np.isfinite(self.hi))):
            raise ValueError("Boxes corners contain NaN or inf")
        if np.any(self.hi <= self.lo) or np.any(self.top <= self.bottom):
            raise ValueError("every box needs hi > lo and top > bottom")

    def __len__(self) -> int:
        return len(self.top)

    @classmethod
    def empty(cls) -> Boxes:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    @classmethod
    def concat(cls, parts: list[Boxes]) -> Boxes:
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.lo for p in parts]),
            np.concatenate([p.hi for p in parts]),
            np.concatenate([p.top for p in parts]),
            np.concatenate([p.bottom for p in parts]),
            np.concatenate([p.group for p in parts]),
        )

    def shifted(self, dx: float, dy: float, group: int | None = None) -> Boxes:
        """The boxes moved by ``(dx, dy)`` [m] (and put in ``group``)."""
        g = self.group if group is None else np.full(len(self), group, dtype=np.int64)
        d = np.array([dx, dy])
        return Boxes(self.lo + d, self.hi + d, self.top, self.bottom, g)

    def equals(self, other: Boxes) -> bool:
        return all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("lo", "hi", "top", "bottom")
        )

    # --- queries --------------------------------------------------------------------------
    def top_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Highest box top [m] over world points ``x, y`` (any equal shapes; closed boxes), -inf
        where no box is. Exact: a raster whose cell edges hold every box edge, or box by box."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if len(self) == 0:
            return np.full(np.broadcast(x, y).shape, -np.inf)
        raster = self._raster
        if raster is None:
            return self._top_brute(x, y)
        return raster_top(*raster, x, y)

    def _top_brute(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        shape = np.broadcast(x, y).shape
        px, py = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        out = np.full(px.shape, -np.inf)
        for lo, hi, top in zip(self.lo, self.hi, self.top, strict=True):
            inside = (px >= lo[0]) & (px <= hi[0]) & (py >= lo[1]) & (py <= hi[1])
            np.maximum(out, np.where(inside, top, -np.inf), out=out)
        return out.reshape(shape)

    @property
    def _raster(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(tops (ny, nx) float32, origin (2,), resolution)``: the highest top at every cell
        centre (-inf outside), built once; None for small sets or edges on no raster."""
        cached = self.__dict__.get("_raster_cache", False)
        if cached is not False:
            return cached
        result = None
        if len(self) > BRUTE_FORCE_MAX_BOXES:
            result = _build_raster(self)
        object.__setattr__(self, "_raster_cache", result)
        return result

    def overlapping(self, x0: float, x1: float, y0: float, y1: float) -> Boxes:
        """The boxes that overlap the rectangle ``[x0, x1] x [y0, y1]`` [m], clipped to it."""
        lo = np.maximum(self.lo, [x0, y0])
        hi = np.minimum(self.hi, [x1, y1])
        keep = np.all(hi > lo, axis=1)
        return Boxes(lo[keep], hi[keep], self.top[keep], self.bottom[keep], self.group[keep])


class BoxBuckets:
    """The boxes of a set sorted into square cells of side ``cell`` [m] (each box into every
    cell its closed footprint touches), for the windows of a side below ``cell``: such a
    window touches at most 2 x 2 cells, so its candidate boxes are the ones of the 2 x 2 block
    at its lower-left corner's cell (:meth:`candidates`), a few dozen instead of the set."""

    def __init__(self, boxes: Boxes, cell: float) -> None:
        if not cell > 0:
            raise ValueError(f"cell must be positive, got {cell}")
        self.cell = float(cell)
        self.origin = boxes.lo.min(axis=0) if len(boxes) else np.zeros(2)
        top = boxes.hi.max(axis=0) if len(boxes) else np.zeros(2)
        nx, ny = (int(v) for v in np.floor((top - self.origin) / cell) + 1)
        self.shape = (ny, nx)
        first, last = self._cell(boxes.lo), self._cell(boxes.hi)
        members: list[list[int]] = [[] for _ in range(ny * nx)]
        for i, ((ax, ay), (bx, by)) in enumerate(zip(first, last, strict=True)):
            for iy in range(ay, by + 1):
                for ix in range(ax, bx + 1):
                    members[iy * nx + ix].append(i)
        blocks = []  # per cell: the ascending union of its 2 x 2 block's members
        for iy in range(ny):
            for ix in range(nx):
                cells = [(y, x) for y in (iy, iy + 1) for x in (ix, ix + 1) if y < ny and x < nx]
                blocks.append(sorted({b for y, x in cells for b in members[y * nx + x]}))
        width = max((len(b) for b in blocks), default=0)
        self._blocks = np.full((ny * nx, max(width, 1)), -1, dtype=np.intp)
        for c, block in enumerate(blocks):
            self._blocks[c, : len(block)] = block

    def _cell(self, xy: np.ndarray) -> np.ndarray:
        """``(k, 2)`` cell indices ``(ix, iy)`` of world points ``xy (k, 2)`` [m], clipped."""
        index = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.cell).astype(np.intp)
        return np.clip(index, 0, np.array(self.shape[::-1]) - 1)

    def candidates(self, lower_left: np.ndarray) -> np.ndarray:
        """``(k, C)`` ascending indices of the boxes that may overlap the windows (of side
        below :attr:`cell`) whose lower-left corners are ``lower_left (k, 2)`` [m], -1 after
        the last one: every box that overlaps a window is in its row."""
        ix, iy = self._cell(lower_left).T
        return self._blocks[iy * self.shape[1] + ix]


def raster_top(tops: Array, origin, res: float, x: Array, y: Array) -> Array:
    """Highest box top [m] over world points ``x, y`` from the exact top raster ``tops (ny,
    nx)`` (cell ``[iy, ix]`` spans ``origin + ([ix, iy], [ix + 1, iy + 1]) * res``), -inf off
    it: NumPy arrays, or torch tensors on one device."""
    xp = namespace(tops, x)
    ny, nx = tops.shape
    fx = (x - origin[0]) / res
    fy = (y - origin[1]) / res
    ix = xp.astype(xp.floor(fx), xp.int64)
    iy = xp.astype(xp.floor(fy), xp.int64)
    # a point on a cell edge belongs to both cells (closed boxes): take the higher
    on_x = xp.abs(fx - xp.round(fx)) < 1e-9
    on_y = xp.abs(fy - xp.round(fy)) < 1e-9
    out = _lookup(tops, ix, iy, nx, ny)
    if is_tensor(x) or on_x.any() or on_y.any():  # (no host test on a device)
        jx = xp.where(on_x, xp.astype(xp.round(fx), xp.int64) - 1, ix)
        jy = xp.where(on_y, xp.astype(xp.round(fy), xp.int64) - 1, iy)
        out = xp.maximum(out, _lookup(tops, jx, iy, nx, ny))
        out = xp.maximum(out, _lookup(tops, ix, jy, nx, ny))
        out = xp.maximum(out, _lookup(tops, jx, jy, nx, ny))
    return out


def _lookup(tops: Array, ix: Array, iy: Array, nx: int, ny: int) -> Array:
    xp = namespace(tops)
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    values = xp.astype(tops[xp.clip(iy, 0, ny - 1), xp.clip(ix, 0, nx - 1)], xp.float64)
    return xp.where(inside, values, -np.inf)


def _build_raster(boxes: Boxes) -> tuple[np.ndarray, np.ndarray, float] | None:
    origin = boxes.lo.min(axis=0)
    span = boxes.hi.max(axis=0) - origin
    edges = np.concatenate([(boxes.lo - origin).ravel(), (boxes.hi - origin).ravel()])
    for res in RASTER_RESOLUTIONS:
        cells = edges / res
        if np.abs(cells - np.rint(cells)).max() > 1e-6:
            continue
        nx, ny = (int(np.rint(s / res)) for s in span)
        if nx * ny > RASTER_MAX_CELLS:
            return None
        tops = np.full((ny, nx), -np.inf, dtype=np.float32)
        lo = np.rint((boxes.lo - origin) / res).astype(np.intp)
        hi = np.rint((boxes.hi - origin) / res).astype(np.intp)
        for (x0, y0), (x1, y1), top in zip(lo, hi, boxes.top, strict=True):
            np.maximum(tops[y0:y1, x0:x1], np.float32(top), out=tops[y0:y1, x0:x1])
        return tops, origin, res
    return None


def terraces(
    half_sizes: np.ndarray, levels: np.ndarray, centre: tuple[float, float], bottom: float
) -> Boxes:
    """Concentric square terraces around ``centre`` [m]: a central square of half side
    ``half_sizes[0]`` with its top at ``levels[0]``, then ring ``k`` between the half sides
    ``half_sizes[k - 1]`` and ``half_sizes[k]`` at ``levels[k]`` (4 boxes a ring). Every box
    reaches down to ``bottom`` [m]; neighbouring levels meet in a vertical riser."""
    a = np.asarray(half_sizes, dtype=float)
    z = np.asarray(levels, dtype=float)
    if a.ndim != 1 or a.shape != z.shape or len(a) == 0 or np.any(np.diff(a) <= 0) or a[0] <= 0:
        raise ValueError("terraces need increasing positive half sizes, one level each")
    if not np.all(z > bottom):
        raise ValueError(f"every terrace level must be above the bottom {bottom}")
    lo, hi, top = [(-a[0], -a[0])], [(a[0], a[0])], [z[0]]
    for k in range(1, len(a)):
        inner, outer = a[k - 1], a[k]
        lo += [(-outer, -outer), (-outer, inner), (-outer, -inner), (inner, -inner)]
        hi += [(outer, -inner), (outer, outer), (-inner, inner), (outer, inner)]
        top += [z[k]] * 4
    c = np.asarray(centre, dtype=float)
    return Boxes(np.array(lo) + c, np.array(hi) + c, np.array(top), np.full(len(top), bottom))


def max_overlap(boxes: Boxes, window: float) -> int:
    """Most boxes that one square window of side ``window`` [m] overlaps, wherever it is.

    A box overlaps the window centred at ``c`` when ``c`` lies inside the box grown by half the
    window (an open rectangle); the deepest point of a set of open rectangles lies just inside
    a lower-left corner of one of them, so those corners are the only centres to try."""
    if len(boxes) == 0:
        return 0
    half = window / 2
    lo, hi = boxes.lo - half, boxes.hi + half
    best = 0
    for cx in lo[:, 0] + 1e-9:
        in_x = (lo[:, 0] < cx) & (cx < hi[:, 0])
        cy = lo[in_x, 1][:, None] + 1e-9
        depth = ((lo[in_x, 1] < cy) & (cy < hi[in_x, 1])).sum(axis=1)
        best = max(best, int(depth.max(initial=0)))
    return best


def pool_size(boxes: Boxes, window: float) -> int:
    """Geoms a square window of side ``window`` [m] (no wider than a group, e.g. a grid tile)
    needs at most: the sum of the four largest per-group :func:`max_overlap` counts (such a
    window meets at most four groups)."""
    if len(boxes) == 0:
        return 0
    counts = []
    for g in np.unique(boxes.group):
        keep = boxes.group == g
        part = Boxes(boxes.lo[keep], boxes.hi[keep], boxes.top[keep], boxes.bottom[keep])
        counts.append(max_overlap(part, window))
    return int(sum(sorted(counts, reverse=True)[:4]))
