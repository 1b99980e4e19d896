"""Locomotion mode usage from wheel contacts: contact fractions, step events, rolling.

Definitions (all times use the trapezoid sample weights of :mod:`atros_wbc.energy.metrics`:
a contact change between samples ``k-1`` and ``k`` happens at the midpoint of the two times):

* **Debounced contact**: per wheel, the raw contact with chatter removed. First every off-ground
  run shorter than ``min_duration`` becomes contact (a wheel skipping over a bump while rolling),
  then every on-ground run shorter than ``min_duration`` becomes off-ground (a swinging wheel
  brushing the ground). A run that spans the whole log is never changed. ``min_duration = 0``
  keeps the raw signal. All the metrics below use the debounced contact.
* **Lift or drop**: an off-ground run of a wheel is a *lift* (the leg lifted the wheel: a step)
  when during the run the wheel centre rises more than :data:`LIFT_HEIGHT` above where it was
  at lift-off, in the world (base pose of the log) or towards the trunk (the leg retracting,
  from the joint angles alone); otherwise it is a *drop*: the ground fell away under a wheel
  that did not rise (a wheel rolling off a stair edge). Reference: the last on-ground sample
  before the run, or for a run at the start of the log the first one after it; a wheel off the
  ground for the whole log counts as lifted.
* **Step event** (leg lift): a lift with contact before and after it inside the log (so at
  least ``min_duration`` long); a **drop event** likewise for drops. Runs touching the start or
  the end of the log count as time but not as events. An event belongs to the sample where the
  wheel lifts off.
* **Modes**, exclusive, per sample: ``rolling`` = all four wheels on the ground and horizontal
  base speed ``|v_xy| > speed_threshold``; ``stationary`` = all four on the ground and not
  moving; ``legs_lifted`` = at least one wheel in a lift; ``wheel_drop`` = a wheel off the
  ground and none in a lift. Their time fractions add to 1.
* **Rolling fraction** = time share of ``rolling``; **rolling distance fraction** = share of the
  horizontal distance travelled in ``rolling`` samples; **legs-lifted fraction** = time share of
  ``legs_lifted``; **wheel-drop fraction** = time share of ``wheel_drop`` (their sum is the
  share with any wheel off the ground); **contact fraction** of a wheel = its time share on the
  ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atros_wbc.energy.metrics import sample_path_length, trapezoid_weights
from atros_wbc.robot.constants import LEGS
from atros_wbc.robot.model import wheel_positions_base
from atros_wbc.robot.state import quat_rotate
from atros_wbc.trajectory import TrajectoryLog

DEFAULT_MIN_STEP_DURATION = 0.04
"""Shortest contact change kept [s]: two policy periods at 50 Hz."""
DEFAULT_ROLLING_SPEED = 0.05
"""Horizontal base speed above which the robot counts as moving [m/s]."""
LIFT_HEIGHT = 0.02
"""Rise of an off-ground wheel centre [m], in the world or towards the trunk, above which the
run is a lift (a step) and not a drop (module docstring)."""
_TIME_EPS = 1e-9
"""Tolerance on run durations [s] (midpoint times carry rounding error)."""


def sample_boundaries(time: np.ndarray) -> np.ndarray:
    """Boundaries ``(T + 1,)`` [s] of the time each sample stands for: ``time[0]``, the
    midpoints between consecutive samples, ``time[-1]`` (``diff`` = trapezoid weights)."""
    time = np.asarray(time, dtype=float)
    return np.concatenate([time[:1], 0.5 * (time[1:] + time[:-1]), time[-1:]])


def _runs(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of equal values of ``x (T,)``."""
    change = np.flatnonzero(x[1:] != x[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [x.size]])
    return starts, ends


def _fill_short_runs(
    x: np.ndarray, bounds: np.ndarray, value: bool, min_duration: float
) -> np.ndarray:
    """Flip the runs of ``value`` in ``x (T,)`` lasting less than ``min_duration`` [s]."""
    starts, ends = _runs(x)
    if starts.size < 2:
        return x
    values = x[starts]
    durations = bounds[ends] - bounds[starts]
    flip = (values == value) & (durations < min_duration - _TIME_EPS)
    return np.repeat(np.where(flip, ~values, values), ends - starts)


def debounce_contact(
    time: np.ndarray, contact: np.ndarray, min_duration: float = DEFAULT_MIN_STEP_DURATION
) -> np.ndarray:
    """Debounced wheel contact ``(T, 4)`` bool of ``contact (T, 4)`` at ``time (T,)`` [s]
    (module docstring); ``min_duration`` [s] >= 0."""
    if min_duration < 0.0:
        raise ValueError(f"min_duration: must be >= 0 s, got {min_duration!r}")
    contact = np.asarray(contact, dtype=bool)
    if min_duration == 0.0:
        return contact.copy()
    bounds = sample_boundaries(time)
    out = np.empty_like(contact)
    for w in range(contact.shape[1]):  # the four wheels, not the samples
        x = _fill_short_runs(contact[:, w], bounds, False, min_duration)
        out[:, w] = _fill_short_runs(x, bounds, True, min_duration)
    return out


@dataclass(frozen=True)
class StepEvents:
    """Off-ground events (lifts and drops, see :func:`lifted_wheels`), sorted by lift-off time.

    Attributes:
        wheel: ``(E,)`` wheel index 0-3 (FR, FL, RR, RL).
        lift_index: ``(E,)`` first off-ground sample.
        touch_index: ``(E,)`` first on-ground sample after the lift.
        lift_time: ``(E,)`` s, lift-off (midpoint before ``lift_index``).
        touch_time: ``(E,)`` s, touch-down (midpoint before ``touch_index``).
    """

    wheel: np.ndarray
    lift_index: np.ndarray
    touch_index: np.ndarray
    lift_time: np.ndarray
    touch_time: np.ndarray

    @property
    def count(self) -> int:
        """Number of events."""
        return int(self.wheel.size)

    @property
    def duration(self) -> np.ndarray:
        """Time off the ground of each event ``(E,)`` [s]."""
        return self.touch_time - self.lift_time

    def count_per_wheel(self) -> dict[str, int]:
        """Events per wheel, keyed by leg prefix (``FR``, ...)."""
        counts = np.bincount(self.wheel, minlength=len(LEGS))
        return {leg: int(n) for leg, n in zip(LEGS, counts, strict=True)}


def step_events(
    time: np.ndarray, contact: np.ndarray, min_duration: float = DEFAULT_MIN_STEP_DURATION
) -> StepEvents:
    """Step events of ``contact (T, 4)`` at ``time (T,)`` [s] after debouncing with
    ``min_duration`` [s] (module docstring)."""
    debounced = debounce_contact(time, contact, min_duration)
    bounds = sample_boundaries(time)
    T = debounced.shape[0]
    wheel, lift, touch = [], [], []
    for w in range(debounced.shape[1]):  # the four wheels
        x = debounced[:, w]
        starts, ends = _runs(x)
        interior = (~x[starts]) & (starts > 0) & (ends < T)
        wheel.append(np.full(int(interior.sum()), w))
        lift.append(starts[interior])
        touch.append(ends[interior])
    wheel_a = np.concatenate(wheel).astype(int)
    lift_a = np.concatenate(lift).astype(int)
    touch_a = np.concatenate(touch).astype(int)
    order = np.lexsort((wheel_a, lift_a))
    wheel_a, lift_a, touch_a = wheel_a[order], lift_a[order], touch_a[order]
    return StepEvents(
        wheel=wheel_a,
        lift_index=lift_a,
        touch_index=touch_a,
        lift_time=bounds[lift_a],
        touch_time=bounds[touch_a],
    )


def horizontal_speed(log: TrajectoryLog) -> np.ndarray:
    """Horizontal base speed ``|v_xy|`` ``(T,)`` [m/s] from ``base_lin_vel`` (world frame)."""
    return np.linalg.norm(log.base_lin_vel[:, :2], axis=1)


def wheel_heights(log: TrajectoryLog) -> tuple[np.ndarray, np.ndarray]:
    """Heights ``(T, 4)`` [m] of the wheel centres: in the world (base pose + forward
    kinematics) and along the trunk's z axis (joint angles alone; rises as the leg retracts)."""
    p_base = wheel_positions_base(log.q)  # (T, 4, 3), trunk frame
    world = quat_rotate(log.base_quat[:, None, :], p_base)[..., 2]  # (T, 4)
    return log.base_pos[:, 2:3] + world, p_base[..., 2]


def lifted_wheels(log: TrajectoryLog, contact: np.ndarray) -> np.ndarray:
    """``(T, 4)`` bool: the samples of the off-ground runs of ``contact (T, 4)`` (debounced)
    that are lifts, not drops (module docstring)."""
    z_world, z_trunk = wheel_heights(log)
    lifted = np.zeros_like(contact, dtype=bool)
    T = contact.shape[0]
    for w in range(contact.shape[1]):  # the four wheels
        starts, ends = _runs(contact[:, w])
        for a, b in zip(starts, ends, strict=True):
            if contact[a, w]:
                continue
            if a == 0 and b == T:  # never on the ground: no reference
                lifted[:, w] = True
                continue
            ref = a - 1 if a > 0 else b
            rise = max(
                z_world[a:b, w].max() - z_world[ref, w], z_trunk[a:b, w].max() - z_trunk[ref, w]
            )
            lifted[a:b, w] = rise > LIFT_HEIGHT
    return lifted


def mode_masks(
    log: TrajectoryLog,
    min_duration: float = DEFAULT_MIN_STEP_DURATION,
    speed_threshold: float = DEFAULT_ROLLING_SPEED,
) -> dict[str, np.ndarray]:
    """Per-sample exclusive modes ``rolling``, ``stationary``, ``legs_lifted``, ``wheel_drop``
    ``(T,)`` bool (module docstring), plus the debounced ``contact (T, 4)`` and ``lifted
    (T, 4)`` (the wheel is in a lift)."""
    contact = debounce_contact(log.time, log.wheel_contact, min_duration)
    lifted = lifted_wheels(log, contact)
    all_down = contact.all(axis=1)
    any_lifted = lifted.any(axis=1)
    moving = horizontal_speed(log) > speed_threshold
    return {
        "rolling": all_down & moving,
        "stationary": all_down & ~moving,
        "legs_lifted": any_lifted,
        "wheel_drop": ~all_down & ~any_lifted,
        "contact": contact,
        "lifted": lifted,
    }


def _share(weights: np.ndarray, selected: np.ndarray) -> float:
    total = float(weights.sum())
    if not total > 0.0:
        return float("nan")
    return float(np.dot(weights, selected)) / total


def mode_usage(
    log: TrajectoryLog,
    mask: np.ndarray | None = None,
    min_duration: float = DEFAULT_MIN_STEP_DURATION,
    speed_threshold: float = DEFAULT_ROLLING_SPEED,
    modes: dict[str, np.ndarray] | None = None,
) -> dict[str, float]:
    """Mode usage of a log, or of the samples of ``mask (T,)`` (debouncing and events are
    computed on the whole log first, then restricted). ``modes``: this log's
    :func:`mode_masks` with the same settings, when the caller restricts one log to several
    masks (computed here if not given).

    Keys: ``contact_fraction_FR`` ... ``contact_fraction_RL``, ``rolling_fraction``,
    ``stationary_fraction``, ``legs_lifted_fraction``, ``wheel_drop_fraction`` (time shares),
    ``rolling_distance_fraction`` (distance share), ``step_events`` and ``drop_events`` (lifts
    and drops leaving the ground inside the mask). Shares are NaN
    when the mask holds no time (or no distance).
    """
    sel = np.ones(len(log), bool) if mask is None else np.asarray(mask, dtype=bool)
    if modes is None:
        modes = mode_masks(log, min_duration, speed_threshold)
    weights = trapezoid_weights(log.time) * sel
    dist = sample_path_length(log.base_pos) * sel
    out = {
        f"contact_fraction_{leg}": _share(weights, modes["contact"][:, i])
        for i, leg in enumerate(LEGS)
    }
    out["rolling_fraction"] = _share(weights, modes["rolling"])
    out["stationary_fraction"] = _share(weights, modes["stationary"])
    out["legs_lifted_fraction"] = _share(weights, modes["legs_lifted"])
    out["wheel_drop_fraction"] = _share(weights, modes["wheel_drop"])
    out["rolling_distance_fraction"] = _share(dist, modes["rolling"])
    events = step_events(log.time, modes["contact"], 0.0)  # runs of the debounced contact
    inside = sel[events.lift_index]
    is_lift = modes["lifted"][events.lift_index, events.wheel]
    out["step_events"] = int((inside & is_lift).sum())
    out["drop_events"] = int((inside & ~is_lift).sum())
    return out
