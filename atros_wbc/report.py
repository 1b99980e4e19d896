"""Results as artifacts: evaluation protocols that write small JSON files, and the one page
(``docs/results.md``) rendered from them.

``python experiments/report.py`` runs every protocol of :data:`PROTOCOLS` (or ``--only`` some)
and writes ``results/<protocol>.json``; ``--render`` only re-renders ``docs/results.md`` from
the JSON already there. Every number on the page comes from a JSON file through
:func:`render`; ``tests/test_report.py`` re-renders and compares, so a number edited by hand
fails the suite. Report seeds lie below :data:`atros_wbc.policy.selection.SCREEN_SEED` (0 up
here, 100 up for the cards); no reported episode chose the checkpoint it reports.
"""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atros_wbc.compare import run_comparison
from atros_wbc.evaluation import (
    CANDIDATES,
    CONTROLLERS,
    POLICIES_DIR,
    SEED_POLICY,
    SHIPPED_POLICIES,
    policy_variant,
    seed_policies,
)
from atros_wbc.policy.tracking import (
    DEFAULT_DURATION_S,
    DEFAULT_SETTLE_S,
    GRASS_LEVEL,
    GRASS_LEVEL_DIFFICULTY,
    TRACKING_VX,
    TRACKING_VY,
    TRACKING_WZ,
    tracking_grid,
)
from atros_wbc.robot.constants import ASSETS_DIR
from atros_wbc.sim.scenarios import DEFAULT_SPEEDS, GRASS_DIFFICULTY, SLOPE_DEG, SLOPE_RUN
from atros_wbc.versions import stack_versions, version_differences

ROOT = ASSETS_DIR.parent
RESULTS_DIR = ROOT / "results"
DOC_PATH = ROOT / "docs" / "results.md"
LEARNED = SHIPPED_POLICIES


def candidates() -> tuple[str, ...]:
    """The candidate policies present (:data:`atros_wbc.evaluation.CANDIDATES` with a
    ``policy.json`` under :data:`POLICIES_DIR`): the protocols that judge the shipped hybrid's
    targets measure them beside it, and the page renders their targets beside its."""
    return tuple(c for c in CANDIDATES if (POLICIES_DIR / c / "policy.json").is_file())


def shipped() -> tuple[str, ...]:
    """The shipped learned policies present (:data:`LEARNED` with a ``policy.json`` under
    :data:`POLICIES_DIR`; a test's folder may hold some of them only)."""
    return tuple(n for n in LEARNED if (POLICIES_DIR / n / "policy.json").is_file())


def extra_policies() -> tuple[str, ...]:
    """The learned controllers measured beside the fixed ones where their folders exist: the
    candidates (:func:`candidates`) and the shipped policies' further training seeds
    (:func:`~atros_wbc.evaluation.seed_policies`), in the ablation's per-seed rows."""
    return (*candidates(), *seed_policies(POLICIES_DIR))


def _selected(names: tuple[str, ...], only: tuple[str, ...] | None) -> tuple[str, ...]:
    """``names`` in order, only those in ``only`` unless it is None (every one)."""
    return tuple(n for n in names if only is None or n in only)


STAIR_COURSES = ("stairs", "stairs_backward", "stairs_down")
STAIR_SCORE = {"stairs": "ascent", "stairs_backward": "ascent", "stairs_down": "descent"}

COMPARE_KEYS = (
    "success_rate",
    "falls",
    "mean_speed_mps",
    "tracking_rmse_lin_mps",
    "cot_mech",
    "cot_elec",
    "rolling_fraction",
    "legs_lifted_fraction",
    "wheel_energy_share",
)
STAIR_KEYS = (
    "ascent/completed",
    "descent/completed",
    "ascent/time_to_end_s",
    "ascent/riser_time_s",
    "ascent/legs_lifted_fraction",
    "descent/legs_lifted_fraction",
    "ascent/step_events",
)


@dataclass(frozen=True)
class Protocol:
    """One evaluation protocol: what it measures and how many episodes it runs by default."""

    name: str
    title: str
    description: str
    episodes: int
    run: Callable[[int, tuple[str, ...] | None], dict]
    """``run(episodes, controllers)``: tables of rows; ``controllers`` None = all of them."""
    figure: Callable[[dict, Path], Path] | None = None
    """``figure(tables, folder)``: draws the protocol's figure from its tables (as written to
    the JSON) into ``folder`` (:func:`figure_dir`) when the protocol is measured; the page
    links it, :func:`render` never draws."""


def _pick(row: dict, keys: tuple[str, ...]) -> dict:
    return {k: row[k] for k in keys if k in row}


def _compare(
    terrain: str, controllers: tuple[str, ...], episodes: int, only: tuple[str, ...] | None, **kw
) -> list[dict]:
    controllers = _selected(controllers, only)
    if not controllers:
        return []
    with tempfile.TemporaryDirectory() as tmp:
        rows = run_comparison(
            terrain,
            list(controllers),
            episodes,
            0,
            Path(tmp) / "c",
            policies_dir=POLICIES_DIR,
            **kw,
        )
    return [{"controller": r["controller"], **_pick(r, COMPARE_KEYS + STAIR_KEYS)} for r in rows]


_OTHERS = ("hybrid", "no-energy", "legged", "wbc-drive", "wbc-step", "wbc-hybrid")
_WITH_PERCEIVED = (*_OTHERS, "wbc-hybrid-perceived")
"""The slope and stair tables add the hybrid whole-body controller on a perceived map."""


def _compare_flat(episodes: int, only=None) -> dict:
    return {"flat": _compare("flat", (*CONTROLLERS, *extra_policies()), episodes, only, speed=1.0)}


def _compare_grass(episodes: int, only=None) -> dict:
    return {"grass": _compare("grass", (*_OTHERS, *extra_policies()), episodes, only, speed=1.0)}


def _compare_slope(episodes: int, only=None) -> dict:
    return {"slope": _compare("slope", (*_WITH_PERCEIVED, *extra_policies()), episodes, only)}


def _compare_stairs(episodes: int, only=None) -> dict:
    names = (*_WITH_PERCEIVED, *extra_policies())
    return {course: _compare(course, names, episodes, only) for course in STAIR_COURSES}


def _stairs_randomized(episodes: int, only=None) -> dict:
    from atros_wbc.policy.evaluate import evaluate_policy
    from atros_wbc.policy.metadata import read_metadata, wheels_braked

    out: dict[str, list[dict]] = {}
    for course in STAIR_COURSES:
        rows = []
        for name in _selected((*LEARNED, *extra_policies()), only):
            braked = wheels_braked(read_metadata(POLICIES_DIR / name / "policy.json"))
            result = evaluate_policy(
                POLICIES_DIR / name, course, episodes, seed=0, wheels_braked=braked
            )
            rows.append({"controller": name, **result})
        out[course] = rows
    return out


STEEP_GEOMETRIES: tuple[tuple[float, float], ...] = ((0.15, 0.26), (0.15, 0.28))
"""Issue 37's steep flights (riser [m], tread [m]), judged on the forwards ascent at >= 90 %; the
screened steep flight (15 cm / 0.27 m, ``selection.STEEP_FLIGHT``) lies between them."""

GEOMETRIES: tuple[tuple[float, float], ...] = (
    (0.12, 0.28),
    (0.14, 0.35),
    (0.10, 0.30),
    (0.16, 0.30),
    *STEEP_GEOMETRIES,
)
"""(riser [m], tread [m]) of the stair-geometry protocol: none is the trained 13 cm / 0.30 m; the
12 and 14 cm flights are judged at >= 80 % both ways, the steep ones as above."""


def _geometry_label(riser: float, tread: float) -> str:
    """The stair-geometry table's row name of a flight, e.g. ``"15 cm / 0.26 m"``."""
    return f"{riser * 100:.0f} cm / {tread:.2f} m"


def _stairs_geometry(episodes: int, only=None) -> dict:
    """One table per policy (the shipped policies and the candidates whose folders are present
    in the policies folder; a policy trained with braked wheels runs braked), a row per
    flight."""
    from atros_wbc.policy.evaluate import evaluate_policy
    from atros_wbc.policy.metadata import read_metadata, wheels_braked
    from atros_wbc.sim.scenarios import StairGeometry

    out: dict[str, list[dict]] = {}
    for name in _selected((*shipped(), *candidates()), only):
        braked = wheels_braked(read_metadata(POLICIES_DIR / name / "policy.json"))
        rows = []
        for riser, tread in GEOMETRIES:
            row: dict = {"controller": _geometry_label(riser, tread)}
            for course in ("stairs", "stairs_backward"):
                result = evaluate_policy(
                    POLICIES_DIR / name,
                    course,
                    episodes,
                    seed=0,
                    wheels_braked=braked,
                    stairs=StairGeometry(riser, tread),
                )
                row[f"{course} ascent"] = result["ascent_completed"]
                row[f"{course} falls"] = result["fall_rate"]
            rows.append(row)
        out[name] = rows
    return out


def _neighbours(episodes: int, only=None) -> dict:
    """Each shipped policy's checkpoint and the committed ones either side of it, exported from
    ``checkpoints/<run>/`` and evaluated as the stairs-randomized protocol does (braked wheels
    braked); a policy whose run folder is not committed is left out."""
    from atros_wbc.policy.card import CHECKPOINTS_DIR
    from atros_wbc.policy.evaluate import evaluate_policy
    from atros_wbc.policy.export import export_checkpoint
    from atros_wbc.policy.metadata import read_metadata, wheels_braked
    from atros_wbc.policy.runner import checkpoint_iteration
    from atros_wbc.policy.selection import neighbours

    out: dict[str, list[dict]] = {}
    for name in _selected(shipped(), only):
        meta = read_metadata(POLICIES_DIR / name / "policy.json")
        training = meta["training"]
        run = CHECKPOINTS_DIR / training["run"]
        chosen_it = checkpoint_iteration(training["checkpoint"])
        if chosen_it is None or not (run / training["checkpoint"]).is_file():
            continue
        chosen = [i for i in (*neighbours(run, chosen_it), chosen_it) if i is not None]
        rows = []
        for iteration in sorted(chosen):
            row: dict = {"controller": f"{training['run']} {iteration}" + (
                " (shipped)" if iteration == chosen_it else "")}  # fmt: skip
            with tempfile.TemporaryDirectory() as tmp:
                export_checkpoint(run, tmp, f"model_{iteration}.pt")
                for course in STAIR_COURSES:
                    result = evaluate_policy(
                        tmp, course, episodes, seed=0, wheels_braked=wheels_braked(meta)
                    )
                    score = STAIR_SCORE[course]
                    row[f"{course} {score}"] = result[f"{score}_completed"]
                    row[f"{course} falls"] = result["fall_rate"]
            rows.append(row)
        out[name] = rows
    return out


ROBUSTNESS_WBC: tuple[str, ...] = ("wbc-drive", "wbc-hybrid")
"""The whole-body controllers the robustness protocol measures beside the hybrid policy."""


def _robustness(episodes: int, only=None) -> dict:
    from atros_wbc.baseline.robustness import FLAT_CASES, evaluate_case
    from atros_wbc.policy.evaluate import evaluate_robustness

    out: dict[str, list[dict]] = {}
    if only is None or "hybrid" in only:
        cases = evaluate_robustness(POLICIES_DIR / "hybrid", episodes, seed=0)
        out["hybrid"] = [{"case": name, **values} for name, values in cases.items()]
    n = max(1, episodes // 4)  # single-robot episodes of a 200 Hz QP
    for name in _selected(ROBUSTNESS_WBC, only):
        rows = []
        for case, change in FLAT_CASES.items():
            r = evaluate_case("flat", change, n, seed=0, controller=name)
            rows.append({"case": case, "episodes": n, "success_rate": r["success"],
                         "fall_rate": r["fell"], "mean_speed_mps": r["mean_speed_mps"],
                         "cot_mech": r["cot_mech"], "cot_elec": r["cot_elec"]})  # fmt: skip
        out[name] = rows
    return out


def _yaw(episodes: int, only=None) -> dict:
    from atros_wbc.policy.evaluate import yaw_response

    return {"hybrid": yaw_response(POLICIES_DIR / "hybrid", episodes=episodes, seed=0)}


COT_SPEEDS: tuple[float, ...] = (0.3, 0.5, 0.8, 1.0, 1.5, 2.0)
"""Commanded speeds [m/s] of the CoT-against-speed protocol."""
COT_TERRAINS: tuple[str, ...] = ("flat", "grass")
"""Its courses (each at every speed of :data:`COT_SPEEDS`)."""
COT_CONTROLLERS: tuple[str, ...] = ("hybrid", "no-energy", "legged", "wbc-drive", "wbc-step")
"""Its controllers: the learned variants and the model-based drive and trot."""
COT_KEYS: tuple[str, ...] = ("cot_elec", "cot_mech", "mean_speed_mps")
"""Per-episode metrics it averages (mean and standard deviation over the episodes)."""


def cot_figure_name(terrain: str) -> str:
    """File name of the CoT-against-speed figure of ``terrain``, beside the page."""
    return f"cot_speed_{terrain}.png"


def cot_controllers() -> tuple[str, ...]:
    """The CoT-against-speed protocol's controllers: :data:`COT_CONTROLLERS` and the shipped
    policies' further training seeds present (:func:`~atros_wbc.evaluation.seed_policies`)."""
    return (*COT_CONTROLLERS, *seed_policies(POLICIES_DIR))


def seeds_merged(rows: list[dict], keys: tuple[str, ...] = COT_KEYS) -> list[dict]:
    """The CoT rows with a learned variant's training seeds (``<variant>-seed<k>`` beside
    ``<variant>``) merged per speed into one row ``"<variant> (<n> seeds)"``: each key the mean
    of the seeds' means, its ``_std`` their standard deviation (the spread over seeds, where a
    single seed's is over its episodes); other controllers' rows as they are. A variant is
    merged at every speed once it has several seeds at any, under one label (its seeds over
    every speed), so it stays one line; at a speed a seed missed, the mean of those present."""
    groups: dict[tuple[str, float], list[dict]] = {}
    seeds: dict[str, set[str]] = {}
    for row in rows:
        name = policy_variant(row["controller"])
        groups.setdefault((name, row["speed_mps"]), []).append(row)
        seeds.setdefault(name, set()).add(row["controller"])
    out = []
    for (name, speed), group in groups.items():
        if len(seeds[name]) == 1:
            out.extend(group)
            continue
        merged = {"controller": f"{name} ({len(seeds[name])} seeds)", "speed_mps": speed}
        merged["success_rate"] = float(np.mean([r["success_rate"] for r in group]))
        merged["falls"] = int(sum(r["falls"] for r in group))
        for key in keys:
            means = [r.get(key, math.nan) for r in group]
            finite = [float(v) for v in means if math.isfinite(v)]
            merged[key] = float(np.mean(finite)) if finite else math.nan
            merged[f"{key}_std"] = float(np.std(finite)) if len(finite) > 1 else math.nan
        out.append(merged)
    return out


def _cot_table(terrain: str, speed: float) -> str:
    return f"{terrain}, {speed:g} m/s"


def _cot_speed(episodes: int, only=None) -> dict:
    """One table per course and speed, one row per controller: success, falls and the mean
    and standard deviation over the episodes of each of :data:`COT_KEYS` (NaN values, e.g. of
    an episode that fell before it moved, left out)."""
    from atros_wbc.compare import episode_row
    from atros_wbc.evaluation import evaluate
    from atros_wbc.sim.scenarios import make_scenario

    controllers = list(_selected(cot_controllers(), only))
    if not controllers:
        return {}
    tables: dict[str, list[dict]] = {}
    for terrain in COT_TERRAINS:
        for speed in COT_SPEEDS:
            segments = make_scenario(terrain, seed=0, speed=speed).segments
            results = evaluate(
                terrain, controllers, episodes, 0, speed=speed, policies_dir=POLICIES_DIR
            )
            rows = []
            for name in controllers:
                mine = [episode_row(r, segments) for r in results if r.controller == name]
                row = {
                    "controller": name,
                    "speed_mps": speed,
                    "success_rate": float(np.mean([e["success"] for e in mine])),
                    "falls": int(sum(e["fell"] for e in mine)),
                }
                for key in COT_KEYS:
                    values = [float(e.get(key, math.nan)) for e in mine]
                    finite = [v for v in values if math.isfinite(v)]
                    row[key] = float(np.mean(finite)) if finite else math.nan
                    row[f"{key}_std"] = float(np.std(finite)) if len(finite) > 1 else math.nan
                rows.append(row)
            tables[_cot_table(terrain, speed)] = rows
    return tables


def _cot_rows(tables: dict, terrain: str) -> list[dict]:
    return [r for t, rows in tables.items() if t.startswith(f"{terrain}, ") for r in rows]


def _cot_figure(tables: dict, folder: Path) -> Path:
    from atros_wbc.energy.report import plot_cot_speed

    paths = [
        plot_cot_speed(
            seeds_merged(_cot_rows(tables, t)), Path(folder) / cot_figure_name(t), title=t
        )
        for t in COT_TERRAINS
        if _cot_rows(tables, t)
    ]
    return paths[0]


def _cot_section(data: dict) -> list[str]:
    """Per course: a figure link and a table, controllers x speeds, cells ``elec / mech``
    (mean over the episodes), a controller's failed episodes named."""
    lines: list[str] = []
    for terrain in COT_TERRAINS:
        rows = _cot_rows(data["tables"], terrain)
        if not rows:
            continue
        speeds = sorted({r["speed_mps"] for r in rows})
        names = list(dict.fromkeys(r["controller"] for r in rows))
        lines += [
            f"**{terrain}**: CoT elec / mech per commanded speed (success below 100 % in brackets)",
            "",
            f"![CoT against speed, {terrain}]({cot_figure_name(terrain)})",
            "",
            "| controller | " + " | ".join(f"{v:g} m/s" for v in speeds) + " |",
            "|---" * (len(speeds) + 1) + "|",
        ]
        for name in names:
            cells = []
            for v in speeds:
                r = next((r for r in rows if r["controller"] == name and r["speed_mps"] == v), {})
                cell = f"{_fmt(r.get('cot_elec'), '3')} / {_fmt(r.get('cot_mech'), '3')}"
                if r and r["success_rate"] < 1.0:
                    cell += f" ({_fmt(r['success_rate'], '%')})"
                cells.append(cell)
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


TRACKING_TABLES: tuple[tuple[str, bool], ...] = (
    ("flat", False),
    ("flat", True),
    ("grass", False),
    ("grass", True),
)
"""(terrain, randomized) of the tracking protocol's tables, named ``"<terrain>, nominal"`` or
``"<terrain>, randomized"``."""
TRACKING_FIGURE = "tracking.png"
"""File name of the tracking heat maps, beside the page (:func:`figure_dir`)."""


def _tracking_table(terrain: str, randomized: bool, policy: str = "hybrid") -> str:
    """``"flat, nominal"`` for the shipped hybrid; a candidate's tables are prefixed with its
    name (``"hybrid-recipe: flat, nominal"``)."""
    name = f"{terrain}, {'randomized' if randomized else 'nominal'}"
    return name if policy == "hybrid" else f"{policy}: {name}"


def _tracking(episodes: int, only=None) -> dict:
    from atros_wbc.policy.tracking import command_tracking

    return {
        _tracking_table(terrain, randomized, name): command_tracking(
            POLICIES_DIR / name, terrain, randomized, episodes, seed=0
        )
        for name in _selected(("hybrid", *candidates()), only)
        for terrain, randomized in TRACKING_TABLES
    }


def _tracking_figure(tables: dict, folder: Path) -> Path:
    from atros_wbc.policy.tracking import plot_tracking

    return plot_tracking(tables, Path(folder) / TRACKING_FIGURE)


_GRID = tracking_grid()
_TRACKING_DESCRIPTION = (
    "`command_tracking` (`atros_wbc/policy/tracking.py`): the shipped hybrid holds each command "
    f"(vx, vy, wz) of a grid ({len(_GRID)} commands: vx in "
    f"{{{', '.join(f'{v:g}' for v in TRACKING_VX)}}} m/s, vy in "
    f"{{{', '.join(f'{v:g}' for v in TRACKING_VY)}}} m/s, wz in "
    f"{{{', '.join(f'{v:g}' for v in TRACKING_WZ)}}} rad/s; each axis alone and vx x wz in "
    f"full) for {DEFAULT_DURATION_S:g} s from standstill, all commands in one batch of the "
    "training environment (batch seed 0), the command rewritten every step, heading hold and "
    "pushes off; on the plane and on the grass training grid (start level "
    f"{GRASS_LEVEL}, difficulty {GRASS_LEVEL_DIFFICULTY:.2f}; the grass course's is "
    f"{GRASS_DIFFICULTY:g}), nominal (no randomization, no observation noise) and randomized "
    "(`EVALUATION_RANDOMIZATION`: the default randomization, `RandomizationConfig`, with "
    "the drive-train model errors, `DRIVE_TRAIN_ERRORS`, and observation noise). Over the "
    "samples after "
    f"{DEFAULT_SETTLE_S:g} s of the environments that did not fall, body frame: ratio = mean "
    "measured / commanded per commanded axis (n/a: not commanded); cross-axis = drift on the "
    "axes not commanded, per environment the norm of its mean linear velocity on them "
    "[m/s] and the magnitude of its mean yaw rate [rad/s]; RMSE of the linear velocity "
    "against the command; power = mean bus power of the 16 motors; CoT elec = bus energy / "
    "(m g path length), n/a without a linear command; wheel off = share of the time with a "
    "wheel off the ground (contacts debounced as the mode metrics: lifts and drops). The heat "
    "maps show the vx x wz ratios."
)


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        Protocol(
            "compare-flat",
            "Flat ground at 1.0 m/s: every controller",
            "`compare.py` on `flat` at 1.0 m/s, nominal model, seeds 0 up; CoT = energy / "
            "(m g distance), electrical = the motors' bus energy (copper loss included).",
            20,
            _compare_flat,
        ),
        Protocol(
            "compare-grass",
            "Grass at 1.0 m/s",
            "`compare.py` on `grass` at 1.0 m/s, nominal model, seeds 0 up.",
            20,
            _compare_grass,
        ),
        Protocol(
            "compare-slope",
            f"Slope: {SLOPE_DEG:.0f} deg ramps up and down at {DEFAULT_SPEEDS['slope']} m/s",
            f"`compare.py` on `slope` ({SLOPE_RUN:.0f} m of {SLOPE_DEG:.0f} deg ramp up, a "
            f"plateau, {SLOPE_RUN:.0f} m down) at its default speed, nominal model, seeds 0 up.",
            10,
            _compare_slope,
        ),
        Protocol(
            "compare-stairs",
            "Box stairs (13 cm risers, 0.30 m treads), nominal model",
            "`compare.py` on the three stair courses at 0.5 m/s, nominal model, seeds 0 up: "
            "ascent, descent and whole-course success, time to the landing, share of the "
            "segment's time with a leg lifted, step events.",
            10,
            _compare_stairs,
        ),
        Protocol(
            "stairs-randomized",
            "Box stairs randomized (the policies)",
            "`evaluate_policy` (batched) on the three stair courses at 0.5 m/s with the "
            "evaluation randomization on (`EVALUATION_RANDOMIZATION`: masses, payload, COM, "
            "friction, motor strength and gains, delay, initial state and the drive-train "
            "model errors, joint friction loss, damping, armature and tyre radius; pushes "
            "off), seeds 0 up (selection screens on seeds 1000 up).",
            50,
            _stairs_randomized,
        ),
        Protocol(
            "stairs-neighbours",
            "Each shipped policy's checkpoint and its neighbours, box stairs, randomized",
            "The checkpoints saved either side of each shipped one (committed in "
            "`checkpoints/<run>/`), evaluated as the protocol above (braked wheels braked): a "
            "skill that one checkpoint has and its neighbours lack is not a skill.",
            50,
            _neighbours,
        ),
        Protocol(
            "stairs-geometry",
            "Stair flights the policies were not selected on, randomized",
            "`evaluate_policy` on the stair courses with other risers and treads (training "
            "draws risers 2-22 cm and treads 0.25-0.40 m; selection screens 13 cm / 0.30 m), "
            "ascent forwards and backwards at 0.5 m/s, randomized as `stairs-randomized`, "
            "seeds 0 up.",
            20,
            _stairs_geometry,
        ),
        Protocol(
            "robustness",
            "Robustness on flat ground at 1.0 m/s: the hybrid and the whole-body controllers",
            "The hybrid: `evaluate_robustness`, flat at 1.0 m/s, randomization on, one quantity "
            "fixed per case, seeds 0 up. `wbc-drive` and `wbc-hybrid`: "
            "`atros_wbc.baseline.robustness.evaluate_case` on `flat` at 1.0 m/s, the nominal "
            "model with the same one change per case, seeds 0 up, a quarter of the episodes "
            "(single-robot MuJoCo with the QP at 200 Hz).",
            20,
            _robustness,
        ),
        Protocol(
            "yaw",
            "Yaw-rate response of the hybrid at 1.0 m/s",
            "`yaw_response`: constant (1.0 m/s, 0, yaw rate) on flat, randomization on, "
            "pushes off, means after 2 s over the environments standing, seeds 0 up.",
            4,
            _yaw,
        ),
        Protocol(
            "cot-speed",
            "Cost of transport against speed: flat and grass",
            "`evaluate` (single-robot courses, as `compare.py`) on `flat` and `grass` at "
            f"{', '.join(f'{v:g}' for v in COT_SPEEDS)} m/s, nominal model, seeds 0 up; CoT "
            "elec = bus energy / (m g distance), mech = positive mechanical work / (m g "
            "distance); the figures' error bars are +-1 standard deviation over the episodes "
            "(a learned variant with several training seeds: one line, the mean over its seeds, "
            "the error bars their spread). The learned controllers are the shipped policies of "
            "`assets/policies` and their further training seeds (their cards say how each was "
            "trained).",
            3,
            _cot_speed,
            _cot_figure,
        ),
        Protocol(
            "tracking",
            "Command tracking of the hybrid: held commands on flat and grass",
            _TRACKING_DESCRIPTION,
            4,
            _tracking,
            _tracking_figure,
        ),
    )
}
"""Every protocol by name, in page order."""


REPORT_OUTPUTS = (
    "results",
    "docs/results.md",
    f"docs/{TRACKING_FIGURE}",
    *(f"docs/{cot_figure_name(t)}" for t in COT_TERRAINS),
)
"""What the report itself writes (its changes do not make the measured code dirty)."""


def git_commit(root: Path = ROOT) -> str:
    """The short commit of ``root``'s checkout, with ``+dirty`` when tracked files other than
    the report's own outputs (:data:`REPORT_OUTPUTS`) differ from it: a row measured on
    uncommitted code says so. ``unknown`` outside a git checkout."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
        if not head:
            return "unknown"
        excluded = [f":(exclude){path}" for path in REPORT_OUTPUTS]
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *excluded],
            cwd=root,
            capture_output=True,
            text=True,
        ).stdout.strip()
        return f"{head}+dirty" if changed else head
    except OSError:
        return "unknown"


def run_protocol(
    name: str,
    episodes: int | None = None,
    results_dir: Path = RESULTS_DIR,
    controllers: tuple[str, ...] | None = None,
) -> Path:
    """Run protocol ``name`` (its default episodes if None) and write its JSON file. With
    ``controllers``, only their rows are measured again and replace theirs in the existing
    file (same episodes); the other rows stay, each row keeps the commit that measured it, but
    for those of a candidate or seed policy whose folder is gone (:func:`_absent_policy`)."""
    protocol = PROTOCOLS[name]
    n = protocol.episodes if episodes is None else episodes
    commit = git_commit()
    tables = protocol.run(n, controllers)
    for rows in tables.values():
        for row in rows:
            row["commit"] = commit
    path = results_dir / f"{name}.json"
    versions = stack_versions()
    if controllers is not None and path.exists():
        old = json.loads(path.read_text())
        if old["episodes"] != n:
            raise ValueError(f"{path} holds {old['episodes']} episodes per row, not {n}")
        differ = version_differences(old.get("versions", {}), versions)
        if differ or "versions" not in old:
            raise ValueError(
                f"{path} was measured under another stack ({'; '.join(differ) or 'not recorded'}):"
                " measure every row again (leave out --controllers)"
            )
        for table, rows in old["tables"].items():
            if _absent_policy(table):
                continue
            if any(_row_key(r) is None for r in rows):  # unnamed rows (yaw): the table whole
                tables.setdefault(table, rows)
                continue
            fresh = {_row_key(r): r for r in tables.get(table, [])}
            kept = [fresh.pop(_row_key(r), r) for r in rows if not _absent_policy(str(_row_key(r)))]
            tables[table] = kept + list(fresh.values())
        order = [
            *(t for t in old["tables"] if t in tables),
            *(t for t in tables if t not in old["tables"]),
        ]
        tables = {t: tables[t] for t in order}  # the page keeps its order of tables
    command = f"python experiments/report.py --only {name}"
    if n != protocol.episodes:
        command += f" --episodes {n}"
    payload = {
        "protocol": name,
        "command": command,
        "episodes": n,
        "versions": versions,
        "tables": tables,
    }
    results_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(payload, indent=1, allow_nan=True) + "\n")
    tmp.replace(path)
    if protocol.figure is not None and tables:
        protocol.figure(tables, figure_dir(results_dir))
    return path


def _absent_policy(name: str) -> bool:
    """Whether a table or row name (``"hybrid-recipe"``, ``"hybrid-recipe: flat, nominal"``,
    ``"hybrid-seed1"``) belongs to a candidate or a training-seed policy whose folder is gone
    (shipped or withdrawn): its rows leave the JSON when the protocol measures other rows
    again."""
    policy = name.split(":")[0]
    extra = policy in CANDIDATES or SEED_POLICY.match(policy) is not None
    return extra and policy not in extra_policies()


def _row_key(row: dict):
    """What names a row within its table: its controller, else its case (robustness)."""
    return row.get("controller", row.get("case"))


def figure_dir(results_dir: Path = RESULTS_DIR) -> Path:
    """Where a protocol's figure goes: beside the page, ``docs/``, for the project's own
    results folder; the results folder itself for any other (a results folder elsewhere keeps
    its page beside it: ``--results X --doc X/results.md``)."""
    if Path(results_dir).resolve() == RESULTS_DIR.resolve():
        return DOC_PATH.parent
    return Path(results_dir)


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------
def _fmt(value, kind: str) -> str:
    if not isinstance(value, int | float) or not math.isfinite(value):
        return "n/a"
    return {
        "%": f"{value:.0%}",
        "2": f"{value:.2f}",
        "3": f"{value:.3f}",
        "1": f"{value:.1f}",
        "0": f"{value:.0f}",
    }[kind]


def _table(rows: list[dict], cols: list[tuple[str, str, str]], first: str) -> list[str]:
    """A Markdown table of ``rows`` under ``cols`` (key, title, format); a column that no row
    holds (measured before it existed) is left out."""
    cols = [c for c in cols if any(c[0] in row for row in rows)] if rows else cols
    head = "| " + " | ".join([first, *(title for _, title, _ in cols)]) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for row in rows:
        cells = [str(row.get("controller", row.get("case", "")))]
        cells += [_fmt(row.get(key), kind) for key, _, kind in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


_COMPARE_COLS = [
    ("success_rate", "success", "%"),
    ("falls", "falls", "0"),
    ("mean_speed_mps", "speed m/s", "2"),
    ("tracking_rmse_lin_mps", "tracking RMSE m/s", "2"),
    ("cot_mech", "CoT mech", "3"),
    ("cot_elec", "CoT elec", "3"),
    ("rolling_fraction", "rolling", "%"),
    ("wheel_energy_share", "wheel energy", "%"),
]
_STAIR_COLS = {
    "stairs": [
        ("ascent/completed", "ascent", "%"),
        ("success_rate", "course", "%"),
        ("falls", "falls", "0"),
        ("ascent/time_to_end_s", "landing s", "1"),
        ("ascent/riser_time_s", "s per riser", "2"),
        ("ascent/legs_lifted_fraction", "legs lifted (ascent)", "%"),
        ("ascent/step_events", "steps (ascent)", "1"),
        ("cot_elec", "CoT elec", "3"),
    ],
    "stairs_down": [
        ("descent/completed", "descent", "%"),
        ("success_rate", "course", "%"),
        ("falls", "falls", "0"),
        ("descent/legs_lifted_fraction", "legs lifted (descent)", "%"),
        ("cot_elec", "CoT elec", "3"),
    ],
}
_STAIR_COLS["stairs_backward"] = _STAIR_COLS["stairs"]
_RANDOMIZED_COLS = {
    course: [
        (f"{STAIR_SCORE[course]}_completed", STAIR_SCORE[course], "%"),
        ("success_rate", "course", "%"),
        ("fall_rate", "falls", "%"),
        ("speed_error_mps", "speed error m/s", "3"),
    ]
    for course in STAIR_COURSES
}
_NEIGHBOUR_COLS = [
    ("stairs ascent", "ascent forwards", "%"),
    ("stairs falls", "falls", "%"),
    ("stairs_backward ascent", "ascent backwards", "%"),
    ("stairs_backward falls", "falls", "%"),
    ("stairs_down descent", "descent", "%"),
    ("stairs_down falls", "falls", "%"),
]
_GEOMETRY_COLS = [
    ("stairs ascent", "ascent forwards", "%"),
    ("stairs falls", "falls", "%"),
    ("stairs_backward ascent", "ascent backwards", "%"),
    ("stairs_backward falls", "falls", "%"),
]
_ROBUST_COLS = [
    ("episodes", "episodes", "0"),
    ("success_rate", "success", "%"),
    ("fall_rate", "falls", "%"),
    ("speed_error_mps", "speed error m/s", "3"),
    ("yaw_rate_error_radps", "yaw-rate error rad/s", "3"),
    ("mean_speed_mps", "speed m/s", "2"),
    ("cot_mech", "CoT mech", "3"),
    ("cot_elec", "CoT elec", "3"),
]
_YAW_COLS = [
    ("command_yaw_rate", "commanded rad/s", "2"),
    ("yaw_rate", "measured rad/s", "2"),
    ("speed", "speed m/s", "2"),
    ("falls", "falls", "0"),
]
_TRACKING_COLS = [
    ("ratio_vx", "vx ratio", "2"),
    ("ratio_vy", "vy ratio", "2"),
    ("ratio_wz", "wz ratio", "2"),
    ("cross_lin_mps", "cross-axis m/s", "2"),
    ("cross_yaw_radps", "cross-axis rad/s", "3"),
    ("lin_rmse_mps", "RMSE m/s", "2"),
    ("falls", "falls", "0"),
    ("power_elec_W", "power W", "0"),
    ("cot_elec", "CoT elec", "2"),
    ("lifted_share", "wheel off", "%"),
]


def _moving(row: dict) -> tuple[bool, bool, bool]:
    """Which axes of a tracking row are commanded (vx, vy, wz non-zero)."""
    return row["command_vx"] != 0.0, row["command_vy"] != 0.0, row["command_wz"] != 0.0


_TRACKING_MODES: tuple[tuple[str, Callable[[dict], bool]], ...] = (
    ("standing", lambda r: _moving(r) == (False, False, False)),
    ("straight (vx only)", lambda r: _moving(r) == (True, False, False)),
    ("sideways (vy only)", lambda r: _moving(r) == (False, True, False)),
    ("turning in place", lambda r: _moving(r) == (False, False, True)),
    ("turning while driving", lambda r: _moving(r) == (True, False, True)),
)
"""Kinds of command of the tracking grid, for the page's summary of how the robot moves."""


def _tracking_modes(data: dict) -> list[str]:
    """Per table and kind of command: the mean over its commands of the share of time with a
    wheel off the ground and of the bus power (how the policy turns and what it costs)."""
    kinds = [name for name, _ in _TRACKING_MODES]
    lines = [
        "| table | " + " | ".join(f"{k}: wheel off | power W" for k in kinds) + " |",
        "|---" * (1 + 2 * len(kinds)) + "|",
    ]
    for table, rows in data["tables"].items():
        cells = [table]
        for _, chosen in _TRACKING_MODES:
            picked = [r for r in rows if chosen(r)]
            for key, kind in (("lifted_share", "%"), ("power_elec_W", "0")):
                values = [r[key] for r in picked if math.isfinite(r.get(key, math.nan))]
                cells.append(_fmt(sum(values) / len(values), kind) if values else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _commits(data: dict) -> str:
    found = sorted({r.get("commit", data.get("commit", "?")) for t in data["tables"].values()
                    for r in t})  # fmt: skip
    return ", ".join(found) if found else data.get("commit", "?")


def _stack(data: dict) -> str:
    versions = data.get("versions")
    if not versions:
        return "an unrecorded stack"
    names = {"mujoco": "MuJoCo", "torch": "torch", "onnxruntime": "onnxruntime"}
    return ", ".join(f"{label} {versions[key]}" for key, label in names.items() if key in versions)


def stale_results(results_dir: Path = RESULTS_DIR) -> list[str]:
    """One line per result file measured under another stack than the running one (or under
    an unrecorded one): re-rendering it shows numbers this installation would not reproduce."""
    running = stack_versions()
    lines = []
    for name, data in load_results(results_dir).items():
        if "versions" not in data:
            lines.append(f"{name}: measured under an unrecorded stack")
        elif differ := version_differences(data["versions"], running):
            lines.append(f"{name}: {'; '.join(differ)}")
    return lines


def load_results(results_dir: Path = RESULTS_DIR) -> dict[str, dict]:
    """Every protocol's JSON present in ``results_dir``, by protocol name."""
    out = {}
    for name in PROTOCOLS:
        path = Path(results_dir) / f"{name}.json"
        if path.exists():
            out[name] = json.loads(path.read_text())
    return out


def _ratio(rows: list[dict], a: str, b: str, key: str = "cot_elec") -> float:
    by = {r["controller"]: r for r in rows}
    if a not in by or b not in by:
        return math.nan
    num, den = by[a].get(key, math.nan), by[b].get(key, math.nan)
    return num / den if den and math.isfinite(den) else math.nan


def _policy_targets(
    results: dict[str, dict], policy: str = "hybrid", who: str | None = None
) -> list[tuple]:
    """The hybrid's targets that the JSON can judge for ``policy`` (the shipped hybrid or a
    candidate): (target, wanted, measured, judge, format), the target named with ``who``
    (default ``policy``) where it names the policy; a target whose protocol holds no row of
    ``policy`` is left out. The shipped hybrid's also judge its committed neighbours and carry
    the whole-body controllers' targets."""
    who = policy if who is None else who
    rows: list[tuple[str, str, float, Callable[[float], bool], str]] = []
    if "stairs-randomized" in results:
        t = results["stairs-randomized"]["tables"]
        get = {c: {r["controller"]: r for r in t[c]}.get(policy) for c in t}
        if all(get.values()):
            rows += [
                ("forward ascent, randomized", ">= 90 %", get["stairs"]["ascent_completed"],
                 lambda v: v >= 0.9, "%"),
                ("backward ascent, randomized", ">= 80 %",
                 get["stairs_backward"]["ascent_completed"], lambda v: v >= 0.8, "%"),
                ("descent, randomized", ">= 95 %", get["stairs_down"]["descent_completed"],
                 lambda v: v >= 0.95, "%"),
                ("descent falls, randomized", "0", get["stairs_down"]["fall_rate"],
                 lambda v: v == 0.0, "%"),
                ("whole course (up and down), randomized", ">= 80 %",
                 get["stairs"]["success_rate"], lambda v: v >= 0.8, "%"),
            ]  # fmt: skip
    if "stairs-geometry" in results:
        steep = {_geometry_label(*flight) for flight in STEEP_GEOMETRIES}
        for row in results["stairs-geometry"]["tables"].get(policy, []):
            if row["controller"].startswith(("12 cm", "14 cm")):
                for course, label in (("stairs", "forwards"), ("stairs_backward", "backwards")):
                    rows.append((f"ascent {label}, {row['controller']}, randomized", ">= 80 %",
                                 row[f"{course} ascent"], lambda v: v >= 0.8, "%"))  # fmt: skip
            elif row["controller"] in steep:
                rows.append((f"ascent forwards, steep {row['controller']}, randomized", ">= 90 %",
                             row["stairs ascent"], lambda v: v >= 0.9, "%"))  # fmt: skip
    if "stairs-neighbours" in results:
        for row in results["stairs-neighbours"]["tables"].get(policy, []):
            if "(shipped)" in row["controller"]:
                continue
            worst = min(row["stairs ascent"] / 0.9, row["stairs_backward ascent"] / 0.8)
            rows.append((f"neighbour {row['controller']}: worst ascent / its target", ">= 0.80",
                         worst, lambda v: v >= 0.8, "2"))  # fmt: skip
    if "compare-stairs" in results:
        down = {r["controller"]: r for r in results["compare-stairs"]["tables"]["stairs_down"]}
        if policy in down:
            lifted = down[policy].get("descent/legs_lifted_fraction", math.nan)
            rows.append(("legs lifted in the descent, nominal", "<= 5 %", lifted,
                         lambda v: v <= 0.05, "%"))  # fmt: skip
    if policy == "hybrid":
        rows += _wbc_targets(results)
    if "compare-flat" in results:
        flat = results["compare-flat"]["tables"]["flat"]
        mine = {r["controller"]: r for r in flat}.get(policy)
        if mine is not None:
            rows += [
                (f"CoT elec {who} / no-energy, flat 1.0 m/s", "<= 0.80",
                 _ratio(flat, policy, "no-energy"), lambda v: v <= 0.8, "2"),
                (f"CoT elec {who} / wbc-drive, flat 1.0 m/s", "<= 1.50",
                 _ratio(flat, policy, "wbc-drive"), lambda v: v <= 1.5, "2"),
                (f"CoT elec {who} / legged, flat 1.0 m/s", "<= 0.33",
                 _ratio(flat, policy, "legged"), lambda v: v <= 1 / 3, "2"),
                (f"tracking RMSE {who}, flat 1.0 m/s", "<= 0.10 m/s",
                 mine.get("tracking_rmse_lin_mps", math.nan), lambda v: v <= 0.1, "2"),
            ]  # fmt: skip
    if "tracking" in results:
        rows += _tracking_targets(results["tracking"]["tables"], policy)
    return rows


def _verdict(value: float, ok: Callable[[float], bool]) -> str:
    return "met" if math.isfinite(value) and ok(value) else "**missed**"


def _targets(results: dict[str, dict]) -> list[str]:
    """The issue's targets that the JSON can judge: measured value and met or missed."""
    rows = _policy_targets(results, "hybrid")
    if not rows:
        return []
    lines = ["| target | wanted | measured | |", "|---|---|---|---|"]
    for name, wanted, value, ok, kind in rows:
        lines.append(f"| {name} | {wanted} | {_fmt(value, kind)} | {_verdict(value, ok)} |")
    return lines


def _target_key(name: str) -> str:
    """A target row's name without its worst command (which differs between policies)."""
    return name.split(", worst ")[0]


def _candidate_targets(results: dict[str, dict], candidate: str) -> list[str]:
    """``candidate``'s targets beside the shipped hybrid's, row by row (the same protocols,
    seeds and episodes): both measurements and the candidate's verdict."""
    neutral = "the policy"
    shipped = {_target_key(r[0]): r for r in _policy_targets(results, "hybrid", neutral)}
    rows = _policy_targets(results, candidate, neutral)
    if not rows:
        return []
    lines = [f"| target | wanted | shipped hybrid | {candidate} | |", "|---|---|---|---|---|"]
    for name, wanted, value, ok, kind in rows:
        other = shipped.get(_target_key(name))
        before = _fmt(other[2], other[4]) if other else "n/a"
        lines.append(
            f"| {name} | {wanted} | {before} | {_fmt(value, kind)} | {_verdict(value, ok)} |"
        )
    return lines


WBC_TARGETS: tuple[tuple[str, str, str, str, float], ...] = (
    ("compare-slope", "slope", "wbc-drive", "success_rate", 0.9),
    ("compare-slope", "slope", "wbc-hybrid", "success_rate", 0.9),
    ("compare-stairs", "stairs", "wbc-hybrid", "ascent/completed", 0.8),
    ("compare-stairs", "stairs", "wbc-hybrid", "success_rate", 0.8),
    ("compare-stairs", "stairs_backward", "wbc-hybrid", "ascent/completed", 0.8),
    ("compare-stairs", "stairs_down", "wbc-hybrid", "success_rate", 0.95),
)
"""Issue 40's targets for the model-based controllers, nominal model: (protocol, course,
controller, key, least value); each course's falls are judged beside its success on the slope."""


def _wbc_targets(results: dict[str, dict]) -> list[tuple]:
    """The whole-body controllers' success targets (:data:`WBC_TARGETS`) and the slope's
    no-fall target, from the stored compare tables."""
    out: list[tuple] = []
    for protocol, course, name, key, least in WBC_TARGETS:
        if protocol not in results:
            continue
        row = {r["controller"]: r for r in results[protocol]["tables"].get(course, [])}.get(name)
        if row is None:
            continue
        what = {"success_rate": "success", "ascent/completed": "ascent"}[key]
        if course == "stairs" and key == "success_rate":
            what = "whole course"
        out.append((f"{name} {course} {what}, nominal", f">= {least * 100:.0f} %",
                    row.get(key, math.nan), lambda v, least=least: v >= least, "%"))  # fmt: skip
        if course == "slope":
            out.append((f"{name} slope falls, nominal", "0", float(row.get("falls", math.nan)),
                        lambda v: v == 0, "0"))  # fmt: skip
    return out


def _worst(rows: list[dict], key: str, chosen: Callable[[dict], bool], ratio: bool):
    """The worst ``key`` of the ``chosen`` tracking rows and its command: the ratio farthest
    from 1 (``ratio``) or the largest error; NaN (and that command) when one is NaN (every
    environment of it fell), NaN and no command when none is chosen."""
    picked = [(r.get(key, math.nan), r["controller"]) for r in rows if chosen(r)]
    if not picked:
        return math.nan, ""
    for value, label in picked:
        if not math.isfinite(value):
            return math.nan, label
    return max(picked, key=lambda p: abs(p[0] - 1.0) if ratio else p[0])


def _tracking_targets(tables: dict[str, list[dict]], policy: str = "hybrid") -> list[tuple]:
    """Issue 37's tracking targets on ``policy``'s flat tables, nominal and randomized: each
    with the worst command of those it covers."""
    out: list[tuple] = []
    for randomized in (False, True):
        rows = tables.get(_tracking_table("flat", randomized, policy))
        table = _tracking_table("flat", randomized)  # the row's name: the same for every policy
        if not rows:
            continue
        checks = [
            ("yaw ratio, wz +-0.5 to +-1.5 rad/s at vx 0-1.5 m/s", "0.8-1.2", "ratio_wz", True,
             lambda r: r["command_vx"] in (0.0, 0.5, 1.0, 1.5) and r["command_vy"] == 0.0
             and abs(r["command_wz"]) in (0.5, 1.0, 1.5),
             lambda v: 0.8 <= v <= 1.2, "2"),
            ("lateral ratio, vy +-0.3 and +-0.5 m/s", "0.7-1.3", "ratio_vy", True,
             lambda r: _moving(r) == (False, True, False) and abs(r["command_vy"]) in (0.3, 0.5),
             lambda v: 0.7 <= v <= 1.3, "2"),
            ("forward RMSE, vx 0.5-1.5 m/s straight", "<= 0.10 m/s", "lin_rmse_mps", False,
             lambda r: _moving(r) == (True, False, False) and r["command_vx"] in (0.5, 1.0, 1.5),
             lambda v: v <= 0.1, "2"),
            ("forward ratio at vx 2.0 m/s (1.8 m/s reached)", ">= 0.90", "ratio_vx", True,
             lambda r: _moving(r) == (True, False, False) and r["command_vx"] == 2.0,
             lambda v: v >= 0.9, "2"),
            ("yaw drift under a straight command (vx > 0)", "<= 0.05 rad/s", "cross_yaw_radps",
             False, lambda r: _moving(r) == (True, False, False) and r["command_vx"] > 0.0,
             lambda v: v <= 0.05, "3"),
        ]  # fmt: skip
        for name, wanted, key, ratio, chosen, ok, kind in checks:
            value, label = _worst(rows, key, chosen, ratio)
            where = f", worst {label}" if label else ""
            out.append((f"{name}, {table}{where}", wanted, value, ok, kind))
        # the ratios above are over the environments standing: a fall is a miss of its own
        falls = float(sum(r["falls"] for r in rows))
        out.append((f"falls, every command of the grid, {table}", "0", falls,
                    lambda v: v == 0.0, "0"))  # fmt: skip
    return out


PREVIOUS_DIR = RESULTS_DIR / "before-physics-correction"
"""The compare protocols' JSON as measured before the physics and energy correction of
2026-12 (``git show 96c4ba6:results/<protocol>.json``): :func:`_moved` renders what changed."""
MOVED_WHY = (
    "Why: the single-robot simulator of every evaluation applied the motor law explicitly, "
    "once per 5 ms physics step, where training runs it inside MuJoCo's implicit actuators; a "
    "braked wheel (the legged policy's kd 5 N m s/rad on 0.011 kg m^2) then "
    "chattered into torque saturation and its brakes did positive work. The law now runs "
    'inside the actuators in every path (docs/model.md "Actuation"). The motors have a '
    'torque-speed envelope (docs/model.md "Motors"), and the electrical model takes k_t '
    "at the pack's nominal 29.6 V with the effective resistance 1.5 R_phase (docs/energy.md): "
    "copper loss per N m^2 fell by 17 % at hip, thigh and wheel."
)


def replaced_policies(
    previous_dir: Path = PREVIOUS_DIR, policies_dir: Path = POLICIES_DIR
) -> dict[str, dict]:
    """The learned controllers whose shipped policy is not the one the previous measurement
    ran (``policies.json`` in ``previous_dir``: each policy's ``training`` record then), by
    name, with the record then; a policy recorded then and gone now counts as replaced."""
    path = Path(previous_dir) / "policies.json"
    if not path.exists():
        return {}
    then = json.loads(path.read_text())["training"]
    out = {}
    for name, training in then.items():
        meta = Path(policies_dir) / name / "policy.json"
        if not meta.exists() or json.loads(meta.read_text()).get("training") != training:
            out[name] = training
    return out


def _moved(
    results: dict[str, dict],
    previous_dir: Path = PREVIOUS_DIR,
    policies_dir: Path = POLICIES_DIR,
) -> list[str]:
    """Before and after the physics correction: each compare row's speed and cost of
    transport in the previous measurement (:data:`PREVIOUS_DIR`) and now. A learned
    controller whose policy has been replaced since (:func:`replaced_policies`; ``+safety``
    rows with it) is left out, with a line saying so: its change is not the physics'."""
    previous = load_results(previous_dir) if Path(previous_dir).is_dir() else {}
    replaced = replaced_policies(previous_dir, policies_dir)
    lines = [
        "| protocol | course | controller | speed m/s before | now | CoT mech before | now | "
        "CoT elec before | now |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, old in previous.items():
        if name not in results:
            continue
        for table, rows in old["tables"].items():
            now = {r["controller"]: r for r in results[name]["tables"].get(table, [])}
            for row in rows:
                new = now.get(row["controller"])
                if new is None or "cot_elec" not in row:
                    continue
                if policy_variant(row["controller"].removesuffix("+safety")) in replaced:
                    continue
                cells = [name, table, row["controller"]]
                for key, kind in (("mean_speed_mps", "2"), ("cot_mech", "3"), ("cot_elec", "3")):
                    cells += [_fmt(row.get(key), kind), _fmt(new.get(key), kind)]
                lines.append("| " + " | ".join(cells) + " |")
    if len(lines) <= 2:
        return []
    if replaced:
        then = ", ".join(
            f"`{n}` (then {t['run'] + ' ' if 'run' in t else ''}`{t['checkpoint']}` on "
            f"`{t['terrain']}`)"
            for n, t in replaced.items()
        )
        lines += ["", f"Left out, their policies replaced since: {then}."]
    return lines


ABLATION_SOURCES: tuple[tuple[str, str, str], ...] = (
    ("flat 1.0 m/s", "compare-flat", "flat"),
    ("grass 1.0 m/s", "compare-grass", "grass"),
    (f"slope {SLOPE_DEG:.0f} deg", "compare-slope", "slope"),
    ("stairs up forwards", "compare-stairs", "stairs"),
    ("stairs up backwards", "compare-stairs", "stairs_backward"),
    ("stairs down", "compare-stairs", "stairs_down"),
)
"""(label, protocol, table) of the ablation section's terrains: the compare protocols' rows."""
ABLATION_CONTROLLERS: tuple[str, ...] = (*LEARNED, "wbc-drive", "wbc-step", "wbc-hybrid")
"""Controllers of the ablation section, in order; a learned one's training seeds are the rows
``<name>`` (the recipe's seed) and ``<name>-seed<k>``."""
CLAIM_SUCCESS = 0.9
"""Success rate [-] both sides of a claim must reach on a terrain for its ratio to count: an
energy ratio between a controller that crosses and one that falls compares nothing."""
_SEED_ROW = re.compile(r"^(?P<name>.+)-seed(?P<seed>\d+)$")


def _success(row: dict, table: str) -> float:
    """The scored success of a compare row: the segment's completion on a stair course
    (ascent, or descent on the way down), the whole course elsewhere."""
    score = STAIR_SCORE.get(table)
    return float(row.get(f"{score}/completed", math.nan) if score else row["success_rate"])


def _seed_groups(rows: list[dict]) -> dict[str, list[dict]]:
    """Rows per controller of :data:`ABLATION_CONTROLLERS`, its training seeds together."""
    groups: dict[str, list[dict]] = {name: [] for name in ABLATION_CONTROLLERS}
    for row in rows:
        found = _SEED_ROW.match(row["controller"])
        name = found["name"] if found else row["controller"]
        if name in groups:
            groups[name].append(row)
    return {k: v for k, v in groups.items() if v}


def _mean(rows: list[dict], key: str, table: str) -> float:
    values = [_success(r, table) if key == "success" else r.get(key, math.nan) for r in rows]
    finite = [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


_ABLATION_COLS = (
    ("success", "success", "%"),
    ("falls", "falls", "0"),
    ("mean_speed_mps", "speed m/s", "2"),
    ("cot_mech", "CoT mech", "3"),
    ("cot_elec", "CoT elec", "3"),
    ("rolling_fraction", "rolling", "%"),
    ("wheel_energy_share", "wheel energy", "%"),
)


def _ablation(results: dict[str, dict]) -> list[str]:
    """Per terrain and controller (seeds: mean, then each seed's row): the ablation table."""
    lines = [
        "| terrain | controller | seeds | " + " | ".join(c[1] for c in _ABLATION_COLS) + " |",
        "|---" * (len(_ABLATION_COLS) + 3) + "|",
    ]
    found = False
    for label, protocol, table in ABLATION_SOURCES:
        rows = results.get(protocol, {}).get("tables", {}).get(table)
        if not rows:
            continue
        for name, group in _seed_groups(rows).items():
            found = True
            members = [("mean" if len(group) > 1 else "1", group)]
            if len(group) > 1:
                members += [(r["controller"], [r]) for r in group]
            for seeds, part in members:
                cells = [_fmt(_mean(part, key, table), kind) for key, _, kind in _ABLATION_COLS]
                lines.append(f"| {label} | {name} | {seeds} | " + " | ".join(cells) + " |")
    return lines if found else []


def _ablation_controllers(results: dict[str, dict]) -> list[str]:
    """The controllers of the ablation table in order of first appearance (seeds grouped)."""
    names: dict[str, None] = {}
    for _, protocol, table in ABLATION_SOURCES:
        rows = results.get(protocol, {}).get("tables", {}).get(table) or []
        names.update(dict.fromkeys(_seed_groups(rows)))
    return list(names)


def _claim_row(claim: str, label: str, rows: list[dict], a: str, b: str, table: str) -> str:
    """One claim on one terrain: ``a``'s electrical CoT against ``b``'s (seed means), counted
    when both succeed in at least :data:`CLAIM_SUCCESS`; holds when the ratio is below 1."""
    groups = _seed_groups(rows)
    sa, sb = (_mean(groups.get(n, []), "success", table) for n in (a, b))
    ca, cb = (_mean(groups.get(n, []), "cot_elec", table) for n in (a, b))
    counted = min(sa, sb) >= CLAIM_SUCCESS
    ratio = ca / cb if counted and cb > 0 else math.nan
    if not counted:
        verdict = f"not compared: success {_fmt(sa, '%')} / {_fmt(sb, '%')}"
    else:
        verdict = "holds" if ratio < 1.0 else "does not hold"
    return (
        f"| {claim} | {label} | {a} {_fmt(ca, '3')} ({_fmt(sa, '%')}) | "
        f"{b} {_fmt(cb, '3')} ({_fmt(sb, '%')}) | {_fmt(ratio, '2')} | {verdict} |"
    )


def _claims(results: dict[str, dict]) -> list[str]:
    """The paper's claims as rows (electrical CoT ratio per terrain): energy-aware against
    no-energy, hybrid against legged, hybrid against the model-based controller that does
    best there (the lowest CoT among those succeeding)."""
    lines = [
        "| claim | terrain | hybrid CoT elec (success) | other CoT elec (success) | ratio | "
        "reading |",
        "|---|---|---|---|---|---|",
    ]
    found = False
    for label, protocol, table in ABLATION_SOURCES:
        rows = results.get(protocol, {}).get("tables", {}).get(table)
        if not rows:
            continue
        groups = _seed_groups(rows)
        if "hybrid" not in groups:
            continue
        found = True
        for claim, other in (
            ("energy-aware vs no-energy", "no-energy"),
            ("hybrid vs legged", "legged"),
        ):
            if other in groups:
                lines.append(_claim_row(claim, label, rows, "hybrid", other, table))
        wbc = [
            n
            for n in ("wbc-drive", "wbc-step", "wbc-hybrid")
            if n in groups and _mean(groups[n], "success", table) >= CLAIM_SUCCESS
        ]
        best = min(wbc, key=lambda n: _mean(groups[n], "cot_elec", table), default=None)
        if best is not None:
            lines.append(_claim_row("hybrid vs the WBC", label, rows, "hybrid", best, table))
        else:
            lines.append(
                f"| hybrid vs the WBC | {label} | - | no WBC mode succeeds in "
                f"{CLAIM_SUCCESS:.0%} | n/a | not compared |"
            )
    return lines if found else []


def provenance(name: str) -> tuple[str, float]:
    """How the policy folder ``name`` was trained: its recipe and stage (``"hybrid, polish"``;
    ``"none"`` for a policy of an earlier lineage, :func:`~atros_wbc.policy.card.policy_recipe`)
    and its environment steps over all its stages [-] (its curve's last row; NaN without one)."""
    from atros_wbc.policy.card import policy_recipe

    found = policy_recipe(POLICIES_DIR / name)
    recipe = "none" if found is None else f"{found[0].run_name}, {found[1].name}"
    curve = POLICIES_DIR / name / "learning_curve.csv"
    steps = math.nan
    if curve.is_file():
        with curve.open() as f:
            rows = list(csv.DictReader(f))
        steps = float(rows[-1]["env_steps"]) if rows else math.nan
    return recipe, steps


def _no_recipe_note(controllers: list[str]) -> list[str]:
    """A sentence on the learned controllers of the ablation that no recipe trained (their rows
    measure another budget and world than the recipe's), or nothing."""
    lines = []
    for name in (n for n in shipped() if n in controllers):
        recipe, steps = provenance(name)
        if recipe == "none":
            meta = json.loads((POLICIES_DIR / name / "policy.json").read_text())
            terrain = meta.get("training", {}).get("terrain", "n/a")
            lines.append(
                f"`{name}` is not yet a recipe's run: its policy trained on {steps / 1e6:.1f} M "
                f"environment steps, its last stage on `{terrain}`, so its rows compare another "
                "budget and world than the recipe's (the cards below say what each policy is)."
            )
    return lines


def _cards() -> list[str]:
    lines = ["| policy | card | recipe, stage | env steps | checkpoint | flat 1.0 m/s success | "
             "stairs ascent | descent |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in (*LEARNED, *candidates()):
        policy = POLICIES_DIR / name
        meta = json.loads((policy / "policy.json").read_text())
        evals = json.loads((policy / "evaluation.json").read_text())
        flat = next((v for k, v in evals.items() if k.startswith("flat 1.0")), {})
        up = next((v for k, v in evals.items() if k.startswith("stairs ")), {})
        down = next((v for k, v in evals.items() if k.startswith("stairs_down")), {})
        recipe, steps = provenance(name)
        lines.append(
            f"| {name} | [training_card.md](../assets/policies/{name}/training_card.md) | "
            f"{recipe} | {steps / 1e6:.1f} M | "
            f"{meta.get('training', {}).get('checkpoint', 'n/a')} | "
            f"{_fmt(flat.get('success_rate'), '%')} | {_fmt(up.get('ascent_completed'), '%')} | "
            f"{_fmt(down.get('descent_completed'), '%')} |"
        )
    return lines


def render(results_dir: Path = RESULTS_DIR) -> str:
    """``docs/results.md`` from the JSON files in ``results_dir``."""
    results = load_results(results_dir)
    out = [
        "# Results",
        "",
        "Current measured numbers of the shipped controllers. Generated by `python "
        "experiments/report.py` from `results/*.json` (each table names the command that "
        "regenerates it); `tests/test_report.py` checks that this page is what the JSON "
        "renders to. How the policies were trained, stage by stage: "
        "[training-log.md](training-log.md).",
        "",
    ]
    targets = _targets(results)
    if targets:
        out += [
            "## Targets",
            "",
            "Issue targets the protocols below can judge: the hybrid policy's, and the "
            "whole-body controllers' where a row names one.",
            "",
        ]
        out += [*targets, ""]
    for candidate in CANDIDATES:
        lines = _candidate_targets(results, candidate)
        if lines:
            out += [
                f"### The recipe's candidate: {candidate}",
                "",
                f"`assets/policies/{candidate}`: the hybrid recipe's selected checkpoint (its "
                "card names it), measured by the same protocols, seeds and episodes as the "
                "shipped hybrid beside it. It replaces the shipped hybrid once it meets every "
                "target; until then both are measured. Rows the candidate's protocols did not "
                "measure are left out.",
                "",
                *lines,
                "",
            ]
    ablation, claims = _ablation(results), _claims(results)
    if ablation:
        out += [
            "## Ablation and the paper's claims",
            "",
            "Per terrain and controller, from the compare protocols below (nominal model, "
            "seeds 0 up; a learned controller's training seeds as their mean and one row each). "
            "Success: the whole course, on the stair courses the scored segment (ascent, "
            "descent); rolling: share of the time with every wheel on the ground; wheel "
            "energy: the wheels' share of the positive mechanical work.",
            "",
            *ablation,
            "",
            *(
                line
                for note in _no_recipe_note(_ablation_controllers(results))
                for line in (note, "")
            ),
            "The paper's claims, electrical cost of transport (hybrid / other; below 1: the "
            f"hybrid is cheaper), counted where both succeed in at least {CLAIM_SUCCESS:.0%}; "
            "against the WBC, the model-based mode with the lowest CoT among those that "
            "succeed there.",
            "",
            *claims,
            "",
        ]
    moved = _moved(results)
    if moved:
        out += [
            "## What the physics correction moved",
            "",
            "The compare rows as measured before the correction of 2026-12 (commit 96c4ba6, "
            "`results/before-physics-correction/`) and now, same seeds and episodes. "
            f"{MOVED_WHY}",
            "",
            *moved,
            "",
        ]
    for name, protocol in PROTOCOLS.items():
        if name not in results:
            continue
        data = results[name]
        out += [
            f"## {protocol.title}",
            "",
            f"{protocol.description} {data['episodes']} episodes per row; `{data['command']}` "
            f"(measured at commit {_commits(data)} under {_stack(data)}).",
            "",
        ]
        if name == "tracking":
            out += [
                f"![Tracking ratios over vx x wz, each table]({TRACKING_FIGURE})",
                "",
                "How it moves, per kind of command (means over the commands of each kind):",
                "",
                *_tracking_modes(data),
                "",
            ]
        if name == "cot-speed":
            out += _cot_section(data)
            continue
        for table, rows in data["tables"].items():
            if name.startswith("compare-stairs"):
                cols, first = _STAIR_COLS[table], "controller"
            elif name == "stairs-randomized":
                cols, first = _RANDOMIZED_COLS[table], "policy"
            elif name == "stairs-neighbours":
                cols, first = _NEIGHBOUR_COLS, "checkpoint"
            elif name == "stairs-geometry":
                cols, first = _GEOMETRY_COLS, "riser / tread"
            elif name == "robustness":
                cols, first = _ROBUST_COLS, "case"
            elif name == "yaw":
                cols, first = _YAW_COLS, "policy"
                rows = [{"controller": table, **r} for r in rows]
            elif name == "tracking":
                cols, first = _TRACKING_COLS, "command (vx m/s, vy m/s, wz rad/s)"
            else:
                cols, first = _COMPARE_COLS, "controller"
            if len(data["tables"]) > 1 or name.startswith("compare-stairs"):
                out += [f"**{table}**", ""]
            out += [*_table(rows, cols, first), ""]
    out += [
        "## Shipped policy cards",
        "",
        "Each card (`python experiments/evaluate.py POLICY --card`, seeds 100 up, "
        "randomization on) holds the training record and its own evaluation table, rendered "
        "from the policy's `evaluation.json`.",
        "",
        *_cards(),
        "",
    ]
    return "\n".join(out)


def write_doc(results_dir: Path = RESULTS_DIR, doc: Path = DOC_PATH) -> Path:
    doc.write_text(render(results_dir))
    return doc
