"""Controllers side by side on one scenario, with energy reports: ``experiments/compare.py``.

Writes into an output folder (built in ``<out>.partial`` and renamed only when complete):
``summary.csv`` (one row per controller, means over episodes), ``episodes.csv`` (one row per
episode), ``trajectories/<controller>_seed<k>.csv`` (per-step logs in the shared schema) and PNG
plots (power, CoT bars, speed tracking, mode usage, base height over the terrain profile).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from atros_wbc.energy import report
from atros_wbc.energy.summary import summarize
from atros_wbc.evaluation import (
    POLICIES_DIR,
    PRIVILEGED_TERRAIN,
    TERRAIN_INPUT,
    EpisodeResult,
    evaluate,
    make_controller,
)
from atros_wbc.robot.model import wheel_positions_base
from atros_wbc.robot.state import quat_rotate
from atros_wbc.robot.views import set_pose
from atros_wbc.sim.scenarios import (
    STAIR_SCENARIOS,
    StairGeometry,
    make_scenario,
    segments_reached,
)

OUTPUT_MARKER = ".compare-output"
"""File that marks a folder written by :func:`run_comparison` (which alone may replace it)."""
PROFILE_STEP = 0.005
"""Sampling step of the terrain profile under the base-height plot [m]."""

SUMMARY_KEYS = (
    "success_rate",
    "falls",
    "mean_speed_mps",
    "tracking_rmse_lin_mps",
    "tracking_rmse_yaw_radps",
    "distance_m",
    "work_pos_J",
    "energy_elec_J",
    "cot_mech",
    "cot_elec",
    "wheel_energy_share",
    "rolling_fraction",
    "legs_lifted_fraction",
    "wheel_drop_fraction",
    "step_events",
    "drop_events",
    "safety_interventions",
    "shift_s",
    "swing_s",
)


SEGMENT_KEYS = (
    "completed",
    "time_to_end_s",
    "riser_time_s",
    "legs_lifted_fraction",
    "step_events",
)
"""Per-segment keys averaged into the summary (``"<segment>/<key>"``)."""

COURSE_SEGMENTS = ("ascent", "descent")
"""Segments of the stair courses that :func:`format_segment_table` reports."""


def trailing_wheel_x(log) -> np.ndarray:
    """``(T,)`` world x [m] of the trailing wheel centre (the smallest x of the four) from the
    log's base pose and joint positions (this package's forward kinematics)."""
    if not len(log):
        return np.zeros(0)
    wheels_b = wheel_positions_base(log.q)  # (T, 4, 3) trunk frame
    quat = np.repeat(log.base_quat[:, None, :], wheels_b.shape[1], axis=1)
    world = quat_rotate(quat, wheels_b) + log.base_pos[:, None, :]
    return world[:, :, 0].min(axis=1)


def segments_completed(
    log, segments: dict[str, tuple[float, float]], success: bool = False
) -> dict[str, float]:
    """``{"<segment>/completed": 0 or 1, "<segment>/time_to_end_s": t}``: whether the whole
    robot (its trailing wheel centre, :func:`trailing_wheel_x`) passed each segment's end
    (world x [m]; for stairs, ``ascent/completed`` is the ascent's success whatever follows) and
    when it first did [s from the start] (NaN if never). A ``success`` (the base reached the
    goal, which ends the episode) completes every segment, at the latest at the last sample."""
    x = trailing_wheel_x(log)
    farthest = float(np.max(x)) if x.size else -math.inf
    reached = segments_reached(farthest, segments)
    out: dict[str, float] = {}
    for name, done in reached.items():
        out[f"{name}/completed"] = int(done or success)
        end = segments[name][1]
        first = np.flatnonzero(x >= end)
        if first.size:
            out[f"{name}/time_to_end_s"] = float(log.time[first[0]])
        else:
            out[f"{name}/time_to_end_s"] = float(log.time[-1]) if success and len(log) else math.nan
    return out


def episode_row(result: EpisodeResult, segments: dict, risers: int | None = None) -> dict:
    """One episode's row: outcome, segments (:func:`segments_completed`) and energy metrics.
    With the flight's ``risers`` (a course with ``approach`` and ``ascent`` segments), also
    ``ascent/riser_time_s``: the time per riser of the climb [s], from the trailing wheel
    passing the first riser to its passing the last, over the ``risers - 1`` treads between
    (NaN when the ascent was not completed). A controller with a step planner (the whole-body
    controller's hybrid mode) adds ``shift_s`` and ``swing_s``: its time in support shifts and
    in swings over the episode [s] (the rest it drove)."""
    metrics = summarize(result.log, segments=segments)
    row = {
        "controller": result.controller,
        "scenario": result.scenario,
        "seed": result.seed,
        "success": int(result.success),
        "fell": int(result.fell),
        "duration_s": result.duration_s,
        "safety_interventions": result.interventions,
        **segments_completed(result.log, segments, result.success),
        **metrics,
    }
    if result.phase_time is not None:  # the step planner's time shifting and swinging [s]
        row["shift_s"] = result.phase_time["shift"]
        row["swing_s"] = result.phase_time["swing"]
    if risers is not None and risers > 1 and {"approach", "ascent"} <= segments.keys():
        flight = row["ascent/time_to_end_s"] - row["approach/time_to_end_s"]
        row["ascent/riser_time_s"] = flight / (risers - 1)
    return row


def summary_rows(episodes: list[dict], controllers: list[str]) -> list[dict]:
    """Mean over episodes per controller (NaN-aware), plus each controller's electrical CoT
    relative to the legged references present (``legged`` policy, ``wbc-step`` trot)."""
    rows = []
    for name in controllers:
        mine = [e for e in episodes if e["controller"] == name]
        row = {"controller": name, "episodes": len(mine)}
        row["privileged_terrain"] = int(name in PRIVILEGED_TERRAIN)  # reads the exact map
        row["terrain_input"] = TERRAIN_INPUT.get(name, "blind")  # what it knows of the ground
        row["success_rate"] = float(np.mean([e["success"] for e in mine]))
        row["falls"] = int(sum(e["fell"] for e in mine))
        completed = [k for k in mine[0] if k.endswith("/completed")] if mine else []
        for key in completed:
            row[key] = float(np.mean([e[key] for e in mine]))
        per_segment = [
            k for k in (mine[0] if mine else {}) if "/" in k and k.split("/", 1)[1] in SEGMENT_KEYS
        ]
        for key in per_segment:
            if key in row:
                continue
            finite = [float(e[key]) for e in mine if math.isfinite(float(e.get(key, math.nan)))]
            row[key] = float(np.mean(finite)) if finite else math.nan
        for key in SUMMARY_KEYS:
            if key in row:
                continue
            values = [e.get(key, math.nan) for e in mine]
            values = [float(v) for v in values if isinstance(v, int | float)]
            finite = [v for v in values if math.isfinite(v)]
            row[key] = float(np.mean(finite)) if finite else math.nan
        rows.append(row)
    by_name = {r["controller"]: r for r in rows}
    for reference in ("legged", "wbc-step"):  # the learned and the model-based legged gait
        cot = by_name.get(reference, {}).get("cot_elec", math.nan)
        key = f"cot_elec_vs_{reference.replace('-', '_')}"
        for row in rows:
            row[key] = row["cot_elec"] / cot if cot else math.nan
    return rows


def run_comparison(
    terrain: str,
    controllers: list[str],
    episodes: int,
    seed: int,
    out_dir: Path,
    duration: float | None = None,
    speed: float | None = None,
    policies_dir: Path = POLICIES_DIR,
    progress=None,
    render: bool = False,
    notify=print,
    stairs: StairGeometry | None = None,
) -> list[dict]:
    """Run everything and write the output folder; returns the summary rows. With ``render``,
    offscreen snapshots too (or a note why the machine cannot render). An existing ``out_dir``
    (or its ``.partial``) is replaced only if an earlier comparison wrote it (its
    :data:`OUTPUT_MARKER`); anything else there is refused before any episode runs."""
    for name in controllers:  # a controller that cannot load fails before any file is made
        make_controller(name, policies_dir)
    out_dir = Path(out_dir)
    partial = out_dir.with_name(out_dir.name + ".partial")
    for path in (out_dir, partial):
        if path.exists() and not (path / OUTPUT_MARKER).is_file():
            raise FileExistsError(
                f"{path} exists and is not a compare.py output folder: choose another --out "
                "(nothing was changed)"
            )
    try:
        if partial.exists():
            shutil.rmtree(partial)
        (partial / "trajectories").mkdir(parents=True)
        (partial / OUTPUT_MARKER).write_text("written by experiments/compare.py\n")
    except OSError as exc:
        raise OSError(f"cannot write the output folder {out_dir}: {exc.strerror or exc}") from exc
    results = evaluate(
        terrain,
        controllers,
        episodes,
        seed,
        duration,
        speed,
        policies_dir,
        progress=progress,
        stairs=stairs,
    )
    scenario = make_scenario(terrain, seed=seed, speed=speed, stairs=stairs)
    risers = (stairs or StairGeometry()).steps if terrain in STAIR_SCENARIOS else None
    episode_rows = [episode_row(r, scenario.segments, risers) for r in results]
    rows = summary_rows(episode_rows, controllers)
    for r in results:
        r.log.to_csv(partial / "trajectories" / f"{r.controller}_seed{r.seed}.csv")
    report.write_summary_csv(episode_rows, partial / "episodes.csv")
    report.write_summary_csv(rows, partial / "summary.csv")
    runs = [(r.controller, r.log) for r in results]
    report.plot_power(runs, partial / "power.png")
    report.plot_cot_bars(runs, partial / "cot.png")
    report.plot_speed_tracking(runs, partial / "speed.png")
    report.plot_mode_usage(runs, partial / "modes.png")
    x0, x1, _, _ = scenario.terrain.extent
    xs = np.arange(x0, x1, PROFILE_STEP)  # fine enough to draw a riser as a vertical edge
    profile = scenario.terrain.height_at(xs, np.zeros_like(xs))
    report.plot_base_height(
        runs, partial / "base_height.png", xs, profile, segments=scenario.segments
    )
    if render:
        rendered = render_snapshots(results, terrain, seed, partial, stairs=stairs)
        if isinstance(rendered, str):
            notify(rendered)
    if out_dir.exists():
        shutil.rmtree(out_dir)
    partial.rename(out_dir)
    return rows


def format_table(rows: list[dict], cols: list[tuple[str, str, str]] | None = None) -> str:
    """The summary as a fixed-width text table (``cols``: (key, title, format); the energy and
    tracking columns by default)."""
    cols = cols or [
        ("success_rate", "success", "{:.0%}"),
        ("mean_speed_mps", "speed m/s", "{:.2f}"),
        ("tracking_rmse_lin_mps", "err m/s", "{:.2f}"),
        ("cot_mech", "CoT mech", "{:.3f}"),
        ("cot_elec", "CoT elec", "{:.3f}"),
        ("cot_elec_vs_legged", "vs legged", "{:.2f}"),
        ("cot_elec_vs_wbc_step", "vs trot", "{:.2f}"),
        ("wheel_energy_share", "wheel E", "{:.0%}"),
        ("rolling_fraction", "rolling", "{:.0%}"),
        ("falls", "falls", "{:.0f}"),
        ("safety_interventions", "safety", "{:.0f}"),
    ]
    width = max([14, *(len(str(r["controller"])) + 1 for r in rows)])  # the longest name
    lines = ["controller".ljust(width) + " ".join(title.rjust(9) for _, title, _ in cols)]
    for row in rows:
        cells = []
        for key, _, fmt in cols:
            value = row.get(key, math.nan)
            finite = isinstance(value, int | float) and math.isfinite(value)
            cells.append((fmt.format(value) if finite else "n/a").rjust(9))
        lines.append(str(row["controller"]).ljust(width) + " ".join(cells))
    return "\n".join(lines)


def format_segment_table(rows: list[dict]) -> str:
    """The stair-course columns per controller: success of the ascent, the descent and the
    whole course, time to the end of the ascent (the landing) [s], the share of each of those
    segments' time with a leg lifted, and step events, means over episodes (time and shares
    over the episodes that reached the segment). Empty if the course has no such segment."""
    present = [s for s in COURSE_SEGMENTS if any(f"{s}/completed" in r for r in rows)]
    if not present:
        return ""
    cols: list[tuple[str, str, str]] = []
    for seg in present:
        cols.append((f"{seg}/completed", seg[:7], "{:.0%}"))
    cols.append(("success_rate", "course", "{:.0%}"))
    if "ascent" in present:
        cols.append(("ascent/time_to_end_s", "landing s", "{:.1f}"))
        cols.append(("ascent/riser_time_s", "s/riser", "{:.2f}"))
    if any(math.isfinite(r.get("shift_s", math.nan)) for r in rows):  # a step planner's
        cols.append(("shift_s", "shift s", "{:.1f}"))
        cols.append(("swing_s", "swing s", "{:.1f}"))
    for seg in present:
        cols.append((f"{seg}/legs_lifted_fraction", f"lift {seg[:3]}", "{:.0%}"))
    for seg in present:
        cols.append((f"{seg}/step_events", f"steps {seg[:3]}", "{:.1f}"))
    return format_table(rows, cols)


def render_snapshots(
    results: list[EpisodeResult],
    terrain: str,
    seed: int,
    out_dir: Path,
    count: int = 4,
    stairs: StairGeometry | None = None,
) -> list[Path] | str:
    """Offscreen snapshots of each controller's first episode, replayed from its log (``count``
    evenly spaced times, one PNG strip per controller). Returns the paths, or the reason why
    rendering is not available on this machine (the caller reports it and goes on)."""
    import matplotlib.pyplot as plt
    import mujoco

    from atros_wbc.sim.world import ScenarioWorld

    world = ScenarioWorld(make_scenario(terrain, seed=seed, stairs=stairs))
    try:
        renderer = mujoco.Renderer(world.model, height=360, width=480)
    except Exception as exc:  # no GL library / context on this machine
        return f"rendering unavailable ({type(exc).__name__}: {exc}); install libosmesa6 or EGL"
    data = mujoco.MjData(world.model)
    camera = mujoco.MjvCamera()
    camera.distance, camera.elevation, camera.azimuth = 2.2, -15.0, 120.0
    paths = []
    seen = set()
    try:
        for result in results:
            if result.controller in seen:
                continue
            seen.add(result.controller)
            log = result.log
            frames = []
            for k in np.linspace(0, len(log.time) - 1, count).astype(int):
                set_pose(data.qpos, log.base_pos[k], log.base_quat[k], log.q[k])
                mujoco.mj_forward(world.model, data)
                camera.lookat[:] = log.base_pos[k]
                renderer.update_scene(data, camera)
                frames.append(renderer.render().copy())
            path = out_dir / f"snapshots_{result.controller.replace('+', '_')}.png"
            plt.imsave(path, np.concatenate(frames, axis=1))
            paths.append(path)
    finally:
        renderer.close()
    return paths
