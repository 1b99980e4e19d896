"""Step planner of the whole-body controller's ``hybrid`` mode: where and when a wheel steps.

The planner reads the terrain through a height query ``height(x, y) -> z`` [m] (world frame;
in simulation the scenario's :meth:`~atros_wbc.sim.heightmap.Terrain.height_at`, i.e. privileged
knowledge of the ground) along each wheel's path and decides, per control tick:

* **drive** while the ground ahead of every wheel is drivable: no height jump larger than
  ``max_roll_rise`` between two probe samples ``probe_step`` apart (a box riser is a jump; a
  20 deg slope or grass is not). Near a riser *up* the speed follows a braking curve that stops
  the tyre ``stop_gap`` before the riser face. Drops (a riser *down*) are rolled off at no more
  than ``descent_speed``.
* **shift** (``shift_time``): the wheel whose tyre stands at a riser is about to lift; the
  centre of mass moves (quintic) toward the centroid of the other three contacts so that it
  lies inside their support triangle during the swing.
* **swing** (``swing_time``): the wheel follows an :class:`EdgeSwing` (lift, carry over the
  edge, set down ``touchdown_margin`` past it on the tread) while the three others roll in
  place; it is back in stance when the swing ends or when it touches the tread.

Then it drives on, or shifts for the next wheel at a riser. The same rules hold backwards
(``direction = -1``): the wheels that lead in the travel direction meet the risers first.
All positions are world frame [m]; the travel direction is ``direction * (cos yaw, sin yaw)``.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from atros_wbc.robot.constants import FRONT_LEGS, NUM_LEGS, WHEEL_RADIUS

HeightQuery = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Ground height [m] at world points ``(x, y)`` (arrays of equal shape)."""


class HeightCache:
    """A height query sampled on a regular grid of ``cell`` [m], tile by tile (``tile`` x
    ``tile`` samples) on first use; a query returns the nearest sample's height.

    The planner probes about 250 points per tick; the scenario's exact query costs about as
    much per call as the rest of the tick, the cache a few tens of microseconds. Box risers stay
    exact jumps; their position is known to ``cell / 2``.

    The sampled tiles lie in one mosaic array, a rectangle of tiles in grid order (tiles not yet
    sampled marked absent), so a query is one gather: sample ``(ix, iy)``, at world
    ``(ix cell, iy cell)``, is ``mosaic[iy - iy0, ix - ix0]``. A query first samples the missing
    tiles of the rectangle of tiles its points span, growing the mosaic when needed. A query
    whose rectangle would take the mosaic past ``max_samples`` (points tens of metres apart,
    or not finite) starts a new mosaic, or reads the exact query at the nearest grid samples
    when its rectangle alone is larger (the same heights, uncached).
    """

    grow = 2
    """Tiles added beyond a query's rectangle on each side the mosaic grows toward (not sampled
    until a query needs them; they save copying the mosaic again a tile later)."""
    max_samples = 1 << 22
    """Largest mosaic [samples] (32 MiB: 1024 tiles of 64 x 64, 20 m x 20 m at 1 cm)."""

    def __init__(self, height: HeightQuery, cell: float = 0.01, tile: int = 64) -> None:
        if not cell > 0 or tile < 1:
            raise ValueError(f"HeightCache needs cell > 0 and tile >= 1, got {cell}, {tile}")
        self.height = height
        self.cell = float(cell)
        self.tile = int(tile)
        self._mosaic = np.empty((0, 0))  # (iy, ix) heights of the tiles in the rectangle [m]
        self._flat = self._mosaic.reshape(-1)  # the same memory, row-major
        self._have = np.zeros((0, 0), dtype=bool)  # (ty, tx): tile sampled
        self._tx0 = self._ty0 = 0  # tile indices of the mosaic's first tile
        self._ntx = self._nty = 0  # mosaic size in tiles
        self._width = 0  # mosaic row length [samples]
        self._complete = (0, -1, 0, -1)  # a tile rectangle known sampled (inclusive; empty)

    @property
    def tiles(self) -> int:
        """Tiles sampled and held."""
        return int(self._have.sum())

    def _sample(self, tx: int, ty: int) -> np.ndarray:
        """Tile ``(tx, ty)``'s heights ``(tile, tile)`` [m], rows along y (the exact query)."""
        n = self.tile
        ix = tx * n + np.arange(n)
        iy = ty * n + np.arange(n)
        gx, gy = np.meshgrid(ix * self.cell, iy * self.cell)  # (iy, ix)
        return np.asarray(self.height(gx, gy), dtype=float)

    def _cover(self, tx_lo: int, tx_hi: int, ty_lo: int, ty_hi: int) -> bool:
        """Make the mosaic hold tiles ``tx_lo..tx_hi`` x ``ty_lo..ty_hi`` (inclusive), all
        sampled; False (nothing done) when that rectangle alone exceeds ``max_samples``."""
        a, b, c, d = self._complete  # the last rectangle found sampled (usually this one)
        if a <= tx_lo and tx_hi <= b and c <= ty_lo and ty_hi <= d:
            return True
        x0, y0 = self._tx0, self._ty0
        if x0 <= tx_lo and tx_hi < x0 + self._ntx and y0 <= ty_lo and ty_hi < y0 + self._nty:
            if self._have[ty_lo - y0 : ty_hi - y0 + 1, tx_lo - x0 : tx_hi - x0 + 1].all():
                self._complete = (tx_lo, tx_hi, ty_lo, ty_hi)
                return True
        elif not self._grow(tx_lo, tx_hi, ty_lo, ty_hi):
            return False
        n, x0, y0 = self.tile, self._tx0, self._ty0
        for ty in range(ty_lo, ty_hi + 1):
            for tx in range(tx_lo, tx_hi + 1):
                if not self._have[ty - y0, tx - x0]:
                    r, c = (ty - y0) * n, (tx - x0) * n
                    self._mosaic[r : r + n, c : c + n] = self._sample(tx, ty)
                    self._have[ty - y0, tx - x0] = True
        self._complete = (tx_lo, tx_hi, ty_lo, ty_hi)
        return True

    def _grow(self, tx_lo: int, tx_hi: int, ty_lo: int, ty_hi: int) -> bool:
        """A larger mosaic covering the old one and the tile rectangle (inclusive), ``grow``
        tiles more on each side it grows toward; only the rectangle when that would exceed
        ``max_samples`` (the old tiles dropped); False when the rectangle alone does."""
        n, g = self.tile, self.grow
        x0, x1, y0, y1 = tx_lo, tx_hi + 1, ty_lo, ty_hi + 1
        if (x1 - x0) * (y1 - y0) * n * n > self.max_samples:
            return False
        keep = self._ntx > 0
        if keep:
            ox0, ox1 = self._tx0, self._tx0 + self._ntx
            oy0, oy1 = self._ty0, self._ty0 + self._nty
            gx0 = min(ox0, tx_lo - g) if tx_lo < ox0 else ox0
            gx1 = max(ox1, tx_hi + 1 + g) if tx_hi >= ox1 else ox1
            gy0 = min(oy0, ty_lo - g) if ty_lo < oy0 else oy0
            gy1 = max(oy1, ty_hi + 1 + g) if ty_hi >= oy1 else oy1
            keep = (gx1 - gx0) * (gy1 - gy0) * n * n <= self.max_samples
            if keep:
                x0, x1, y0, y1 = gx0, gx1, gy0, gy1
        mosaic = np.full(((y1 - y0) * n, (x1 - x0) * n), np.nan)
        have = np.zeros((y1 - y0, x1 - x0), dtype=bool)
        if keep:
            ty, tx = self._ty0 - y0, self._tx0 - x0
            rows, cols = self._mosaic.shape
            mosaic[ty * n : ty * n + rows, tx * n : tx * n + cols] = self._mosaic
            have[ty : ty + self._nty, tx : tx + self._ntx] = self._have
        self._mosaic, self._have, self._flat = mosaic, have, mosaic.reshape(-1)
        self._tx0, self._ty0 = x0, y0
        self._ntx, self._nty = x1 - x0, y1 - y0
        self._width = mosaic.shape[1]
        self._complete = (0, -1, 0, -1)
        return True

    def prefill(self, x: float, y: float, radius: float) -> None:
        """Sample every tile within ``radius`` [m] of world ``(x, y)`` now."""
        span = self.tile * self.cell
        self._cover(
            int(np.floor((x - radius) / span)),
            int(np.floor((x + radius) / span)),
            int(np.floor((y - radius) / span)),
            int(np.floor((y + radius) / span)),
        )

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if x.shape != y.shape:
            x, y = np.broadcast_arrays(x, y)
        n = self.tile
        if x.ndim == 0 and math.isfinite(x) and math.isfinite(y):  # one point: Python ints
            jx = round(float(x) / self.cell)  # half to even, as np.rint
            jy = round(float(y) / self.cell)
            if self._cover(jx // n, jx // n, jy // n, jy // n):
                return np.array(self._flat[(jy - self._ty0 * n) * self._width + jx - self._tx0 * n])
        if x.size == 0:
            return np.empty(x.shape)
        ix = np.rint(x / self.cell).astype(np.int64)
        iy = np.rint(y / self.cell).astype(np.int64)
        lo, hi = np.minimum.reduce, np.maximum.reduce  # the ufuncs: ndarray.min's values, cheaper
        if not self._cover(
            int(lo(ix, None)) // n,
            int(hi(ix, None)) // n,
            int(lo(iy, None)) // n,
            int(hi(iy, None)) // n,
        ):
            return np.asarray(self.height(ix * self.cell, iy * self.cell), dtype=float)
        iy -= self._ty0 * n  # the flat mosaic index, in place: (iy - iy0) width + ix - ix0
        iy *= self._width
        iy += ix
        iy -= self._tx0 * n
        return self._flat[iy]


@dataclass(frozen=True)
class StepPlannerConfig:
    """Thresholds and timing of the step planner (SI units)."""

    max_roll_rise: float = 0.03  # m: a height jump a wheel rolls over (larger: an edge)
    probe_length: float = 0.6  # m probed ahead of each contact point
    probe_step: float = 0.01  # m between probe samples
    stop_gap: float = 0.03  # m between tyre and riser face where the wheel stops
    trigger_tolerance: float = 0.015  # m: a step starts within this of the stop point
    braking: float = 0.8  # m/s^2, deceleration of the braking curve toward a stop point
    stop_speed: float = 0.08  # m/s: a step starts only below this forward speed
    descent_speed: float = 0.4  # m/s: speed cap while a drop is within the probe
    touchdown_margin: float = 0.08  # m: the contact lands this far past the edge
    clearance: float = 0.05  # m the tyre's bottom clears the edge by
    touchdown_depth: float = 0.01  # m: the swing ends this far below the tread
    touchdown_detect: float = 0.004  # m: closer than this to the tread counts as touchdown
    shift_time: float = 0.2  # s
    max_shift_time: float = 0.7  # s: the swing starts then even without the support margin
    support_margin: float = 0.025  # m the CoM must lie inside the support triangle to lift
    swing_time: float = 0.35  # s
    support_fraction: float = 1.0  # of the way from the CoM to the support-triangle centroid
    pitch_gain: float = 1.0  # base pitch reference per radian of terrain slope under the wheels
    pitch_filter: float = 0.4  # s, time constant of the pitch reference
    level_pitch: float = 0.05  # rad: below this pitch reference (and no edge) it drives as usual
    stair_hold: float = 1.5  # s the stair mode lasts after the last edge or pitch
    wheel_radius: float = WHEEL_RADIUS  # m

    def __post_init__(self) -> None:
        for name in ("max_roll_rise", "probe_length", "probe_step", "shift_time", "swing_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"StepPlannerConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.support_fraction <= 1.0:
            raise ValueError(
                f"StepPlannerConfig.support_fraction must be in [0, 1], got {self.support_fraction}"
            )


@dataclass(frozen=True)
class Edge:
    """The first height jump along a probe: ``distance`` [m] from the contact point along the
    travel direction (inf: none within the probe), ``rise`` [m] (> 0 up, < 0 down) and the
    ground height ``level`` [m] just past it."""

    distance: float
    rise: float
    level: float
    ground: float = 0.0  # ground height at the contact point [m]

    @property
    def up(self) -> bool:
        return math.isfinite(self.distance) and self.rise > 0

    @property
    def down(self) -> bool:
        return math.isfinite(self.distance) and self.rise < 0


def probe_edges(
    height: HeightQuery,
    contacts_xy: np.ndarray,
    direction_xy: np.ndarray,
    length: float,
    step: float,
    threshold: float,
) -> list[Edge]:
    """The first edge ahead of each contact point ``contacts_xy (n, 2)`` along the unit
    ``direction_xy (2,)``: a jump of more than ``threshold`` [m] between probe samples ``step``
    apart within ``length`` [m]. The edge lies between the two samples (its distance is their
    midpoint); its ``level`` is the height two samples past the jump."""
    s = _probe_samples(length, step)
    x = contacts_xy[:, 0:1] + s * direction_xy[0]  # (n, m) sample points, world [m]
    y = contacts_xy[:, 1:2] + s * direction_xy[1]
    z = np.asarray(height(x, y), dtype=float)  # (n, m)
    jump = z[:, 1:] - z[:, :-1]  # (n, m - 1), np.diff's values
    hit = np.abs(jump, out=jump) > threshold
    first = hit.argmax(axis=1).tolist()  # the first jump (0 where there is none)
    last = z.shape[1] - 1
    edges = []
    for i, k in enumerate(first):  # a few points: Python floats (z.item), not index arrays
        ground = z.item(i, 0)
        if hit.item(i, k):
            level = z.item(i, min(k + 2, last))
            edges.append(Edge(s.item(k) + 0.5 * step, level - z.item(i, k), level, ground))
        else:
            edges.append(Edge(math.inf, 0.0, ground, ground))
    return edges


@functools.lru_cache(maxsize=8)
def _probe_samples(length: float, step: float) -> np.ndarray:
    """Distances [m] of the probe samples along the path, ``0, step, ... <= length``
    (read-only: one array per ``(length, step)``, shared between calls)."""
    s = np.arange(0.0, length + step, step)
    s.flags.writeable = False
    return s


def _quintic(u: float) -> tuple[float, float, float]:
    """Smooth step 0 -> 1 over ``u`` in [0, 1] (clipped): value, d/du, d2/du2 (Python floats:
    the same IEEE operations as on NumPy scalars, without their overhead)."""
    u = min(max(u, 0.0), 1.0)
    return (
        u**3 * (10 - 15 * u + 6 * u * u),
        30 * u * u * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


def _window(tau: float, a: float, b: float) -> tuple[float, float, float]:
    """Quintic step over ``tau`` in ``[a, b]`` of a unit interval: value, d/dtau, d2/dtau2."""
    v, d, dd = _quintic((tau - a) / (b - a))
    return v, d / (b - a), dd / (b - a) ** 2


@dataclass(frozen=True)
class EdgeSwing:
    """A wheel-centre trajectory over an edge, ``duration`` [s] long (world frame).

    Three overlapping quintics in normalized time ``tau``: the hub rises from ``start`` to
    ``top_z`` over ``tau`` in ``[0, lift_end]``, moves horizontally from ``start`` to ``end``
    over ``[carry_start, carry_end]`` and descends to ``end`` over ``[carry_end, 1]``. With
    ``carry_start`` after most of the lift, the tyre climbs nearly vertically in front of the
    riser and is set down only after it has passed the edge.
    """

    start: np.ndarray  # (3,) hub at lift-off [m]
    end: np.ndarray  # (3,) hub at touchdown [m]
    top_z: float  # hub height over the edge [m]
    duration: float  # s
    lift_end: float = 0.4
    carry_start: float = 0.35
    carry_end: float = 0.8

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hub position, velocity and acceleration (3,) at ``t`` [s] after lift-off."""
        tau = min(max(t / self.duration, 0.0), 1.0)
        T = self.duration
        delta = self.end - self.start
        h, dh, ddh = _window(tau, self.carry_start, self.carry_end)
        up, dup, ddup = _window(tau, 0.0, self.lift_end)
        dn, ddn, dddn = _window(tau, self.carry_end, 1.0)
        rise, drop = self.top_z - self.start[2], self.top_z - self.end[2]
        pos = self.start + delta * h
        vel = delta * dh / T
        acc = delta * ddh / T**2
        pos[2] = self.start[2] + rise * up - drop * dn
        vel[2] = (rise * dup - drop * ddn) / T
        acc[2] = (rise * ddup - drop * dddn) / T**2
        return pos, vel, acc


PLANNER_PHASES: tuple[str, ...] = ("drive", "shift", "swing")
"""The step planner's phases (module docstring), in :attr:`StepPlan.phase`."""


@dataclass
class StepPlan:
    """What the QP tracks this tick (world frame unless stated)."""

    stance: np.ndarray = field(default_factory=lambda: np.ones(NUM_LEGS, dtype=bool))
    speed: float = 0.0  # signed body-frame forward speed command after the braking curve [m/s]
    com_target: np.ndarray | None = None  # (2,) CoM x-y target [m]; None: velocity control
    com_vel: np.ndarray = field(default_factory=lambda: np.zeros(2))  # its rate [m/s]
    com_acc: np.ndarray = field(default_factory=lambda: np.zeros(2))  # [m/s^2]
    swing_pos: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))
    swing_vel: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))
    swing_acc: np.ndarray = field(default_factory=lambda: np.zeros((NUM_LEGS, 3)))
    pitch: float = 0.0  # base pitch reference about the heading-frame y axis [rad]
    near_edge: bool = False  # an edge is within the probe (no skid steering then)
    phase: str = "drive"  # one of PLANNER_PHASES
    leg: int = -1  # the wheel that shifts or swings


class StepPlanner:
    """The phase machine of the module docstring (one instance per controller).

    Args:
        config: thresholds and timing.
        height: the terrain height query (world frame); ``None``: flat ground at z = 0.
    """

    def __init__(self, config: StepPlannerConfig | None = None, height: HeightQuery | None = None):
        self.config = StepPlannerConfig() if config is None else config
        self.height: HeightQuery = height if height is not None else _flat
        self.plan = StepPlan()
        self.edges: list[Edge] = []
        self.steps = 0  # swings started since reset
        self.reset()

    def reset(self) -> None:
        self.plan = StepPlan()
        self._phase_t0 = 0.0
        self._com_start = np.zeros(2)
        self._com_goal = np.zeros(2)
        self._swing: EdgeSwing | None = None
        self._pitch = 0.0
        self._last_t: float | None = None
        self._edge_t = -np.inf
        self.steps = 0

    # ------------------------------------------------------------------------------------------
    def update(
        self,
        t: float,
        hub_pos: np.ndarray,
        contact_pos: np.ndarray,
        com: np.ndarray,
        hub_vel: np.ndarray,
        yaw: float,
        speed_cmd: float,
        lead: np.ndarray | None = None,
        recentre_rate: float = 0.0,
        home: np.ndarray | None = None,
    ) -> StepPlan:
        """The plan at time ``t`` [s]: wheel hubs and contact points ``(4, 3)``, the centre of
        mass ``(3,)``, the hub velocities ``(4, 3)`` [m/s], the base yaw [rad] and the commanded
        signed forward speed [m/s] (its sign is the travel direction).

        ``lead (4,)`` [m]: how far each hub is ahead of its nominal place under the hip along
        the travel direction, and ``recentre_rate`` [1/s] the rate at which the controller rolls
        it back (hub speed relative to the base ``-recentre_rate * lead``). A wheel's ground
        speed is then the base speed minus ``recentre_rate * lead``, so the base may move
        faster than the braking curve of a wheel that lags behind the base: the base catches
        up with wheels that have stepped ahead while the wheel at a riser stays put.
        ``home (4, 2)`` [m]: the hubs' nominal x-y places under the hips (world); a swing
        lands on the line through its wheel's home along the travel direction, which undoes
        the legs' sideways twist (None: straight ahead of the lift-off point)."""
        cfg, plan = self.config, self.plan
        r = cfg.wheel_radius
        direction = 1.0 if speed_cmd >= 0 else -1.0
        heading = np.array([np.cos(yaw), np.sin(yaw)])
        u = direction * heading
        self.edges = edges = probe_edges(
            self.height, contact_pos[:, :2], u, cfg.probe_length, cfg.probe_step, cfg.max_roll_rise
        )
        plan.near_edge = any(math.isfinite(e.distance) for e in edges)
        self._update_pitch(t, contact_pos, heading)
        plan.pitch = self._pitch
        plan.near_edge |= abs(self._pitch) > cfg.level_pitch  # stair mode until level again
        if plan.near_edge:
            self._edge_t = t
        elif t - self._edge_t < cfg.stair_hold:  # and a while longer (legs back under the hips)
            plan.near_edge = True
        elapsed = t - self._phase_t0
        if plan.phase == "swing":
            leg = plan.leg
            pos, vel, acc = self._swing.sample(elapsed)
            plan.swing_pos[leg], plan.swing_vel[leg], plan.swing_acc[leg] = pos, vel, acc
            ground = float(self.height(hub_pos[leg, 0], hub_pos[leg, 1]))
            landed = elapsed > 0.85 * cfg.swing_time and (
                hub_pos[leg, 2] - r - ground < cfg.touchdown_detect
            )
            if landed or elapsed >= cfg.swing_time:
                plan.stance[leg] = True
                self._start_drive(t)
            else:
                self._hold_com(plan)
                plan.speed = 0.0
                return plan
        if plan.phase == "shift":
            plan.speed = 0.0
            others = contact_pos[_OTHER_LEGS[plan.leg], :2]
            inside = support_margin(com[:2], others) >= cfg.support_margin
            if (elapsed >= cfg.shift_time and inside) or elapsed >= cfg.max_shift_time:
                self._start_swing(t, plan.leg, hub_pos, contact_pos, edges[plan.leg], u, home)
                return plan
            self._follow_shift(elapsed)
            return plan
        # drive: brake toward the stop point in front of the nearest riser up, or step there
        stop = r + cfg.stop_gap
        lead = [0.0] * NUM_LEGS if lead is None else np.asarray(lead, dtype=float).tolist()
        ups = [(e.distance - stop, i) for i, e in enumerate(edges) if e.up]
        speed = abs(speed_cmd)
        if any(e.down for e in edges):
            speed = min(speed, cfg.descent_speed)
        for gap, i in ups:  # wheel i's ground speed (base speed - rate * lead) on its curve
            allowed = math.sqrt(2.0 * cfg.braking * max(gap, 0.0)) + recentre_rate * lead[i]
            speed = min(speed, max(allowed, 0.0))
        if ups:
            gap, leg = min(ups)
            wheel_speed = float(hub_vel[leg, :2] @ u)
            if gap < cfg.trigger_tolerance and abs(wheel_speed) < cfg.stop_speed:
                self._start_shift(t, leg, contact_pos, com)
                plan.speed = 0.0
                return plan
        plan.speed = direction * speed
        plan.com_target = None
        return plan

    # ------------------------------------------------------------------------------------------
    def _start_drive(self, t: float) -> None:
        self.plan.phase, self.plan.leg = "drive", -1
        self.plan.com_target = None
        self._phase_t0 = t

    def _start_shift(self, t: float, leg: int, contact_pos: np.ndarray, com: np.ndarray) -> None:
        plan = self.plan
        plan.phase, plan.leg = "shift", leg
        self._phase_t0 = t
        others = contact_pos[_OTHER_LEGS[leg], :2]
        self._com_start = com[:2].copy()
        self._com_goal = com[:2] + self.config.support_fraction * (others.mean(0) - com[:2])
        self._follow_shift(0.0)

    def _follow_shift(self, elapsed: float) -> None:
        v, dv, ddv = _window(elapsed / self.config.shift_time, 0.0, 1.0)
        T = self.config.shift_time
        delta = self._com_goal - self._com_start
        plan = self.plan
        plan.com_target = self._com_start + delta * v
        plan.com_vel = delta * dv / T
        plan.com_acc = delta * ddv / T**2

    def _hold_com(self, plan: StepPlan) -> None:
        plan.com_target = self._com_goal.copy()
        plan.com_vel = np.zeros(2)
        plan.com_acc = np.zeros(2)

    def _start_swing(
        self,
        t: float,
        leg: int,
        hub_pos: np.ndarray,
        contact_pos: np.ndarray,
        edge: Edge,
        u: np.ndarray,
        home: np.ndarray | None,
    ) -> None:
        cfg, plan = self.config, self.plan
        r = cfg.wheel_radius
        plan.phase = "swing"
        self._phase_t0 = t
        self.steps += 1
        if not edge.up:  # the edge moved out of the probe (should not happen): land in place
            edge = Edge(r + cfg.stop_gap, 0.0, float(contact_pos[leg, 2]))
        lateral = None if home is None else home[leg]
        self._swing = swing_over_edge(hub_pos[leg], contact_pos[leg], edge, u, cfg, lateral)
        plan.stance[leg] = False
        self._hold_com(plan)
        pos, vel, acc = self._swing.sample(0.0)
        plan.swing_pos[leg], plan.swing_vel[leg], plan.swing_acc[leg] = pos, vel, acc

    def _update_pitch(self, t: float, contact_pos: np.ndarray, heading: np.ndarray) -> None:
        """Low-pass filtered ``-pitch_gain * slope`` of the ground under the front and rear
        contact points (heading frame; the probes' first samples), 0 unless the wheels stand on
        levels more than ``max_roll_rise`` apart or an edge is within the probe (stairs only;
        the drive on other ground is unchanged). ``heading (2,)``: the base x axis' world x-y
        direction ``(cos yaw, sin yaw)``."""
        cfg = self.config
        ground = [e.ground for e in self.edges]
        x = (contact_pos[:, :2] @ heading).tolist()
        front, rear = pair_means(ground)
        x_front, x_rear = pair_means(x)
        dx = x_front - x_rear
        target = 0.0
        if self.plan.near_edge or abs(front - rear) > cfg.max_roll_rise:
            target = -cfg.pitch_gain * float(np.arctan2(front - rear, max(dx, 1e-3)))
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        alpha = dt / (cfg.pitch_filter + dt) if dt > 0 else 0.0
        self._pitch += alpha * (target - self._pitch)


_FRONT = tuple(np.flatnonzero(FRONT_LEGS).tolist())
_REAR = tuple(np.flatnonzero(~FRONT_LEGS).tolist())
_OTHER_LEGS = tuple(np.array([j for j in range(NUM_LEGS) if j != i]) for i in range(NUM_LEGS))
"""Per leg, the indices of the other legs in order (the support polygon while it swings)."""


def pair_means(values: list[float]) -> tuple[float, float]:
    """Means of a per-leg list over the front and the rear legs (Python floats; the same
    sums, from -0.0, and division as ``np.mean`` of the masked arrays)."""
    front = rear = -0.0
    for i in _FRONT:
        front += values[i]
    for i in _REAR:
        rear += values[i]
    return front / len(_FRONT), rear / len(_REAR)


def support_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance [m] of ``point (2,)`` inside the convex ``polygon (n, 2)`` (any vertex
    order): the smallest distance to its edges, negative outside.

    A triangle (the support of three wheels, every tick of a support shift) is computed in
    Python floats with the same operations per edge as the general path
    (:func:`_polygon_margin`), so the result is the same to the bit; degenerate or non-finite
    triangles and other polygons take the general path."""
    if len(polygon) == 3:
        (x0, y0), (x1, y1), (x2, y2) = polygon.tolist()
        px, py = point.tolist()
        orient = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)  # > 0: counter-clockwise
        if math.isfinite(orient) and orient != 0 and math.isfinite(px) and math.isfinite(py):
            if orient > 0:
                ring = ((x0, y0), (x1, y1), (x2, y2), (x0, y0))
            else:
                ring = ((x0, y0), (x2, y2), (x1, y1), (x0, y0))
            margin = math.inf
            for (ax, ay), (bx, by) in itertools.pairwise(ring):
                nx, ny = by - ay, -(bx - ax)  # outward normal of edge a -> b
                norm = math.sqrt(nx * nx + ny * ny)
                margin = min(margin, (ax - px) * (nx / norm) + (ay - py) * (ny / norm))
            return margin
    return _polygon_margin(point, polygon)


def _polygon_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """:func:`support_margin` of any convex polygon: its vertices sorted counter-clockwise by
    their angle about the centroid, the distances to the edges' lines along their outward unit
    normals."""
    centre = polygon.mean(0)
    angles = np.arctan2(polygon[:, 1] - centre[1], polygon[:, 0] - centre[0])
    ccw = polygon[np.argsort(angles)]
    n = len(ccw)
    edges = ccw[_next_vertex(n)] - ccw
    normals = np.empty_like(edges)  # outward for a ccw polygon: (e_y, -e_x) / |e|
    normals[:, 0] = edges[:, 1]
    normals[:, 1] = -edges[:, 0]
    normals /= np.sqrt(normals[:, 0:1] * normals[:, 0:1] + normals[:, 1:2] * normals[:, 1:2])
    return float(np.min(np.einsum("ij,ij->i", ccw - point, normals)))


@functools.lru_cache(maxsize=8)
def _next_vertex(n: int) -> np.ndarray:
    """``1, 2, ..., n - 1, 0``: each vertex's successor (read-only, shared)."""
    order = np.roll(np.arange(n), -1)
    order.flags.writeable = False
    return order


def swing_over_edge(
    hub: np.ndarray,
    contact: np.ndarray,
    edge: Edge,
    u: np.ndarray,
    cfg: StepPlannerConfig,
    lateral: np.ndarray | None = None,
    max_side_step: float = 0.05,
) -> EdgeSwing:
    """The :class:`EdgeSwing` of a wheel whose hub is ``hub (3,)`` and contact point
    ``contact (3,)`` with ``edge`` ahead along the unit ``u (2,)``: over the edge with the tyre
    ``clearance`` above it, down to ``touchdown_margin`` past it, ``touchdown_depth`` below
    the tread. ``lateral (2,)``: a point on the line (along ``u``) to land on, at most
    ``max_side_step`` [m] sideways from the lift-off point (None: straight ahead)."""
    r = cfg.wheel_radius
    end = hub.copy()  # sideways: the hub's own line (a cambered wheel's contact is off it)
    end[:2] += ((contact[:2] - hub[:2]) @ u + edge.distance + cfg.touchdown_margin) * u
    if lateral is not None:
        side = np.array([-u[1], u[0]])
        shift = float(np.clip((lateral - hub[:2]) @ side, -max_side_step, max_side_step))
        end[:2] += shift * side
    end[2] = edge.level + r - cfg.touchdown_depth
    top = max(edge.level, contact[2]) + r + cfg.clearance
    return EdgeSwing(hub.copy(), end, top, cfg.swing_time)


def _flat(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)
