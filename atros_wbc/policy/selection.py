"""Checkpoint selection that cannot fool itself: screening has its own seeds.

Screening (choosing a checkpoint of a run) runs on seeds from :data:`SCREEN_SEED` up; the numbers
a card or ``docs/results.md`` reports run on seeds below it (``compare.py`` from 0, cards from
100), so no reported episode ever chose the checkpoint it reports. :func:`screen_run` exports
each asked checkpoint of a run and evaluates it on the stair courses in the batched
environment, with the evaluation randomization on (``sim.config.EVALUATION_RANDOMIZATION``:
model, contact, motors, delay and the drive-train model errors) unless told otherwise;
:func:`neighbours` names the saved checkpoints either side of a choice, which are reported the
same way.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from atros_wbc.policy.action_noise import ActionStd
from atros_wbc.policy.config import env_overrides
from atros_wbc.policy.evaluate import evaluate_policy, yaw_response
from atros_wbc.policy.export import export_checkpoint
from atros_wbc.policy.metadata import read_metadata, wheels_braked
from atros_wbc.policy.runner import checkpoint_iteration
from atros_wbc.policy.tracking import command_tracking, tracking_grid
from atros_wbc.sim.scenarios import StairGeometry
from atros_wbc.sim.terrain_grid import column_types
from atros_wbc.sim.terrain_tiles import grid_config, stair_riser
from atros_wbc.sim.terrain_types import TERRAIN_TYPES

SCREEN_SEED = 1000
"""First seed of screening episodes; reported episodes use seeds below it."""

SCREEN_COURSES: tuple[tuple[str, str], ...] = (
    ("stairs", "ascent"),
    ("stairs_backward", "ascent"),
    ("stairs_down", "descent"),
)
"""The screened courses and the segment each is scored on (box stairs, 13 cm, 0.30 m)."""

STEEP_FLIGHT = StairGeometry(riser=0.15, tread=0.27)
"""The screened steep flight (course ``steep``, forwards ascent): 15 cm risers on 0.27 m
treads, between the reported steep flights (0.26 and 0.28 m treads, ``report.GEOMETRIES``), so
no reported flight is the one a checkpoint was chosen on."""

TRACKING_SPEED = 1.5
"""Travel speed [m/s] of the screened flat-ground tracking course: the fastest of the flat
targets (tracking error <= 0.1 m/s at 0.5 / 1.0 / 1.5 m/s), where stair stages lose it first."""

TURN_RATE = 1.0
"""Yaw-rate command [rad/s] of the screened turning response (at 1.0 m/s, as the yaw-response
protocol), both ways."""

STEERING_COMMANDS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, -1.0),
    (0.0, 0.0, 1.0),
    (1.0, 0.0, -1.0),
    (1.0, 0.0, 1.0),
    (0.0, -0.3, 0.0),
    (0.0, 0.3, 0.0),
)
"""Held commands ``(vx [m/s], vy [m/s], wz [rad/s])`` of the screened steering response: a turn
in place and a turn at 1 m/s both ways, and a lateral command both ways
(:func:`~atros_wbc.policy.tracking.command_tracking` on flat ground, randomized)."""

ROLLING_COMMANDS: tuple[tuple[float, float, float], ...] = (
    (0.5, 0.0, 0.0),
    (1.0, 0.0, 0.0),
    (1.5, 0.0, 0.0),
)
"""Held straight commands ``(vx [m/s], vy [m/s], wz [rad/s])`` of the screened rolling gait: where
a hybrid should roll, how often a wheel is off the ground and what driving costs
(:func:`~atros_wbc.policy.tracking.command_tracking` on flat ground, randomized)."""

STRAIGHT_SPEEDS: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
"""Straight commands [m/s] of the tracking targets: forward RMSE <= 0.1 m/s at 0.5-1.5 m/s, 1.8
m/s reached at 2.0 (a ratio of 0.9) and a yaw drift <= 0.05 rad/s."""

TOP_SPEED = max(STRAIGHT_SPEEDS)
"""The straight command [m/s] of the top-speed target; the others are scored on their RMSE."""

TARGET_COMMANDS: tuple[tuple[float, float, float], ...] = (
    tuple(
        (vx, 0.0, sign * wz)
        for vx in (0.0, 0.5, 1.0, 1.5)
        for wz in (0.5, 1.0, 1.5)
        for sign in (1, -1)
    )
    + tuple((0.0, sign * vy, 0.0) for vy in (0.3, 0.5) for sign in (1, -1))
    + tuple((vx, 0.0, 0.0) for vx in STRAIGHT_SPEEDS)
)
"""Held commands ``(vx [m/s], vy [m/s], wz [rad/s])`` of the tracking targets (issue 37): every
yaw rate of 0.5-1.5 rad/s both ways at 0, 0.5, 1.0 and 1.5 m/s, 0.3 and 0.5 m/s sideways both
ways, and straight ahead at :data:`STRAIGHT_SPEEDS` (:func:`~atros_wbc.policy.tracking.
command_tracking` on flat ground, randomized), as the report's tracking protocol holds them."""

TRACKING_COURSES: tuple[tuple[str, str], ...] = (
    ("steep", "steep ascent"),
    ("flat", "tracking"),
    ("yaw", "turning"),
    ("steer", "steering"),
    ("roll", "rolling"),
    ("targets", "steering targets"),
    ("targets_nominal", "steering targets, nominal"),
    ("grid", "command grid"),
    ("grid_nominal", "command grid, nominal"),
)
"""Screened on request (``courses=``): the forwards ascent of :data:`STEEP_FLIGHT` (randomized as
the stair courses), scored on its completion; flat ground at :data:`TRACKING_SPEED` on the
nominal model, as the flat targets are reported, scored on its speed error [m/s]; and the
held-command yaw response (:func:`~atros_wbc.policy.evaluate.yaw_response`, randomized, ``episodes``
per direction at +-:data:`TURN_RATE`), scored on the weaker direction's measured yaw rate in the
commanded sense [rad/s] (negative: it turns the wrong way); the steering response
(:data:`STEERING_COMMANDS`), scored on the weakest yaw ratio (measured / commanded yaw rate) and
the weaker lateral ratio; the rolling gait (:data:`ROLLING_COMMANDS`), scored on the largest
share of time with a wheel off the ground and the electrical cost of transport at 1 m/s; and the
tracking targets (:data:`TARGET_COMMANDS`), scored on the smallest and the largest yaw ratio and
lateral ratio (the targets are bands: 0.8-1.2 and 0.7-1.3), the largest forward RMSE at 0.5-1.5
m/s, the forward ratio at :data:`TOP_SPEED` and the largest yaw drift straight ahead, randomized
and (``targets_nominal``)
on the nominal model, where the report measures them too: a polish checkpoint whose weakest
target turn read 0.86 randomized read 0.77 nominal, and 0.73 on the report's seeds; and the
report's whole flat command grid (:func:`~atros_wbc.policy.tracking.tracking_grid`: every
``vx x wz`` pair, full stick both ways included), randomized and (``grid_nominal``) nominal,
scored on its falls (the share of all its episodes and of the worst command's): the targets'
commands stop at 1.5 m/s and leave out reversing, and a polish checkpoint that fell in none of
them fell in one of four report episodes turning at 1.5 rad/s reversing at 1 m/s."""


HELD_COMMANDS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "steering": STEERING_COMMANDS,
    "rolling": ROLLING_COMMANDS,
    "steering targets": TARGET_COMMANDS,
    "steering targets, nominal": TARGET_COMMANDS,
    "command grid": tracking_grid(),
    "command grid, nominal": tracking_grid(),
}
"""The screened segments of held commands (:func:`command_tracking`) and their commands."""

NOMINAL_SEGMENTS = frozenset({"tracking", "steering targets, nominal", "command grid, nominal"})
"""Segments screened on the nominal model whatever ``randomized`` says, as the report measures
them: the flat speed error, the nominal steering targets and the nominal command grid."""


def saved_iterations(run_dir: str | Path) -> list[int]:
    """Iterations of the checkpoints saved in ``run_dir``, ascending."""
    found = (checkpoint_iteration(p) for p in Path(run_dir).glob("model_*.pt"))
    return sorted(i for i in found if i is not None)


def neighbours(run_dir: str | Path, iteration: int) -> tuple[int | None, int | None]:
    """The saved checkpoints just before and just after ``iteration`` (None at either end)."""
    saved = saved_iterations(run_dir)
    before = [i for i in saved if i < iteration]
    after = [i for i in saved if i > iteration]
    return (before[-1] if before else None, after[0] if after else None)


def curriculum_levels(checkpoint: str | Path, terrain: str) -> dict[str, tuple[float, float]]:
    """Where a run's terrain curriculum stands at a full checkpoint (its saved environment
    state) on the grid ``terrain`` (a name of ``sim.terrain_tiles.grid_config``): per terrain
    type present, the mean level of its environments (0 to ``num_levels - 1``) and, for the
    stair types, the riser height at that mean level [m] (NaN for the others). The mean level
    over all environments, which training prints, mixes the flat columns (at the top within a
    few hundred iterations) with the stair columns; this splits it."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=False).get("env_state")
    if not state:
        raise ValueError(f"{checkpoint} holds no environment state (a policy-only checkpoint)")
    config = grid_config(terrain)
    level = np.asarray(state["buffers"]["terrain_level"], dtype=float)
    column = np.asarray(state["buffers"]["terrain_col"], dtype=int)
    types = column_types(config.proportions, config.num_cols)[column]
    out: dict[str, tuple[float, float]] = {}
    for k in np.unique(types):
        name = TERRAIN_TYPES[k]
        mean = float(level[types == k].mean())
        riser = math.nan
        if name in ("stairs_up", "stairs_down"):
            riser = stair_riser(mean / max(config.num_levels - 1, 1), config)
        out[name] = (mean, riser)
    return out


REWARD_TAG = "/episode_reward/"
"""Prefix of the per-term reward scalars the environment logs (``Go2WEnv._log_episodes``)."""
REWARD_WINDOW = 25
"""Logged iterations up to a checkpoint that :func:`reward_rates` averages."""


def reward_rates(
    run_dir: str | Path, iterations: list[int], window: int = REWARD_WINDOW
) -> dict[int, dict[str, float]]:
    """What each reward term paid around checkpoints ``iterations`` of a run: per iteration,
    per term, the mean over the ``window`` logged iterations up to it of the term's rate
    [reward per second of episode] (the ``/episode_reward/<term>`` scalars of the run's
    TensorBoard events: the weighted term summed over the episodes that ended in an iteration,
    divided by the episode length). Every events file of the run (each resume writes one) is
    read, in the order they were written, a later file's iteration replacing an earlier's (a
    resume repeats the iterations after its checkpoint). No episode is run."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(run_dir).glob("events.out.tfevents.*"), key=_events_time)
    values: dict[str, dict[int, float]] = {}
    for path in files:
        events = EventAccumulator(str(path), size_guidance={"scalars": 0})  # every event
        events.Reload()
        for tag in events.Tags()["scalars"]:
            if tag.startswith(REWARD_TAG):
                logged = values.setdefault(tag[len(REWARD_TAG) :], {})
                logged.update({e.step: e.value for e in events.Scalars(tag)})
    if not values:
        raise ValueError(f"{run_dir} holds no reward logs (TensorBoard events)")
    out: dict[int, dict[str, float]] = {}
    for it in iterations:
        rates = {}
        for term, logged in values.items():
            near = [v for step, v in logged.items() if it - window < step <= it]
            rates[term] = float(np.mean(near)) if near else math.nan
        out[it] = rates
    return out


def _events_time(path: Path) -> tuple[int, str]:
    """Sort key of a TensorBoard events file: the creation time in its name
    (``events.out.tfevents.<unix s>.<host>...``), then the name."""
    stamp = path.name.split(".")[3] if path.name.count(".") >= 3 else ""
    return (int(stamp) if stamp.isdigit() else -1, path.name)


def screen_checkpoint(run_dir: str | Path, iteration: int, **kw) -> tuple[int, dict]:
    """One checkpoint's row of :func:`screen_run` (``kw``: its options), with its iteration: a
    job of a pool of screening processes (``experiments/screen.py --jobs``)."""
    (row,) = screen_run(run_dir, [iteration], **kw)
    return iteration, row


def single_thread_worker() -> None:
    """A screening worker process's start: torch on one thread (the workers share the cores)."""
    torch.set_num_threads(1)


def screen_run(
    run_dir: str | Path,
    iterations: list[int],
    episodes: int = 40,
    seed: int = SCREEN_SEED,
    randomized: bool = True,
    courses: tuple[tuple[str, str], ...] = SCREEN_COURSES,
    action_noise: ActionStd = 0.0,
) -> list[dict[str, float]]:
    """One row per checkpoint of ``iterations``: the share of ``episodes`` episodes (seeds
    ``seed`` on) that completed each course's scored segment, the whole course (goal reached in
    time: on ``stairs``, up and down) and the falls; for a course of
    :data:`TRACKING_COURSES`, its speed error [m/s] (``"<course> speed error"``) or turning
    response [rad/s] (``"<course> response"``) or steering ratios (``"<course> yaw ratio"``,
    ``"<course> lateral ratio"``) or the rolling gait (``"<course> lifted share"``,
    ``"<course> cot elec"``) instead.
    Ten episodes are too few to choose on: a checkpoint that climbs forwards in 31 of 40
    screening episodes read 10 of 10 on the first ten. ``action_noise``: see
    :func:`evaluate_policy` (a probe, not a selection condition). A checkpoint trained with
    braked wheels (the ``legged`` variant, :func:`~atros_wbc.policy.metadata.wheels_braked`) is
    screened with them braked, as it is reported."""
    if seed < SCREEN_SEED:
        raise ValueError(f"screening seeds start at {SCREEN_SEED} (below are report seeds)")
    rows = []
    for iteration in iterations:
        row: dict[str, float] = {"iteration": iteration}
        with tempfile.TemporaryDirectory() as tmp:
            export_checkpoint(run_dir, tmp, f"model_{iteration}.pt")
            braked = wheels_braked(read_metadata(Path(tmp) / "policy.json"))
            for course, segment in courses:
                if segment == "turning":
                    right, left = yaw_response(
                        tmp, yaw_rates=(-TURN_RATE, TURN_RATE), episodes=episodes, seed=seed,
                        wheels_braked=braked,
                    )  # fmt: skip
                    row[f"{course} response"] = min(-right["yaw_rate"], left["yaw_rate"])
                    row[f"{course} falls"] = (right["falls"] + left["falls"]) / (2 * episodes)
                    continue
                if segment in HELD_COMMANDS:
                    commands = HELD_COMMANDS[segment]
                    per_command = max(4, episodes // 5)
                    table = command_tracking(
                        tmp, randomized=randomized and segment not in NOMINAL_SEGMENTS,
                        episodes=per_command, seed=seed, commands=commands,
                        wheels_braked=braked,
                    )  # fmt: skip
                    yaw = [r["ratio_wz"] for r in table if r["command_wz"] != 0.0]
                    lateral = [r["ratio_vy"] for r in table if r["command_vy"] != 0.0]
                    if segment == "steering":
                        row[f"{course} yaw ratio"] = min(yaw)
                        row[f"{course} lateral ratio"] = min(lateral)
                    elif commands is TARGET_COMMANDS:
                        row[f"{course} yaw ratio min"] = min(yaw)
                        row[f"{course} yaw ratio max"] = max(yaw)
                        row[f"{course} lateral ratio min"] = min(lateral)
                        row[f"{course} lateral ratio max"] = max(lateral)
                        straight = [r for r in table if r["command_vy"] == r["command_wz"] == 0.0]
                        top = next(r for r in straight if r["command_vx"] == TOP_SPEED)
                        row[f"{course} forward rmse max"] = max(
                            r["lin_rmse_mps"] for r in straight if r is not top
                        )
                        row[f"{course} top speed ratio"] = top["ratio_vx"]
                        row[f"{course} yaw drift max"] = max(r["cross_yaw_radps"] for r in straight)
                    elif segment.startswith("command grid"):
                        row[f"{course} worst command falls"] = max(r["falls"] for r in table) / (
                            per_command
                        )
                    else:
                        row[f"{course} lifted share"] = max(r["lifted_share"] for r in table)
                        at_1 = next(r for r in table if r["command_vx"] == 1.0)
                        row[f"{course} cot elec"] = at_1["cot_elec"]
                    falls = sum(r["falls"] for r in table)
                    row[f"{course} falls"] = falls / (per_command * len(table))
                    continue
                scenario = course
                nominal = not randomized or segment in NOMINAL_SEGMENTS
                conditions = {"perturbation": {"enabled": False} if nominal else None}
                if segment == "tracking":
                    conditions["speed"] = TRACKING_SPEED
                if segment == "steep ascent":
                    scenario, conditions["stairs"] = "stairs", STEEP_FLIGHT
                result = evaluate_policy(
                    tmp, scenario, episodes, seed=seed, wheels_braked=braked,
                    action_noise=action_noise, **conditions,
                )  # fmt: skip
                if segment == "tracking":
                    row[f"{course} speed error"] = result["speed_error_mps"]
                elif segment == "steep ascent":
                    row[f"{course} ascent"] = result["ascent_completed"]
                else:
                    row[f"{course} {segment}"] = result[f"{segment}_completed"]
                    row[f"{course} course"] = result["success_rate"]
                row[f"{course} falls"] = result["fall_rate"]
        rows.append(row)
    return rows


SHIP_TARGETS: dict[str, tuple[float, float]] = {
    "stairs ascent": (0.90, math.inf),
    "stairs course": (0.80, math.inf),
    "stairs_backward ascent": (0.80, math.inf),
    "stairs_down descent": (0.95, math.inf),
    "steep ascent": (0.90, math.inf),
    "flat speed error": (-math.inf, 0.10),
    "targets yaw ratio min": (0.8, math.inf),
    "targets yaw ratio max": (-math.inf, 1.2),
    "targets lateral ratio min": (0.7, math.inf),
    "targets lateral ratio max": (-math.inf, 1.3),
    "targets forward rmse max": (-math.inf, 0.10),
    "targets_nominal yaw ratio min": (0.8, math.inf),
    "targets_nominal yaw ratio max": (-math.inf, 1.2),
    "targets_nominal lateral ratio min": (0.7, math.inf),
    "targets_nominal lateral ratio max": (-math.inf, 1.3),
    "targets_nominal forward rmse max": (-math.inf, 0.10),
    "roll lifted share": (-math.inf, 0.05),
}
"""The bounds ``[low, high]`` a screened row meets to be shipped, per row key of
:func:`screen_run` (shares 0-1, m/s, ratios): forwards ascent >= 90 %, whole course >= 80 %,
backwards ascent >= 80 %, descent >= 95 %, the steep flight >= 90 %, flat speed error <= 0.1 m/s,
yaw ratios 0.8-1.2 and lateral ratios 0.7-1.3 randomized and nominal, forward RMSE <= 0.1 m/s on
both, a wheel off the ground driving straight <= 5 %. The courses they need:
:data:`SHIP_COURSES`. The shipped ``hybrid`` (run J's polish) was chosen by this rule, and every
variant and seed of the recipe is chosen by it (:func:`choose_checkpoint`), so no variant's
checkpoint is chosen for a claim."""

SHIP_COURSES = (
    "stairs",
    "stairs_backward",
    "stairs_down",
    "steep",
    "flat",
    "targets",
    "targets_nominal",
    "roll",
)
"""The ``screen.py --courses`` that :data:`SHIP_TARGETS` reads."""

ROLLING_TARGETS = frozenset({"roll lifted share"})
"""Targets of a rolling gait, not applied to a policy whose wheels are braked (it steps)."""


def run_wheels_braked(run_dir: str | Path) -> bool:
    """Whether the training run in ``run_dir`` brakes its wheels (its ``run.json`` variant;
    the ``legged`` one): its checkpoints are not held to :data:`ROLLING_TARGETS`."""
    variant = json.loads((Path(run_dir) / "run.json").read_text())["settings"]["variant"]
    return bool(env_overrides(variant).get("wheels_braked", False))


def target_misses(row: dict[str, float], braked: bool = False) -> list[str]:
    """The keys of :data:`SHIP_TARGETS` that screened row ``row`` misses (outside its bounds or
    NaN), in the targets' order; the rolling targets are left out for a ``braked`` policy.
    ValueError naming the absent keys if the row was screened without a needed course."""
    keys = [k for k in SHIP_TARGETS if not (braked and k in ROLLING_TARGETS)]
    absent = [k for k in keys if k not in row]
    if absent:
        raise ValueError(
            f"iteration {row.get('iteration')}: no {', '.join(absent)} (screen the courses "
            f"{','.join(SHIP_COURSES)})"
        )
    return [k for k in keys if not SHIP_TARGETS[k][0] <= row[k] <= SHIP_TARGETS[k][1]]


@dataclass(frozen=True)
class Selection:
    """What :func:`choose_checkpoint` chose and why."""

    iteration: int
    """The chosen checkpoint's iteration."""
    qualified: bool
    """True: it and both its screened neighbours meet every target (the rule); False: no
    checkpoint did, and it is the fallback's choice."""
    misses: dict[int, list[str]]
    """Per screened iteration, the targets its row misses (:func:`target_misses`)."""

    def summary(self) -> str:
        """One line: the choice and the rule that made it."""
        meet = [i for i, m in self.misses.items() if not m]
        met = ", ".join(map(str, meet)) or "none"
        if self.qualified:
            return (
                f"chose {self.iteration}: it and its two screened neighbours meet every "
                f"target (rows meeting every target: {met})"
            )
        return (
            f"chose {self.iteration} by the fallback: no checkpoint and its two neighbours meet "
            f"every target (rows meeting every target: {met}); the fewest misses over a "
            "checkpoint and its neighbours"
        )


def choose_checkpoint(rows: list[dict[str, float]], braked: bool = False) -> Selection:
    """The shipping rule, fixed before a run is screened: among the screened rows (in
    iteration order; a checkpoint's neighbours are the screened rows either side, so the first
    and the last have one and are never chosen), the checkpoints whose own row and both
    neighbours' rows meet every target of :data:`SHIP_TARGETS` qualify, and the latest of them
    is chosen (the most trained). If none qualifies, the fallback: the checkpoint with the
    fewest misses summed over its row and its neighbours', ties to the fewer misses of its own
    row, then to the later iteration. ValueError with fewer than three rows."""
    ordered = sorted(rows, key=lambda r: r["iteration"])
    if len(ordered) < 3:
        raise ValueError("choosing needs at least three screened checkpoints (neighbours)")
    misses = {int(r["iteration"]): target_misses(r, braked) for r in ordered}
    its = list(misses)
    inner = its[1:-1]
    qualified = [
        it for k, it in enumerate(inner, 1) if not any(misses[its[j]] for j in (k - 1, k, k + 1))
    ]
    if qualified:
        return Selection(qualified[-1], True, misses)

    def score(k: int) -> tuple[int, int, int]:
        it = its[k]
        total = sum(len(misses[its[j]]) for j in (k - 1, k, k + 1))
        return (-total, -len(misses[it]), it)

    best = max(range(1, len(its) - 1), key=score)
    return Selection(its[best], False, misses)


def cell(key: str, value: float) -> str:
    """A screen table's cell for row key ``key``: a speed error or RMSE in m/s, a turning
    response or yaw drift in rad/s, a ratio or CoT, else a share."""
    if key.endswith(("error", "rmse max")):
        return f"{value:.3f} m/s"
    if key.endswith(("response", "drift max")):
        return f"{value:.2f} rad/s"
    if key.endswith(("ratio", "ratio min", "ratio max", "cot elec")):
        return f"{value:.2f}"
    return f"{value:.0%}"


def run_name(run_dir: str | Path) -> str:
    """A run folder as a screen file records it and its command names it: relative to the
    working directory when it lies inside it (``runs/<run>/02-polish``: the same on every
    machine, so that the file can be committed beside the run's checkpoints), else absolute."""
    path = Path(run_dir).resolve()
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def screen_command(screen: dict, iterations: list[int]) -> str:
    """The ``screen.py`` command line that reproduces the screen of settings ``screen`` (a
    screen file's ``"screen"``) on ``iterations``."""
    parts = [
        f"python experiments/screen.py {run_name(screen['run_dir'])}",
        "--iterations " + ",".join(map(str, iterations)),
        "--courses " + ",".join(screen["courses"]),
        f"--episodes {screen['episodes']}",
    ]
    if screen["seed"] != SCREEN_SEED:
        parts.append(f"--seed {screen['seed']}")
    if not screen["randomized"]:
        parts.append("--nominal")
    return " ".join(parts)


def selection_section(screens: list[dict], braked: bool, exported: int) -> list[str]:
    """Markdown lines of a card's selection section, from screen files' contents ``screens``
    (``{"screen": settings, "rows": [...]}``; their rows merged per iteration): the commands,
    the rule (:func:`choose_checkpoint`) and every screened row with its misses. ValueError
    unless the rule chooses ``exported`` (the iteration of the exported checkpoint), so a card
    never states a rule its checkpoint was not chosen by."""
    merged: dict[int, dict[str, float]] = {}
    for record in screens:
        for row in record["rows"]:
            merged.setdefault(int(row["iteration"]), {}).update(row)
    rows = [merged[i] for i in sorted(merged)]
    chosen = choose_checkpoint(rows, braked)
    if chosen.iteration != exported:
        raise ValueError(
            f"the shipping rule chooses checkpoint {chosen.iteration} on this screen, not "
            f"the exported {exported}"
        )
    seed = screens[0]["screen"]["seed"]
    lines = ["## Selection", "", f"Screened on seeds {seed} and up (report seeds lie below "]
    lines[-1] += (
        f"{SCREEN_SEED}), the evaluation randomization on (drive-train model errors included; "
        "the flat error and the `_nominal` courses on the nominal model, as reported), every "
        "checkpoint exported and run with:"
    )
    lines.append("")
    for record in screens:
        own = sorted(int(row["iteration"]) for row in record["rows"])
        lines.append(f"- `{screen_command(record['screen'], own)}`")
    bounds = "; ".join(
        f"{key} {'>= ' + format(lo, 'g') if hi == math.inf else '<= ' + format(hi, 'g')}"
        for key, (lo, hi) in SHIP_TARGETS.items()
        if not (braked and key in ROLLING_TARGETS)
    )
    lines += [
        "",
        f"Rule (`selection.choose_checkpoint`, fixed before the run): {bounds}; a checkpoint "
        "qualifies when its row and both screened neighbours' rows meet every target, the "
        "latest that qualifies is chosen; if none does, the fewest misses over a checkpoint "
        "and its neighbours (ties: its own fewer misses, then the later one)."
        + (" Wheels braked: the rolling target is not applied." if braked else ""),
        "",
        f"**{chosen.summary()[:1].upper()}{chosen.summary()[1:]}.**",
        "",
    ]
    keys = list(dict.fromkeys(k for r in rows for k in r if k != "iteration"))
    lines.append("| iteration | " + " | ".join(keys) + " | missed |")
    lines.append("|---" * (len(keys) + 2) + "|")
    for row in rows:
        cells = [cell(k, row[k]) if k in row else "-" for k in keys]
        missed = ", ".join(chosen.misses[int(row["iteration"])]) or "none"
        lines.append(f"| {row['iteration']} | " + " | ".join(cells) + f" | {missed} |")
    return lines
