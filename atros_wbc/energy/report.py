"""Reports: the summary CSV and PNG plots comparing controllers.

Plot functions take ``runs``: a list of ``(label, TrajectoryLog)``; runs sharing a label are
episodes of one controller. Bar charts average over the episodes (error bars: min to max over
episodes); time-series plots draw the first episode of each label. Figures are drawn with
matplotlib's object API on the Agg canvas (no pyplot state, no display); each function writes
one PNG, releases the figure and returns the path. Parent folders are created.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from atros_wbc.energy.metrics import (
    cost_of_transport,
    horizontal_distance,
    integrate,
    joint_power,
    log_mass,
)
from atros_wbc.energy.modes import DEFAULT_MIN_STEP_DURATION, DEFAULT_ROLLING_SPEED, mode_usage
from atros_wbc.energy.motors import DEFAULT_MOTORS, MotorModel
from atros_wbc.energy.summary import heading_velocity
from atros_wbc.robot.constants import GRAVITY, LEGS
from atros_wbc.trajectory import TrajectoryLog

Runs = Sequence[tuple[str, TrajectoryLog]]

DPI = 110


# ---------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------
def write_summary_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Write rows (``summarize`` outputs plus labels such as ``controller``) as CSV.

    Columns are the union of the rows' keys in order of first appearance; a key missing from a
    row is an empty cell. Floats are written with ``repr`` (exact); other values with ``str``.
    """
    if not rows:
        raise ValueError("write_summary_csv: no rows")
    columns: list[str] = list(dict.fromkeys(key for row in rows for key in row))
    path = _prepare(path)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(col)) for col in columns])
    return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------
def group_by_label(runs: Runs) -> dict[str, list[TrajectoryLog]]:
    """Episodes per label, labels in order of first appearance."""
    if not runs:
        raise ValueError("no runs to plot")
    groups: dict[str, list[TrajectoryLog]] = {}
    for label, log in runs:
        groups.setdefault(str(label), []).append(log)
    return groups


def _prepare(path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _new_figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (8.0, 4.5)):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig: Figure, path: str | Path) -> Path:
    path = _prepare(path)
    fig.savefig(path, dpi=DPI, format="png")
    fig.clear()
    return path


def _colors(n: int) -> list:
    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def moving_average(time: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving average of ``values (T,)`` over about ``window_s`` [s] of samples (the
    median sample period sets the window length, at most the whole series; the window shrinks
    at the ends)."""
    values = np.asarray(values, dtype=float)
    if window_s <= 0.0 or values.size < 2:
        return values
    n = min(values.size, max(1, round(window_s / float(np.median(np.diff(time))))))
    kernel = np.ones(n)
    return np.convolve(values, kernel, "same") / np.convolve(np.ones_like(values), kernel, "same")


# ---------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------
def plot_power(
    runs: Runs, path: str | Path, motors: MotorModel | None = None, smoothing_s: float = 0.2
) -> Path:
    """Total electrical power (bus, incl. electronics) and positive mechanical power
    ``sum_i max(tau_i dq_i, 0)`` [W] over time [s], one line per label (first episode),
    smoothed by a ``smoothing_s`` [s] moving average (0: raw)."""
    motors = DEFAULT_MOTORS if motors is None else motors
    groups = group_by_label(runs)
    fig, axes = _new_figure(2, 1, (9.0, 6.0))
    ax_e, ax_m = axes[0, 0], axes[1, 0]
    for color, (label, logs) in zip(_colors(len(groups)), groups.items(), strict=True):
        log = logs[0]
        t = log.time - log.time[0]
        p_elec = motors.bus_power(log.tau, log.dq)
        p_mech = np.maximum(joint_power(log.tau, log.dq), 0.0).sum(axis=1)
        ax_e.plot(t, moving_average(log.time, p_elec, smoothing_s), color=color, label=label)
        ax_m.plot(t, moving_average(log.time, p_mech, smoothing_s), color=color, label=label)
    ax_e.set_ylabel("electrical power [W]")
    ax_m.set_ylabel("positive mech. power [W]")
    ax_m.set_xlabel("time [s]")
    ax_e.set_title("Power over time")
    for ax in (ax_e, ax_m):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    return _save(fig, path)


def episode_cot(
    logs: Sequence[TrajectoryLog],
    motors: MotorModel | None = None,
    mass: float | None = None,
    gravity: float = GRAVITY,
) -> dict[str, np.ndarray]:
    """Per-episode ``cot_mech`` (positive work) and ``cot_elec`` ``(E,)`` of logs."""
    motors = DEFAULT_MOTORS if motors is None else motors
    mech, elec = [], []
    for log in logs:
        m = log_mass(log, mass)
        d = horizontal_distance(log)
        w_pos = float(integrate(log.time, np.maximum(joint_power(log.tau, log.dq), 0.0)).sum())
        e_el = float(integrate(log.time, motors.bus_power(log.tau, log.dq)))
        mech.append(cost_of_transport(w_pos, m, d, gravity))
        elec.append(cost_of_transport(e_el, m, d, gravity))
    return {"cot_mech": np.array(mech), "cot_elec": np.array(elec)}


def _bar_stats(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and the distances to min and max of the finite values (NaN when none)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return math.nan, 0.0, 0.0
    mean = float(finite.mean())
    return mean, mean - float(finite.min()), float(finite.max()) - mean


def plot_cot_bars(
    runs: Runs, path: str | Path, motors: MotorModel | None = None, mass: float | None = None
) -> Path:
    """Bars of the mean mechanical and electrical CoT per label, error bars from the min to
    the max over episodes; the episode values are drawn as dots."""
    groups = group_by_label(runs)
    fig, axes = _new_figure(1, 2, (9.0, 4.5))
    x = np.arange(len(groups))
    for ax, key, title in (
        (axes[0, 0], "cot_mech", "mechanical CoT (positive work)"),
        (axes[0, 1], "cot_elec", "electrical CoT (estimate)"),
    ):
        means, lo, hi = [], [], []
        for i, logs in enumerate(groups.values()):
            values = episode_cot(logs, motors, mass)[key]
            m, dlo, dhi = _bar_stats(values)
            means.append(m)
            lo.append(dlo)
            hi.append(dhi)
            ax.plot(np.full(values.size, i), values, "k.", markersize=4, zorder=3)
        ax.bar(x, np.nan_to_num(means), yerr=[lo, hi], capsize=4, color=_colors(len(groups)))
        ax.set_xticks(x, list(groups), rotation=20, ha="right")
        ax.set_title(title)
        ax.set_ylabel("CoT [-]")
        ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def plot_speed_tracking(runs: Runs, path: str | Path) -> Path:
    """Commanded (dashed) and actual (solid) forward speed [m/s] over time [s] per label
    (first episode); actual = heading-frame forward velocity of the base."""
    groups = group_by_label(runs)
    fig, axes = _new_figure(1, 1, (9.0, 4.5))
    ax = axes[0, 0]
    for color, (label, logs) in zip(_colors(len(groups)), groups.items(), strict=True):
        log = logs[0]
        t = log.time - log.time[0]
        ax.plot(t, heading_velocity(log)[:, 0], color=color, label=f"{label}")
        ax.plot(t, log.command[:, 0], color=color, linestyle="--", linewidth=1.0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("forward speed [m/s]")
    ax.set_title("Speed tracking (dashed: command)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    return _save(fig, path)


def plot_mode_usage(
    runs: Runs,
    path: str | Path,
    min_step_duration: float = DEFAULT_MIN_STEP_DURATION,
    rolling_speed: float = DEFAULT_ROLLING_SPEED,
) -> Path:
    """Left: stacked time shares of rolling / stationary / legs lifted / wheel drop per label;
    right: per-wheel contact fraction per label (means over episodes)."""
    groups = group_by_label(runs)
    fig, axes = _new_figure(1, 2, (10.0, 4.5))
    ax_m, ax_c = axes[0, 0], axes[0, 1]
    x = np.arange(len(groups))
    usage = [
        [mode_usage(log, None, min_step_duration, rolling_speed) for log in logs]
        for logs in groups.values()
    ]

    def mean_of(key: str) -> np.ndarray:
        return np.array([np.nanmean([u[key] for u in us]) for us in usage])

    bottom = np.zeros(len(groups))
    for key, color in zip(
        ("rolling_fraction", "stationary_fraction", "legs_lifted_fraction", "wheel_drop_fraction"),
        ("tab:green", "tab:gray", "tab:orange", "tab:blue"),
        strict=True,
    ):
        share = np.nan_to_num(mean_of(key))
        ax_m.bar(x, share, bottom=bottom, color=color, label=key.removesuffix("_fraction"))
        bottom += share
    ax_m.set_xticks(x, list(groups), rotation=20, ha="right")
    ax_m.set_ylim(0.0, 1.05)
    ax_m.set_ylabel("time share [-]")
    ax_m.set_title("Locomotion mode")
    ax_m.legend(loc="lower right", fontsize="small")
    width = 0.8 / len(LEGS)
    for i, (leg, color) in enumerate(zip(LEGS, _colors(len(LEGS)), strict=True)):
        share = np.nan_to_num(mean_of(f"contact_fraction_{leg}"))
        ax_c.bar(x + (i - 1.5) * width, share, width=width, color=color, label=leg)
    ax_c.set_xticks(x, list(groups), rotation=20, ha="right")
    ax_c.set_ylim(0.0, 1.05)
    ax_c.set_ylabel("contact fraction [-]")
    ax_c.set_title("Wheel contact")
    ax_c.legend(loc="lower right", fontsize="small", ncols=2)
    for ax in (ax_m, ax_c):
        ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, path)


def plot_base_height(
    runs: Runs,
    path: str | Path,
    terrain_x: np.ndarray,
    terrain_z: np.ndarray,
    segments: dict[str, tuple[float, float]] | None = None,
) -> Path:
    """Base height ``base_pos_z`` [m] against ``base_pos_x`` [m] per label (first episode),
    over the terrain profile ``terrain_z (K,)`` [m] at ``terrain_x (K,)`` [m] (world x), with
    the course ``segments`` (name -> world-x interval [m]) shaded in turn and named."""
    terrain_x = np.asarray(terrain_x, dtype=float)
    terrain_z = np.asarray(terrain_z, dtype=float)
    if terrain_x.ndim != 1 or terrain_x.shape != terrain_z.shape or terrain_x.size < 2:
        raise ValueError(
            f"terrain_x, terrain_z: need two 1-D arrays of equal length >= 2, got "
            f"{terrain_x.shape} and {terrain_z.shape}"
        )
    groups = group_by_label(runs)
    fig, axes = _new_figure(1, 1, (10.0, 4.0))
    ax = axes[0, 0]
    floor = float(np.min(terrain_z)) - 0.1
    ax.fill_between(terrain_x, floor, terrain_z, color="0.8", step="mid", label="terrain")
    ax.plot(terrain_x, terrain_z, color="0.4", linewidth=1.0, drawstyle="steps-mid")
    for color, (label, logs) in zip(_colors(len(groups)), groups.items(), strict=True):
        log = logs[0]
        ax.plot(log.base_pos[:, 0], log.base_pos[:, 2], color=color, label=label)
    if segments and len(segments) > 1:
        top = ax.get_ylim()[1]
        for k, (name, (x0, x1)) in enumerate(segments.items()):
            if k % 2:
                ax.axvspan(x0, x1, color="0.5", alpha=0.08, linewidth=0)
            ax.axvline(x0, color="0.5", linewidth=0.6, linestyle=":")
            ax.text((x0 + x1) / 2, top, name, ha="center", va="top", fontsize="x-small")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("height [m]")
    ax.set_title("Base height over the terrain")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    return _save(fig, path)


def plot_cot_speed(
    rows: list[dict],
    path: str | Path,
    title: str = "",
    keys: tuple[str, ...] = ("cot_elec", "cot_mech"),
) -> Path:
    """Cost of transport [-] against the commanded speed [m/s], one line per controller
    (``rows``: ``controller``, ``speed_mps``, ``<key>`` and ``<key>_std`` per key): one panel
    per key, error bars +-1 standard deviation over the episodes; a speed where a controller
    failed every episode (NaN) is left out of its line."""
    names = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = _new_figure(1, len(keys), (5.0 * len(keys), 4.2))
    labels = {"cot_elec": "electrical CoT (bus energy)", "cot_mech": "mechanical CoT"}
    for ax, key in zip(axes[0], keys, strict=True):
        for name, color in zip(names, _colors(len(names)), strict=True):
            mine = sorted(
                (r for r in rows if r["controller"] == name), key=lambda r: r["speed_mps"]
            )
            speed = np.array([r["speed_mps"] for r in mine], dtype=float)
            mean = np.array([r.get(key, np.nan) for r in mine], dtype=float)
            std = np.array([r.get(f"{key}_std", np.nan) for r in mine], dtype=float)
            ok = np.isfinite(mean)
            ax.errorbar(speed[ok], mean[ok], yerr=np.nan_to_num(std[ok]), label=name,
                        color=color, marker="o", capsize=3)  # fmt: skip
        ax.set_xlabel("commanded speed [m/s]")
        ax.set_ylabel("CoT [-]")
        ax.set_yscale("log")
        ax.set_title(f"{title}: {labels.get(key, key)}" if title else labels.get(key, key))
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    return _save(fig, path)
