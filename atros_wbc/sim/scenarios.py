"""Named evaluation scenarios: a terrain, a start pose, a velocity command and a goal.

Every scenario is deterministic by seed (only the grass texture is random) and runs along +x
world (world frame: x forward, y left, z up; metres, radians, seconds). The robot starts at
world ``(0, 0)`` on level ground at z = 0, heading ``start_yaw``, and succeeds when its base x
reaches ``goal_x`` within ``duration`` without a fall. ``segments`` name world-x intervals of
the course (for per-segment energy and speed), split at the terrain's geometric features.

Map extent: 3 m behind the start, 3 m past the goal and 4 m each side of the path (y = 0), at
the training grid's 5 cm resolution. Stairs and ramps are straight bands
:data:`FEATURE_WIDTH` wide across the path (|y| <= 2 m); beside them the ground stays at the
approach level (z = 0), so a robot drifting more than 2 m sideways meets a side drop, as on an
outdoor staircase without walls. Stairs are box geoms (:class:`StairGeometry`: exactly
vertical risers, flat treads); grass and the ramps are height fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from atros_wbc.sim.boxes import Boxes
from atros_wbc.sim.heightmap import HeightMap, Terrain
from atros_wbc.sim.terrain_tiles import BOX_SKIRT, TerrainConfig
from atros_wbc.sim.terrain_tiles import grass_terrain as _grass_terrain
from atros_wbc.sim.terrain_types import CONTACT_PROFILES, ContactProfile

SCENARIO_NAMES: tuple[str, ...] = (
    "flat",
    "grass",
    "stairs",
    "stairs_backward",
    "stairs_down",
    "slope",
    "turn",
)

RESOLUTION = 0.05
"""Height-map sample spacing of every scenario [m] (as the training grid)."""
MAP_BEHIND = 3.0
"""Map length behind the start [m]."""
MAP_AHEAD = 3.0
"""Map length past the goal [m]."""
MAP_HALF_WIDTH = 4.0
"""Map extent each side of the path (y = 0) [m]."""
FEATURE_WIDTH = 4.0
"""Width in y of the staircase and ramps, centred on the path [m]."""
RAMP_TIME = 1.0
"""Duration of the linear command ramp-up from 0 at t = 0 [s]."""
START_OFFSET_RAD = 0.03
"""Uniform leg-joint offset [rad] and heading offset [rad] of a scenario's start: the robot
stands still at the default pose (the start of every evaluation path: compare.py, the batched
evaluation); training starts are far rougher (``RandomizationConfig.init_*``)."""

HEADING_GAIN = 1.0
"""Yaw-rate command per radian of heading error [1/s] (the course's heading hold)."""
HEADING_MAX_RATE = 0.5
"""Largest heading-hold yaw-rate command [rad/s]."""
DURATION_FACTOR = 1.5
"""Time allowed per metre, relative to driving the course at the commanded speed."""

FLAT_LENGTH = 15.0
"""Start-to-goal distance of ``flat`` and ``grass`` [m]."""
GRASS_DIFFICULTY = 0.7
"""Difficulty of the grass generator along the ``grass`` course."""
GRASS_PAD = 0.75
"""Half side of the level square kept around the start on grass [m]."""
GRASS_BLEND = 1.0
"""Distance over which the start pad blends into the grass [m]."""

STAIR_RISER = 0.13
"""Default riser height of the stair scenarios [m] (outdoor steps)."""
STAIR_TREAD = 0.30
"""Default tread depth of the stair scenarios [m]."""
STAIR_STEPS = 5
"""Default steps up, and again steps down, of the stair scenarios."""
RISER_RANGE = (0.01, 0.30)
"""Riser heights a stair scenario accepts [m] (a 30 cm riser is over the Go2W's knee)."""
TREAD_RANGE = (0.15, 1.5)
"""Tread depths a stair scenario accepts [m] (the Go2W is 0.7 m long)."""
STEPS_RANGE = (1, 20)
"""Numbers of steps a stair scenario accepts."""


@dataclass(frozen=True)
class StairGeometry:
    """A straight flight: ``steps`` vertical risers of ``riser`` [m], ``tread`` [m] apart."""

    riser: float = STAIR_RISER
    tread: float = STAIR_TREAD
    steps: int = STAIR_STEPS

    def __post_init__(self) -> None:
        lo, hi = RISER_RANGE
        if not (np.isfinite(self.riser) and lo <= self.riser <= hi):
            raise ValueError(f"riser must be in [{lo}, {hi}] m, got {self.riser}")
        lo, hi = TREAD_RANGE
        if not (np.isfinite(self.tread) and lo <= self.tread <= hi):
            raise ValueError(f"tread must be in [{lo}, {hi}] m, got {self.tread}")
        lo, hi = STEPS_RANGE
        if (
            isinstance(self.steps, bool)
            or not isinstance(self.steps, (int, np.integer))
            or not lo <= self.steps <= hi
        ):
            raise ValueError(f"steps must be an integer in [{lo}, {hi}], got {self.steps!r}")

    def risers_from(self, first_x: float) -> np.ndarray:
        """World x [m] of the risers when the first stands at ``first_x`` [m]."""
        return first_x + self.tread * np.arange(self.steps)


STAIR_SCENARIOS: tuple[str, ...] = ("stairs", "stairs_backward", "stairs_down")
"""The scenarios a :class:`StairGeometry` shapes."""
APPROACH = 2.0
"""Level approach from the start to the first feature [m]."""
LANDING = 2.0
"""Length of the stair landing and of the ramp plateau [m]."""
RUNOUT = 2.0
"""Level run-out from the last feature to the goal [m]."""
SLOPE_DEG = 20.0
"""Ramp angle of the ``slope`` scenario [deg]."""
SLOPE_RUN = 2.0
"""Horizontal length of each ramp of the ``slope`` scenario [m]."""
TURN_HEADINGS: tuple[tuple[float, float], ...] = (
    (2.0, np.pi / 4),
    (5.0, -np.pi / 4),
    (11.0, np.pi / 4),
    (17.0, 0.0),
)
"""The ``turn`` scenario's heading changes: (path travelled [m], new held heading [rad]): a
weave of 90 deg turns left and right across +x, then straight on to the goal."""
TURN_MAX_RATE = 1.0
"""Largest yaw-rate command of the ``turn`` scenario [rad/s] (the training's initial range)."""

DEFAULT_SPEEDS: dict[str, float] = {
    "flat": 1.0,
    "grass": 1.0,
    "stairs": 0.5,
    "stairs_backward": 0.5,
    "stairs_down": 0.5,
    "slope": 0.7,
    "turn": 1.0,
}
"""Default travel speed toward +x world of each scenario [m/s]."""


def heading_rate(target_yaw, yaw, max_rate: float) -> np.ndarray:
    """Yaw-rate command [rad/s] that turns the base's ``yaw`` toward ``target_yaw`` [rad]:
    ``clip(HEADING_GAIN * wrap(target_yaw - yaw), +-max_rate)`` (legged_gym's heading command;
    the scenarios' heading hold and the training's heading commands)."""
    error = np.angle(np.exp(1j * (np.asarray(target_yaw, float) - np.asarray(yaw, float))))
    return np.clip(HEADING_GAIN * error, -max_rate, max_rate)


@dataclass(frozen=True, eq=False)
class Scenario:
    """One evaluation run: ground, start pose, velocity-command schedule and success rule.

    The command is ``(speed * min(t / ramp, 1), 0, 0)`` in the body frame (vx [m/s],
    vy [m/s], yaw rate [rad/s]), zero for ``t < 0``. ``speed`` is the signed body-frame vx; it is
    negative when the robot drives backward (``start_yaw = pi``) so the base still moves toward
    +x world. Equality compares every field, the terrain by value.
    """

    name: str
    terrain: Terrain
    terrain_type: str
    """Key into CONTACT_PROFILES for the ground contact."""
    start_xy: tuple[float, float]
    """World (x, y) of the base at the start [m]."""
    start_yaw: float
    """Heading of the base at the start [rad] (0 faces +x)."""
    duration: float
    """Time limit [s]."""
    goal_x: float
    """World x the base must reach [m]."""
    segments: dict[str, tuple[float, float]]
    """Named world-x intervals ``(x_start, x_end)`` [m] of the course, in driving order."""
    speed: float
    """Commanded body-frame vx after the ramp [m/s] (signed)."""
    ramp: float = RAMP_TIME
    """Duration of the linear ramp-up of the command from 0 [s]."""
    headings: tuple[tuple[float, float], ...] = ()
    """Changes of the held heading: ``(time [s], heading [rad])`` in time order; before the
    first the course heading is ``start_yaw``."""
    max_yaw_rate: float = HEADING_MAX_RATE
    """Largest yaw-rate command of the heading hold [rad/s]."""

    def __post_init__(self) -> None:
        if self.terrain_type not in CONTACT_PROFILES:
            valid = ", ".join(CONTACT_PROFILES)
            raise ValueError(f"unknown terrain_type {self.terrain_type!r}; valid: {valid}")
        if not self.duration > 0.0:
            raise ValueError(f"duration must be positive, got {self.duration}")
        if not self.ramp >= 0.0:
            raise ValueError(f"ramp must be >= 0, got {self.ramp}")
        if not self.max_yaw_rate > 0.0:
            raise ValueError(f"max_yaw_rate must be positive, got {self.max_yaw_rate}")
        times = [t for t, _ in self.headings]
        if times != sorted(times):
            raise ValueError(f"headings must be in time order, got times {times}")
        x_min, x_max, _, _ = self.terrain.extent
        if not x_min < self.goal_x < x_max:
            raise ValueError(f"goal_x {self.goal_x} outside the map x range [{x_min}, {x_max}]")

    @property
    def contact_profile(self) -> ContactProfile:
        """Ground contact parameters of this scenario."""
        return CONTACT_PROFILES[self.terrain_type]

    @property
    def start_height(self) -> float:
        """Ground height under the start point [m]."""
        return float(self.terrain.height_at(*self.start_xy))

    def command(self, t: np.ndarray, yaw: np.ndarray | None = None) -> np.ndarray:
        """Commanded body-frame velocity ``(..., 3)`` = (vx [m/s], vy [m/s], yaw rate [rad/s])
        at times ``t`` [s] (any shape).

        With the base's world ``yaw`` [rad] (same shape as ``t``) the yaw rate holds the course
        heading, as an operator steers: ``clip(HEADING_GAIN * wrap(heading(t) - yaw),
        +-max_yaw_rate)`` (legged_gym's heading command), ``heading(t)`` being ``start_yaw`` and
        then each of ``headings`` from its time on. Without ``yaw`` the yaw rate is 0 and heading
        errors accumulate into a sideways drift off a long course.
        """
        t = np.asarray(t, dtype=float)
        if self.ramp > 0.0:
            scale = np.clip(t / self.ramp, 0.0, 1.0)
        else:
            scale = (t >= 0.0).astype(float)
        out = np.zeros((*t.shape, 3))
        out[..., 0] = self.speed * scale
        if yaw is not None:
            out[..., 2] = heading_rate(self.heading(t), yaw, self.max_yaw_rate)
        return out

    def heading(self, t: np.ndarray) -> np.ndarray:
        """The course heading held at times ``t`` [s] (any shape) [rad], world yaw."""
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.start_yaw)
        for time, yaw in self.headings:
            out = np.where(t >= time, yaw, out)
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        same_map = self.terrain.equals(other.terrain)
        fields = ("name", "terrain_type", "start_xy", "start_yaw", "duration", "goal_x")
        return (
            same_map
            and all(getattr(self, f) == getattr(other, f) for f in fields)
            and self.segments == other.segments
            and (self.speed, self.ramp) == (other.speed, other.ramp)
            and (self.headings, self.max_yaw_rate) == (other.headings, other.max_yaw_rate)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking fields (array, dict)


def _course_map(goal_x: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Level heights (ny, nx) for a course from x = 0 to ``goal_x`` [m], the sample x
    indices relative to x = 0 (int, (nx,)) and the map origin."""
    nx = round((MAP_BEHIND + goal_x + MAP_AHEAD) / RESOLUTION) + 1
    ny = round(2 * MAP_HALF_WIDTH / RESOLUTION) + 1
    ix = np.arange(nx) - round(MAP_BEHIND / RESOLUTION)
    return np.zeros((ny, nx)), ix, (-MAP_BEHIND, -MAP_HALF_WIDTH)


def _feature_rows(ny: int) -> np.ndarray:
    """Boolean (ny,) mask of the map rows inside the feature band |y| <= FEATURE_WIDTH / 2."""
    iy = np.arange(ny) - round(MAP_HALF_WIDTH / RESOLUTION)
    return np.abs(iy) <= round(FEATURE_WIDTH / 2 / RESOLUTION)


def _idx(x: float) -> int:
    """Sample index (relative to x = 0) of world x [m]."""
    return round(x / RESOLUTION)


def _duration(distance: float, speed: float) -> float:
    return RAMP_TIME + DURATION_FACTOR * distance / speed


def _course(
    name: str,
    heights: np.ndarray,
    origin: tuple[float, float],
    segments: dict[str, tuple[float, float]],
    speed: float,
    terrain_type: str = "flat",
    backward: bool = False,
    path: float | None = None,
    headings: tuple[tuple[float, float], ...] = (),
    max_yaw_rate: float = HEADING_MAX_RATE,
    boxes: Boxes | None = None,
) -> Scenario:
    """A course from world (0, 0) to the end of its last segment, driven at ``speed`` [m/s]
    toward +x (``backward``: facing -x, a negative body vx). ``path``: the length driven [m]
    when it is longer than the course (turns), for the time limit; ``headings`` and
    ``max_yaw_rate``: the :class:`Scenario` fields; ``boxes``: box geometry on the map."""
    goal = list(segments.values())[-1][1]
    heightmap = HeightMap(heights.astype(np.float32), RESOLUTION, origin)
    return Scenario(
        name=name,
        terrain=Terrain(heightmap, Boxes.empty() if boxes is None else boxes),
        terrain_type=terrain_type,
        start_xy=(0.0, 0.0),
        start_yaw=float(np.pi) if backward else 0.0,
        duration=_duration(goal if path is None else path, speed),
        goal_x=goal,
        segments=segments,
        speed=-speed if backward else speed,
        headings=headings,
        max_yaw_rate=max_yaw_rate,
    )


def _flat(seed: int, speed: float) -> Scenario:
    heights, _, origin = _course_map(FLAT_LENGTH)
    return _course("flat", heights, origin, {"flat": (0.0, FLAT_LENGTH)}, speed)


def _grass(seed: int, speed: float) -> Scenario:
    heights, ix, origin = _course_map(FLAT_LENGTH)
    ny, nx = heights.shape
    rng = np.random.default_rng(seed)
    field = _grass_terrain(GRASS_DIFFICULTY, rng, max(nx, ny), RESOLUTION, TerrainConfig())
    x = ix * RESOLUTION
    y = (np.arange(ny) - round(MAP_HALF_WIDTH / RESOLUTION)) * RESOLUTION
    # level pad around the start, blended smoothly (smoothstep) into the grass
    dist = np.maximum(np.abs(x)[None, :], np.abs(y)[:, None])
    u = np.clip((dist - GRASS_PAD) / GRASS_BLEND, 0.0, 1.0)
    heights = field[:ny, :nx] * (u * u * (3.0 - 2.0 * u))
    grass_start = GRASS_PAD + GRASS_BLEND
    segments = {"approach": (0.0, grass_start), "grass": (grass_start, FLAT_LENGTH)}
    return _course("grass", heights, origin, segments, speed, terrain_type="grass")


def segments_reached(
    farthest_x: np.ndarray | float, segments: dict[str, tuple[float, float]]
) -> dict[str, np.ndarray]:
    """``{segment: bool array}``: whether a robot whose farthest world x was ``farthest_x`` [m]
    (any shape) completed each segment, i.e. reached its end. Both evaluators pass the farthest x
    of the robot's *trailing* wheel centre (the smallest x of the four): a segment counts once
    the whole robot has passed its end, not when the base has (a robot whose front pair stands
    on the landing and whose rear pair is stuck at the last riser has not climbed the flight)."""
    farthest_x = np.asarray(farthest_x, dtype=float)
    return {name: farthest_x >= end for name, (_, end) in segments.items()}


def stair_layout(stairs: StairGeometry = StairGeometry()) -> dict[str, tuple[float, float]]:
    """World-x segments [m] of the staircase course: ``approach`` (start to first riser),
    ``ascent`` (first to last riser up), ``landing``, ``descent`` (first to last riser down),
    ``runout`` (to the goal). Risers are vertical faces at the segment marks."""
    up = APPROACH
    top = up + (stairs.steps - 1) * stairs.tread
    down = top + LANDING
    bottom = down + (stairs.steps - 1) * stairs.tread
    goal = bottom + RUNOUT
    return {
        "approach": (0.0, up),
        "ascent": (up, top),
        "landing": (top, down),
        "descent": (down, bottom),
        "runout": (bottom, goal),
    }


def _band(x0: float, x1: float, top: float, bottom: float) -> Boxes:
    """One box across the feature band (|y| <= FEATURE_WIDTH / 2) from x0 to x1 [m]."""
    w = FEATURE_WIDTH / 2
    return Boxes(np.array([[x0, -w]]), np.array([[x1, w]]), np.array([top]), np.array([bottom]))


def _stairs(seed: int, speed: float, backward: bool, stairs: StairGeometry) -> Scenario:
    """Up ``steps`` risers, a landing, down as many: level ``k`` (``k * riser`` high) is one
    box from the ``k``-th riser up to the riser down that leaves it."""
    segments = stair_layout(stairs)
    goal = segments["runout"][1]
    heights, _, origin = _course_map(goal)
    up = stairs.risers_from(segments["ascent"][0])
    down = stairs.risers_from(segments["descent"][0])
    n = stairs.steps
    boxes = Boxes.concat(
        [_band(up[k - 1], down[n - k], k * stairs.riser, -BOX_SKIRT) for k in range(1, n + 1)]
    )
    name = "stairs_backward" if backward else "stairs"
    return _course(name, heights, origin, segments, speed, backward=backward, boxes=boxes)


def stair_down_layout(stairs: StairGeometry = StairGeometry()) -> dict[str, tuple[float, float]]:
    """World-x segments [m] of the descent-only course: ``approach`` (start to the first riser
    down), ``descent`` (first to last riser), ``runout`` (to the goal)."""
    down = APPROACH
    bottom = down + (stairs.steps - 1) * stairs.tread
    return {"approach": (0.0, down), "descent": (down, bottom), "runout": (bottom, bottom + RUNOUT)}


def _stairs_down(seed: int, speed: float, stairs: StairGeometry) -> Scenario:
    """The staircase's descent on its own: the start on the top level (z = 0), ``steps``
    risers down to ``-steps * riser``, the lowest level being the height field. Beside the band
    the ground stays at z = 0 (two boxes the length of the map). The full ``stairs`` course
    reaches its descent only after the ascent; this measures descending (on wheels, in the
    paper) whatever the ascent does."""
    segments = stair_down_layout(stairs)
    goal = segments["runout"][1]
    heights, _, origin = _course_map(goal)
    floor = -stairs.steps * stairs.riser
    heights[:] = floor
    bottom = floor - BOX_SKIRT
    x0, x1 = origin[0], origin[0] + (heights.shape[1] - 1) * RESOLUTION
    w, edge = FEATURE_WIDTH / 2, -origin[1]
    sides = Boxes(
        np.array([[x0, -edge], [x0, w]]),
        np.array([[x1, -w], [x1, edge]]),
        np.zeros(2),
        np.full(2, bottom),
    )
    risers = stairs.risers_from(segments["descent"][0])
    levels = [_band(x0, r, -k * stairs.riser, bottom) for k, r in enumerate(risers)]
    boxes = Boxes.concat([sides, *levels])
    return _course("stairs_down", heights, origin, segments, speed, boxes=boxes)


def _slope(seed: int, speed: float) -> Scenario:
    up = APPROACH
    top = up + SLOPE_RUN
    down = top + LANDING
    bottom = down + SLOPE_RUN
    goal = bottom + RUNOUT
    heights, ix, origin = _course_map(goal)
    run = _idx(SLOPE_RUN)
    climbed = np.clip(ix - _idx(up), 0, run) - np.clip(ix - _idx(down), 0, run)  # samples
    gradient = np.tan(np.radians(SLOPE_DEG))
    heights[_feature_rows(heights.shape[0])] = gradient * climbed * RESOLUTION
    segments = {
        "approach": (0.0, up),
        "ascent": (up, top),
        "plateau": (top, down),
        "descent": (down, bottom),
        "runout": (bottom, goal),
    }
    return _course("slope", heights, origin, segments, speed)


def _turn(seed: int, speed: float) -> Scenario:
    """Flat ground, the heading switched left and right (:data:`TURN_HEADINGS`) at yaw rates up
    to :data:`TURN_MAX_RATE`, then straight to x = FLAT_LENGTH. The switch times are the path
    lengths over ``speed`` (plus half the ramp); the time limit allows for the longer path."""
    heights, _, origin = _course_map(FLAT_LENGTH)
    marks = [0.0, *(d for d, _ in TURN_HEADINGS)]  # path travelled at each change [m]
    angles = [0.0, *(a for _, a in TURN_HEADINGS)]
    x_done = sum((b - a) * np.cos(h) for (a, b), h in zip(pairwise(marks), angles, strict=False))
    return _course(
        "turn",
        heights,
        origin,
        {"turn": (0.0, FLAT_LENGTH)},
        speed,
        path=marks[-1] + FLAT_LENGTH - x_done,  # straight on from the last change
        headings=tuple((RAMP_TIME / 2 + d / speed, a) for d, a in TURN_HEADINGS),
        max_yaw_rate=TURN_MAX_RATE,
    )


def make_scenario(
    name: str,
    seed: int = 0,
    speed: float | None = None,
    stairs: StairGeometry | None = None,
) -> Scenario:
    """Build scenario ``name`` (one of :data:`SCENARIO_NAMES`).

    ``seed`` (>= 0) changes only the random parts (the grass texture); the other scenarios are
    identical for every seed. ``speed`` [m/s] is the travel speed toward +x world (> 0;
    :data:`DEFAULT_SPEEDS` if None); ``stairs_backward`` commands it as a negative body vx. The
    time limit is ``RAMP_TIME + DURATION_FACTOR * course length / speed``. ``stairs``: the
    flight of the stair scenarios (:data:`STAIR_SCENARIOS`; default 13 cm risers, 0.30 m
    treads, 5 steps); ``ValueError`` for any other scenario.
    """
    if name not in SCENARIO_NAMES:
        raise ValueError(f"unknown scenario {name!r}; valid names: {', '.join(SCENARIO_NAMES)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    speed = DEFAULT_SPEEDS[name] if speed is None else float(speed)
    if not (np.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be a positive travel speed [m/s] toward +x, got {speed}")
    if stairs is not None and name not in STAIR_SCENARIOS:
        raise ValueError(
            f"stair geometry applies to {', '.join(STAIR_SCENARIOS)} only, not {name!r}"
        )
    stairs = StairGeometry() if stairs is None else stairs
    if name == "flat":
        return _flat(seed, speed)
    if name == "grass":
        return _grass(seed, speed)
    if name in ("stairs", "stairs_backward"):
        return _stairs(seed, speed, name == "stairs_backward", stairs)
    if name == "stairs_down":
        return _stairs_down(seed, speed, stairs)
    if name == "turn":
        return _turn(seed, speed)
    return _slope(seed, speed)


def add_stair_arguments(parser) -> None:
    """Add ``--riser``, ``--tread``, ``--steps`` (the stair scenarios' flight) to an
    ``argparse`` parser."""
    from atros_wbc.cli import finite_float, positive_int

    parser.add_argument(
        "--riser", type=finite_float, default=None, help=f"m, default {STAIR_RISER}"
    )
    parser.add_argument(
        "--tread", type=finite_float, default=None, help=f"m, default {STAIR_TREAD}"
    )
    parser.add_argument("--steps", type=positive_int, default=None, help=f"default {STAIR_STEPS}")


def stair_geometry_from(args, scenario: str) -> StairGeometry | None:
    """The :class:`StairGeometry` that parsed ``--riser/--tread/--steps`` give (None when none
    is set); ``ValueError`` for impossible values or a scenario without stairs."""
    given = {k: getattr(args, k) for k in ("riser", "tread", "steps")}
    given = {k: v for k, v in given.items() if v is not None}
    if not given:
        return None
    if scenario not in STAIR_SCENARIOS:
        raise ValueError(
            f"--{next(iter(given))} applies to {', '.join(STAIR_SCENARIOS)} only, not {scenario!r}"
        )
    return StairGeometry(**given)
