"""Reports write real PNG files and a summary CSV with the expected columns."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from atros_wbc.energy import summarize
from atros_wbc.energy.report import (
    episode_cot,
    moving_average,
    plot_base_height,
    plot_cot_bars,
    plot_mode_usage,
    plot_power,
    plot_speed_tracking,
    write_summary_csv,
)
from atros_wbc.robot.constants import NUM_JOINTS, WHEEL_IDS
from atros_wbc.trajectory import TrajectoryLog

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def episode(seed: int, wheeled: bool) -> TrajectoryLog:
    """4 s at 50 Hz driving (wheel torques) or walking (leg torques, wheel lifts)."""
    rng = np.random.default_rng(seed)
    t = np.arange(201) * 0.02
    T = t.size
    v = 1.0 + 0.05 * rng.normal(size=T)
    pos = np.zeros((T, 3))
    pos[:, 0] = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.02)])
    pos[:, 2] = 0.3 + 0.01 * np.sin(5.0 * t)
    vel = np.zeros((T, 3))
    vel[:, 0] = v
    tau = rng.normal(scale=2.0, size=(T, NUM_JOINTS))
    dq = rng.normal(scale=3.0, size=(T, NUM_JOINTS))
    contact = np.ones((T, 4), bool)
    if wheeled:
        tau[:, WHEEL_IDS] += 1.0
        dq[:, WHEEL_IDS] = v[:, None] / 0.086
    else:
        tau *= 3.0
        dq[:, WHEEL_IDS] = 0.0
        for k in range(10, T - 20, 25):
            contact[k : k + 8, (k // 25) % 4] = False
    command = np.zeros((T, 3))
    command[:, 0] = 1.0
    return TrajectoryLog.from_arrays(
        t,
        base_pos=pos,
        base_lin_vel=vel,
        tau=tau,
        dq=dq,
        command=command,
        wheel_contact=contact,
        meta={"mass": 19.3},
    )


@pytest.fixture(scope="module")
def runs() -> list[tuple[str, TrajectoryLog]]:
    return [("hybrid", episode(s, True)) for s in range(3)] + [
        ("legged", episode(10 + s, False)) for s in range(3)
    ]


def assert_png(path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 5_000


def test_plots_write_png_files(tmp_path, runs):
    x = np.linspace(-1.0, 6.0, 141)
    z = np.where((x > 2.0) & (x < 3.0), 0.13, 0.0)
    paths = [
        plot_power(runs, tmp_path / "power.png"),
        plot_cot_bars(runs, tmp_path / "cot.png"),
        plot_speed_tracking(runs, tmp_path / "speed.png"),
        plot_mode_usage(runs, tmp_path / "modes.png"),
        plot_base_height(runs, tmp_path / "sub" / "height.png", x, z),
    ]
    for path in paths:
        assert path.exists()
        assert_png(path)
    with pytest.raises(ValueError, match="terrain"):
        plot_base_height(runs, tmp_path / "bad.png", x, z[:-1])
    with pytest.raises(ValueError, match="no runs"):
        plot_power([], tmp_path / "empty.png")


def test_episode_cot_matches_summarize(runs):
    logs = [log for label, log in runs if label == "legged"]
    cot = episode_cot(logs)
    for i, log in enumerate(logs):
        s = summarize(log)
        assert cot["cot_mech"][i] == pytest.approx(s["cot_mech"], rel=1e-12)
        assert cot["cot_elec"][i] == pytest.approx(s["cot_elec"], rel=1e-12)


def test_summary_csv_has_union_of_columns_and_finite_values(tmp_path, runs):
    segments = {"first": (0.0, 2.0), "second": (2.0, 10.0)}
    rows = [
        {"controller": label, "episode": i, **summarize(log, segments)}
        for i, (label, log) in enumerate(runs)
    ]
    rows[-1]["extra_metric"] = 1.5
    path = write_summary_csv(rows, tmp_path / "summary.csv")
    with path.open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(rows)
    columns = list(table[0])
    assert columns[:2] == ["controller", "episode"]
    for key in ("cot_mech", "cot_elec", "wheel_energy_share", "rolling_fraction",
                "legs_lifted_fraction", "step_events", "second/legs_lifted_fraction"):  # fmt: skip
        assert key in columns
    assert columns[-1] == "extra_metric" and table[0]["extra_metric"] == ""
    for row in table:
        for key, value in row.items():
            if key in ("controller", "extra_metric"):
                continue
            assert math.isfinite(float(value)), (key, value)
    assert float(table[0]["cot_mech"]) == rows[0]["cot_mech"]  # exact repr
    with pytest.raises(ValueError, match="no rows"):
        write_summary_csv([], tmp_path / "empty.csv")


def test_moving_average_keeps_the_length_of_a_series_shorter_than_its_window() -> None:
    """A 0.1 s episode sampled at 200 Hz smoothed over 0.2 s: one value per sample, each the
    mean of the whole series (the window is capped at the series)."""
    time = np.arange(20) * 0.005
    values = np.linspace(0.0, 19.0, 20)
    smoothed = moving_average(time, values, 0.2)
    assert smoothed.shape == (20,)
    assert smoothed[10] == pytest.approx(values.mean())
    np.testing.assert_allclose(
        moving_average(time, values, 0.02),
        np.convolve(values, np.ones(4), "same") / np.convolve(np.ones(20), np.ones(4), "same"),
    )
