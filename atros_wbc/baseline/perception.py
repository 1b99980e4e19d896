"""A perceived terrain map: the elevation map a robot builds from a range sensor, in simulation.

The ``hybrid`` mode of the whole-body controller reads a height map; given the scenario's exact
map (``Terrain.height_at``) it knows the ground as no robot does. :class:`PerceivedMap` builds
the map instead from simulated range measurements of that ground, the way an elevation-mapping
pipeline on a depth camera or lidar does (Fankhauser et al., "Probabilistic terrain mapping for
mobile robots with uncertain localization", RA-L 2018), and the controller reads that estimate
(:class:`PerceivedMapController`, ``wbc-hybrid-perceived`` in ``compare.py``). What makes it an
estimate (:class:`PerceptionConfig`, one number each):

* **frames at a rate, with a lag**: a frame is taken every ``1 / rate`` s from the robot's pose
  then, and enters the map ``latency`` s later (capture, transfer, fusion);
* **range and occlusion**: a frame sees the map cells whose horizontal distance from the sensor
  (on the trunk's front, ``sensor_offset`` in the base frame, all around like a lidar) lies in
  ``[min_range, max_range]``, outside the robot's own footprint (``footprint``, the trunk and
  legs hide the ground under them), and in line of sight (a ray from the sensor to the cell
  that stays above the ground at ``ray_samples`` points): the ground just past a drop edge and
  behind a riser is missing;
* **dropouts at edges**: a cell beside a height jump of more than ``edge_jump`` returns nothing
  with probability ``edge_dropout`` per frame (depth sensors lose the pixels at depth
  discontinuities, mixed pixels are filtered);
* **noise**: each measured height has Gaussian noise of std ``noise_base + noise_range d^2``
  (``d`` the 3-D range; stereo depth error grows with the range squared, about 2 % at 2 m);
* **offset and drift**: every measurement is placed with the sensor's calibration error
  ``offset`` (x, y, z, drawn once per episode, std ``offset_std``) and the odometry drift at
  the time of the frame, a random walk in x, y, z of std ``drift_std`` per square root of metre
  travelled; the robot reads the map at its own drifted position, so a cell's error is the
  offset plus the drift accumulated since it was seen;
* **fusion**: a cell's height is the variance-weighted mean of its measurements (a scalar
  Kalman filter per cell), its variance growing by ``process_noise^2`` per second;
* **missing cells** are filled for the query from their known neighbours, the higher one first
  (``inpaint_passes`` passes of a 4-neighbour maximum over a window of ``window`` [m] around the
  robot; a gap at a riser reads as the upper level, so an edge appears nearer, not further);
  cells still unknown read as the median of the window.

The map is a grid of ``cell`` [m] (sample ``(ix, iy)`` at world ``(ix cell, iy cell)``), ``extent``
[m] around the start each side. Every random draw comes from one generator seeded from the start
state at ``reset`` (the episode's seed draws that state), so an episode's map is a function of
its seed. The measurements are simulated from the exact map sampled at the cell centres (a
:class:`~atros_wbc.baseline.stairs.HeightCache` at ``cell``). World frame, metres, seconds.

The simulation of the sensor and the fusion run in :meth:`PerceivedMap.update`, outside the
controller's timed tick (on a robot they are a perception process beside it; their cost is
``PerceivedMap.update_time``); the controller's queries of the fused map are inside it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from atros_wbc.baseline.stairs import HeightCache, HeightQuery
from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.robot.state import quat_rotate


@dataclass(frozen=True)
class PerceptionConfig:
    """The sensor, its errors and the map (SI units; defaults: a depth sensor on the head of a
    small quadruped and a 4 cm elevation map)."""

    cell: float = 0.04  # m, map resolution
    rate: float = 20.0  # Hz, frames
    latency: float = 0.1  # s from a frame to the map
    sensor_offset: tuple[float, float, float] = (0.28, 0.0, 0.08)  # m, base frame
    min_range: float = 0.3  # m, horizontal distance from the sensor
    max_range: float = 2.0  # m
    footprint: tuple[float, float] = (0.45, 0.32)  # m, half length and width hidden (base frame)
    ray_samples: int = 24  # line-of-sight samples per ray
    noise_base: float = 0.002  # m, height std at zero range
    noise_range: float = 0.008  # m per m^2 of range
    offset_std: tuple[float, float, float] = (0.02, 0.02, 0.02)  # m, calibration x, y, z
    drift_std: float = 0.01  # m per sqrt(m) travelled, each of x, y, z
    edge_jump: float = 0.03  # m: a cell beside a larger jump is an edge cell
    edge_dropout: float = 0.5  # probability an edge cell returns nothing in a frame
    process_noise: float = 0.003  # m per sqrt(s): the map forgets
    window: float = 2.4  # m, half side of the filled window around the robot
    inpaint_passes: int = 6
    prior_radius: float = 0.45  # m: at reset the ground within this of the base is known
    extent: float = 16.0  # m, half side of the map around the start

    def __post_init__(self) -> None:
        for name in ("cell", "rate", "max_range", "window", "extent"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("latency", "min_range", "noise_base", "noise_range", "drift_std"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PerceptionConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.min_range < self.max_range:
            raise ValueError("PerceptionConfig.min_range must be < max_range")
        if not 0.0 <= self.edge_dropout <= 1.0:
            raise ValueError(
                f"PerceptionConfig.edge_dropout must be in [0, 1], got {self.edge_dropout}"
            )
        if self.ray_samples < 1 or self.inpaint_passes < 0:
            raise ValueError("PerceptionConfig.ray_samples must be >= 1, inpaint_passes >= 0")

    def noise_std(self, distance: np.ndarray) -> np.ndarray:
        """Height std [m] of one measurement at 3-D range ``distance`` [m]."""
        return self.noise_base + self.noise_range * np.asarray(distance) ** 2


@dataclass
class _Frame:
    """Measurements of one frame: map cells (flat indices), heights [m], variances [m^2]."""

    ready: float  # s, when the frame enters the map
    cells: np.ndarray
    heights: np.ndarray
    variances: np.ndarray


@dataclass
class PerceptionStats:
    """Counts since reset (for the docs and the tests)."""

    frames: int = 0
    measurements: int = 0
    occluded: int = 0
    dropped: int = 0
    fill: list = field(default_factory=list)  # share of the window's cells filled per frame


class PerceivedMap:
    """The elevation map (module docstring); a height query ``map(x, y) -> z`` once reset.

    Args:
        truth: the exact height query (the scenario's), which the sensor measures.
        config: the sensor, its errors and the map.
    """

    def __init__(self, truth: HeightQuery, config: PerceptionConfig | None = None) -> None:
        self.config = cfg = PerceptionConfig() if config is None else config
        self.truth = HeightCache(truth, cell=cfg.cell)  # the ground at the cell centres
        n = 2 * round(cfg.extent / cfg.cell) + 1
        self._n = n
        self.height = np.full((n, n), np.nan)  # (iy, ix) fused height [m]
        self.variance = np.full((n, n), np.inf)  # [m^2] at the cell's last update
        self.stamp = np.zeros((n, n))  # s, time of the cell's last update
        self._i0 = self._j0 = 0  # grid index of array row / column 0 (iy0, ix0)
        self.rng = np.random.default_rng(0)
        self.offset = np.zeros(3)  # m, calibration error of this episode
        self.drift = np.zeros(3)  # m, odometry drift now
        self._last_xy: np.ndarray | None = None
        self._queue: deque[_Frame] = deque()
        self._next_frame = 0.0
        self._time = 0.0
        w = round(cfg.window / cfg.cell)
        self._w = w
        self._filled = np.zeros((2 * w + 1, 2 * w + 1))  # window heights the queries read [m]
        self._wi0 = self._wj0 = 0  # grid index of the window's first row / column
        self.update_time = 0.0  # s of wall time of the last update (sensor + fusion)
        self.version = 0  # counts the refills of the query window (the map readers see)
        self.stats = PerceptionStats()
        self._rays = self._ray_offsets()

    # ------------------------------------------------------------------------------------------
    def _ray_offsets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell offsets ``(m, 2)`` (iy, ix) of the annulus ``[min_range, max_range]`` around the
        sensor's cell, their horizontal distances [m] and the ray fractions ``(k,)``."""
        cfg = self.config
        r = math.ceil(cfg.max_range / cfg.cell)
        dj, di = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
        rho = np.hypot(di, dj) * cfg.cell
        keep = (rho >= cfg.min_range) & (rho <= cfg.max_range)
        offsets = np.stack([di[keep], dj[keep]], axis=1)
        fractions = (np.arange(cfg.ray_samples) + 0.5) / cfg.ray_samples
        return offsets, rho[keep], fractions

    def _index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config.cell
        return np.rint(y / c).astype(np.int64), np.rint(x / c).astype(np.int64)

    def reset(self, state: RobotState) -> None:
        """A new episode from ``state`` (base pose, time): clears the map, draws this episode's
        calibration offset (the generator seeded from the start state), knows the ground
        within ``prior_radius`` of the base, and takes a first frame."""
        cfg = self.config
        entropy = np.frombuffer(
            np.concatenate([state.base_pos, state.quat, state.q]).tobytes(), dtype=np.uint32
        )
        self.rng = np.random.default_rng(np.random.SeedSequence(entropy.tolist()))
        self.offset = self.rng.normal(0.0, 1.0, 3) * np.asarray(cfg.offset_std)
        self.drift[:] = 0.0
        self._last_xy = np.asarray(state.base_pos[:2], dtype=float).copy()
        half = self._n // 2
        iy, ix = self._index(np.array(state.base_pos[0]), np.array(state.base_pos[1]))
        self._i0, self._j0 = int(iy) - half, int(ix) - half
        self.height[:] = np.nan
        self.variance[:] = np.inf
        self.stamp[:] = state.time
        self._queue.clear()
        self.stats = PerceptionStats()
        self._time = state.time
        # the ground the robot stands on, as mapped while it stood there (no lag, no occlusion)
        r = math.ceil(cfg.prior_radius / cfg.cell)
        dj, di = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
        near = np.hypot(di, dj) * cfg.cell <= cfg.prior_radius
        cy, cx = int(iy) + di[near], int(ix) + dj[near]
        z = self.truth(cx * cfg.cell, cy * cfg.cell)
        sigma = cfg.noise_std(np.full(z.shape, 0.5))
        self._fuse(cy, cx, z + self.offset[2] + self.rng.normal(0.0, 1.0, z.shape) * sigma,
                   sigma**2, state.time)  # fmt: skip
        self._next_frame = state.time
        self.update(state)

    def update(self, state: RobotState) -> None:
        """Advance to ``state.time``: the drift by the distance the base moved, a frame when
        one is due, the frames whose latency has passed fused, the query window refilled."""
        start = time.perf_counter()
        cfg = self.config
        t = state.time
        self._time = t
        xy = np.asarray(state.base_pos[:2], dtype=float)
        if self._last_xy is not None:
            ds = float(np.hypot(*(xy - self._last_xy)))
            if ds > 0.0:
                self.drift += self.rng.normal(0.0, 1.0, 3) * cfg.drift_std * math.sqrt(ds)
        self._last_xy = xy.copy()
        if t >= self._next_frame - 1e-9:
            self._capture(state)
            self._next_frame += 1.0 / cfg.rate
            if self._next_frame <= t:
                self._next_frame = t + 1.0 / cfg.rate
        fused = False
        while self._queue and self._queue[0].ready <= t + 1e-9:
            frame = self._queue.popleft()
            iy, ix = np.divmod(frame.cells, self._n)
            self._fuse(iy + self._i0, ix + self._j0, frame.heights, frame.variances, frame.ready)
            fused = True
        if fused or not self.stats.fill:
            self._refill(xy)
        self.update_time = time.perf_counter() - start

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Perceived ground height [m] at world ``(x, y)`` (arrays of one shape): the filled
        window read at the robot's drifted position, less its drift in z."""
        c = self.config.cell
        last = 2 * self._w
        if np.ndim(x) == 0 and np.ndim(y) == 0:  # one point (the planner's touchdown check)
            jy = min(max(round((float(y) + self.drift[1]) / c) - self._wi0, 0), last)
            jx = min(max(round((float(x) + self.drift[0]) / c) - self._wj0, 0), last)
            return np.array(self._filled[jy, jx] - self.drift[2])
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        iy = np.rint((y + self.drift[1]) / c).astype(np.int64) - self._wi0
        ix = np.rint((x + self.drift[0]) / c).astype(np.int64) - self._wj0
        iy = np.minimum(np.maximum(iy, 0), last)  # outside the window: its border
        ix = np.minimum(np.maximum(ix, 0), last)
        return self._filled[iy, ix] - self.drift[2]

    # ------------------------------------------------------------------------------------------
    def _capture(self, state: RobotState) -> None:
        """One frame from the pose of ``state``: visible cells, measured with noise, placed with
        the offset and the drift of now, queued until ``latency`` has passed."""
        cfg, stats = self.config, self.stats
        c = cfg.cell
        quat = np.asarray(state.quat, dtype=float)
        base = np.asarray(state.base_pos, dtype=float)
        sensor = base + quat_rotate(quat, np.asarray(cfg.sensor_offset, dtype=float))
        offsets, rho, fractions = self._rays
        sy, sx = self._index(np.array(sensor[0]), np.array(sensor[1]))
        cy, cx = int(sy) + offsets[:, 0], int(sx) + offsets[:, 1]
        px, py = cx * c, cy * c  # cell centres, world
        # the robot's footprint hides the ground under it (base frame rectangle)
        heading = quat_rotate(quat, np.array([1.0, 0.0, 0.0]))[:2]
        hx, hy = heading / max(np.hypot(*heading), 1e-9)
        rx, ry = px - base[0], py - base[1]
        along, across = rx * hx + ry * hy, -rx * hy + ry * hx
        seen = (np.abs(along) > cfg.footprint[0]) | (np.abs(across) > cfg.footprint[1])
        px, py, cy, cx = px[seen], py[seen], cy[seen], cx[seen]
        z = self.truth(px, py)
        # line of sight: the ray from the sensor stays above the ground at its samples
        fx = sensor[0] + fractions[None, :] * (px - sensor[0])[:, None]
        fy = sensor[1] + fractions[None, :] * (py - sensor[1])[:, None]
        ray_z = sensor[2] + fractions[None, :] * (z - sensor[2])[:, None]
        ground = self.truth(fx, fy)
        visible = np.all(ground <= ray_z + 0.5 * c, axis=1)
        stats.occluded += int(np.count_nonzero(~visible))
        # depth discontinuities: cells beside a jump drop out at random
        neighbours = self.truth(
            px[:, None] + c * _NEIGHBOURS[:, 0], py[:, None] + c * _NEIGHBOURS[:, 1]
        )
        edge = np.max(np.abs(neighbours - z[:, None]), axis=1) > cfg.edge_jump
        dropped = edge & (self.rng.random(edge.shape) < cfg.edge_dropout)
        stats.dropped += int(np.count_nonzero(dropped & visible))
        keep = visible & ~dropped
        px, py, z = px[keep], py[keep], z[keep]
        distance = np.sqrt((px - sensor[0]) ** 2 + (py - sensor[1]) ** 2 + (z - sensor[2]) ** 2)
        sigma = cfg.noise_std(distance)
        measured = z + self.offset[2] + self.drift[2] + self.rng.normal(0.0, 1.0, z.shape) * sigma
        shift = self.offset + self.drift  # where the robot's odometry puts what it sees
        my, mx = self._index(px + shift[0], py + shift[1])
        my, mx = my - self._i0, mx - self._j0
        inside = (my >= 0) & (my < self._n) & (mx >= 0) & (mx < self._n)
        cells = my[inside] * self._n + mx[inside]
        frame = _Frame(state.time + cfg.latency, cells, measured[inside], sigma[inside] ** 2)
        self._queue.append(frame)
        stats.frames += 1
        stats.measurements += int(cells.size)

    def _fuse(self, iy: np.ndarray, ix: np.ndarray, z: np.ndarray, var: np.ndarray, t: float):
        """Scalar Kalman update of the cells at grid indices ``(iy, ix)`` with heights ``z`` [m]
        of variances ``var`` [m^2] at time ``t`` [s] (the prior grown by the process noise)."""
        iy, ix = iy - self._i0, ix - self._j0
        inside = (iy >= 0) & (iy < self._n) & (ix >= 0) & (ix < self._n)
        iy, ix, z, var = iy[inside], ix[inside], z[inside], var[inside]
        h = self.height[iy, ix]
        new = ~np.isfinite(h)
        p = np.where(new, 0.0, self.variance[iy, ix])
        p += self.config.process_noise**2 * (t - self.stamp[iy, ix])
        total = p + var
        gain = np.ones_like(p)  # a new cell, or exact prior and measurement: take the measurement
        np.divide(p, total, out=gain, where=~new & (total > 0))
        self.height[iy, ix] = np.where(new, z, h + gain * (z - h))
        self.variance[iy, ix] = np.where(new, var, (1.0 - gain) * p)
        self.stamp[iy, ix] = t

    def _refill(self, xy: np.ndarray) -> None:
        """The query window around the robot at ``xy``: known cells as fused, gaps filled from
        their known neighbours (the higher first), the rest the window's median."""
        cfg = self.config
        w = self._w
        iy, ix = self._index(np.array(xy[0] + self.drift[0]), np.array(xy[1] + self.drift[1]))
        self._wi0, self._wj0 = int(iy) - w, int(ix) - w
        r0, c0 = self._wi0 - self._i0, self._wj0 - self._j0
        window = np.full((2 * w + 1, 2 * w + 1), np.nan)
        rs, cs = max(r0, 0), max(c0, 0)
        re, ce = min(r0 + 2 * w + 1, self._n), min(c0 + 2 * w + 1, self._n)
        if rs < re and cs < ce:
            window[rs - r0 : re - r0, cs - c0 : ce - c0] = self.height[rs:re, cs:ce]
        known = np.isfinite(window)
        self.stats.fill.append(1.0 - float(known.mean()))
        for _ in range(cfg.inpaint_passes):
            if known.all():
                break
            grown = np.full(window.shape, -np.inf)
            grown[1:] = np.fmax(grown[1:], window[:-1])
            grown[:-1] = np.fmax(grown[:-1], window[1:])
            grown[:, 1:] = np.fmax(grown[:, 1:], window[:, :-1])
            grown[:, :-1] = np.fmax(grown[:, :-1], window[:, 1:])
            fill = ~known & np.isfinite(grown)
            window[fill] = grown[fill]
            known |= fill
        if not known.all():
            window[~known] = np.median(window[known]) if known.any() else 0.0
        self._filled = window
        self.version += 1


_NEIGHBOURS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class PerceivedMapController:
    """A controller that reads a :class:`PerceivedMap` of the terrain instead of the exact map.

    ``set_terrain(height)`` (the evaluation passes the scenario's exact query) builds the map
    that measures it; ``reset`` and ``act`` advance the map to the state's time before the inner
    controller's own ``reset`` / ``act``, which reads the map (uncached: it changes). The map's
    simulation is outside the inner controller's tick timing (``map.update_time``).

    Args:
        inner: the controller that reads the map (a ``hybrid``-mode
            :class:`~atros_wbc.baseline.wbc.WholeBodyController`), with ``set_terrain(height,
            cache)``, ``reset``, ``act`` and ``control_dt``.
        config: the sensor, its errors and the map.
    """

    def __init__(self, inner, config: PerceptionConfig | None = None) -> None:
        self.inner = inner
        self.config = PerceptionConfig() if config is None else config
        self.control_dt = inner.control_dt
        self.map: PerceivedMap | None = None

    def set_terrain(self, height: HeightQuery | None) -> None:
        """The ground the sensor measures (None: the inner controller's flat ground)."""
        self.map = None if height is None else PerceivedMap(height, self.config)
        self.inner.set_terrain(self.map, cache=False)

    def reset(self, state: RobotState) -> None:
        if self.map is not None:
            self.map.reset(state)
        self.inner.reset(state)

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        if self.map is not None:
            self.map.update(state)
        return self.inner.act(state, command)

    def __getattr__(self, name: str):
        return getattr(self.inner, name)  # timing, robot, planner, ... of the inner controller
