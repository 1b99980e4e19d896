"""Command tracking (issue 37, item 1): the grid, the metrics on known samples, held commands in
the batched environment (falls, standing still, stepping) and the report protocol's page."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from atros_wbc import report
from atros_wbc.evaluation import POLICIES_DIR
from atros_wbc.policy import evaluate
from atros_wbc.policy.tracking import (
    command_label,
    command_tracking,
    plot_tracking,
    tracking_grid,
    tracking_metrics,
)
from atros_wbc.robot.constants import GRAVITY, THIGH_IDS

HYBRID = POLICIES_DIR / "hybrid"
VX = (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0)
VY = (0.0, 0.3, -0.3, 0.5, -0.5)
WZ = (0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5)


def test_grid_is_each_axis_alone_and_vx_by_wz_in_full():
    grid = tracking_grid()
    expected = {(vx, 0.0, wz) for vx in VX for wz in WZ} | {(0.0, vy, 0.0) for vy in VY}
    assert len(grid) == len(set(grid)) == 46  # 6 x 7 pairs + 4 lateral commands
    assert set(grid) == expected
    assert grid[:6] == tuple((vx, 0.0, 0.0) for vx in VX)  # the forward axis first
    assert (1.0, 0.3, 0.0) not in grid and (0.0, 0.3, 0.5) not in grid  # vy never combined
    assert command_label((0.5, 0.0, -1.5)) == "(0.5, 0.0, -1.5)"


def test_metrics_on_known_samples():
    """Two commands x two environments, 20 samples at 50 Hz: a forward command tracked at
    0.8 and 0.9 m/s crabbing +-0.1 m/s, and a zero command of which one environment fell."""
    dt, T = 0.02, 20
    commands = ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    velocity = np.zeros((T, 4, 3))
    velocity[:, 0] = (0.8, 0.1, -0.02)
    velocity[:, 1] = (0.9, -0.1, 0.04)
    velocity[:, 2] = 50.0  # the fallen environment's garbage: must not count
    velocity[:, 3] = (0.03, -0.04, 0.01)
    power = np.full((T, 4), 100.0)  # W
    speed = np.linalg.norm(velocity[..., :2], axis=-1)
    distance = speed * dt  # m per sample
    contact = np.ones((T, 4, 4), dtype=bool)
    contact[5:15, 0, 2] = False  # a 0.2 s lift of one wheel: half the samples
    contact[[3, 9, 16], 1, 1] = False  # single-sample blips (0.02 s): debounced away
    contact[:, 2] = False
    standing = np.array([True, True, False, True])
    fell = ~standing
    mass = np.array([15.0, 16.0, 15.0, 15.0])  # kg
    forward, still = tracking_metrics(
        commands, 2, velocity, power, distance, contact, standing, fell, mass, dt
    )
    assert forward["controller"] == "(1.0, 0.0, 0.0)"
    assert (forward["falls"], forward["standing"]) == (0, 2)
    assert forward["ratio_vx"] == pytest.approx(0.85)
    assert math.isnan(forward["ratio_vy"]) and math.isnan(forward["ratio_wz"])
    # per environment |mean vy| (the two crab in opposite directions: not 0)
    assert forward["cross_lin_mps"] == pytest.approx(0.1)
    assert forward["cross_yaw_radps"] == pytest.approx(0.03)
    assert forward["lin_rmse_mps"] == pytest.approx(math.sqrt((0.05 + 0.02) / 2))
    assert forward["power_elec_W"] == pytest.approx(100.0)
    path = dt * T * np.array([math.hypot(0.8, 0.1), math.hypot(0.9, 0.1)])
    cot = 2 * 100.0 * T * dt / (GRAVITY * (15.0 * path[0] + 16.0 * path[1]))
    assert forward["cot_elec"] == pytest.approx(cot)
    assert forward["lifted_share"] == pytest.approx(0.25)  # (0.5 + 0) / 2
    assert (still["falls"], still["standing"]) == (1, 1)
    assert all(math.isnan(still[f"ratio_{a}"]) for a in ("vx", "vy", "wz"))
    assert math.isnan(still["cot_elec"])  # no linear command: no cost of transport
    assert still["cross_lin_mps"] == pytest.approx(0.05)  # |(0.03, -0.04)|
    assert still["cross_yaw_radps"] == pytest.approx(0.01)
    assert still["lifted_share"] == 0.0
    # every environment of a command fell: NaN metrics, the falls counted
    (gone,) = tracking_metrics(
        commands[:1], 2, velocity[:, :2], power[:, :2], distance[:, :2], contact[:, :2],
        np.zeros(2, bool), np.ones(2, bool), mass[:2], dt,
    )  # fmt: skip
    assert (gone["falls"], gone["standing"]) == (2, 0)
    assert math.isnan(gone["ratio_vx"]) and math.isnan(gone["lifted_share"])


def test_shipped_hybrid_holds_a_forward_command_and_stands_still_on_flat():
    rows = command_tracking(
        HYBRID, "flat", False, episodes=1, duration_s=3.0, settle_s=1.5,
        commands=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    )  # fmt: skip
    still, forward = rows
    assert [r["controller"] for r in rows] == ["(0.0, 0.0, 0.0)", "(1.0, 0.0, 0.0)"]
    assert all(r["falls"] == 0 and r["standing"] == 1 for r in rows)
    assert all(math.isnan(still[f"ratio_{a}"]) for a in ("vx", "vy", "wz"))
    assert math.isnan(still["cot_elec"])
    assert still["cross_lin_mps"] < 0.05 and still["lifted_share"] == 0.0  # stands on 4 wheels
    assert 0.5 < forward["ratio_vx"] < 1.5
    assert forward["cross_yaw_radps"] < 0.05  # rad/s
    assert 0.0 < forward["cot_elec"] < 1.0  # it rolls (0.25 on the flat course)
    assert 0.0 <= forward["lifted_share"] <= 1.0
    with pytest.raises(ValueError, match="terrain"):
        command_tracking(HYBRID, "stairs", commands=((1.0, 0.0, 0.0),))
    with pytest.raises(ValueError, match="settle_s"):
        command_tracking(HYBRID, duration_s=1.0, settle_s=1.0)


def test_falls_are_counted_and_left_out(monkeypatch):
    """Actions replaced: the first command's environments hold the default pose (zero
    actions: standing on four wheels), the second's swing the thighs to their limit and
    collapse (a fall within 2 s)."""
    episodes = 2

    def act(session, obs):
        actions = np.zeros((obs["policy"].shape[0], 16), dtype=np.float32)
        actions[episodes:, THIGH_IDS] = 5.0
        return actions, None

    monkeypatch.setattr(evaluate, "_act", act)
    stand, collapse = command_tracking(
        HYBRID, "flat", False, episodes, duration_s=2.0, settle_s=1.0,
        commands=((0.5, 0.0, 0.0), (0.0, 0.0, 0.5)),
    )  # fmt: skip
    assert (stand["falls"], stand["standing"]) == (0, episodes)
    assert stand["lifted_share"] == 0.0
    assert abs(stand["ratio_vx"]) < 0.1  # wheel targets 0: it does not drive
    assert (collapse["falls"], collapse["standing"]) == (episodes, 0)
    assert math.isnan(collapse["ratio_wz"]) and math.isnan(collapse["power_elec_W"])


def test_legged_variant_steps_where_the_hybrid_rolls():
    """Wheels braked, the legged policy walks: a wheel is off the ground most of the time;
    the hybrid rolls the same command on four wheels. Both on grass too (the grid's level)."""
    command = ((0.5, 0.0, 0.0),)
    (legged,) = command_tracking(
        POLICIES_DIR / "legged", "flat", False, 1, duration_s=3.0, settle_s=1.5,
        commands=command, wheels_braked=True,
    )  # fmt: skip
    (hybrid,) = command_tracking(HYBRID, "flat", False, 1, duration_s=3.0, settle_s=1.5,
                                 commands=command)  # fmt: skip
    assert legged["falls"] == 0 and legged["lifted_share"] > 0.5
    assert hybrid["lifted_share"] == 0.0
    assert legged["cot_elec"] > 2 * hybrid["cot_elec"]
    (grass,) = command_tracking(HYBRID, "grass", True, 1, duration_s=2.0, settle_s=1.0,
                                commands=command)  # fmt: skip
    assert grass["falls"] == 0 and 0.5 < grass["ratio_vx"] < 1.5


def _rows(changes: dict[tuple, dict] | None = None) -> list[dict]:
    """Hand-built tracking rows of the whole grid: every commanded axis tracked exactly (ratio
    1), no drift, no falls; ``changes`` per command overrides."""
    rows = []
    for cmd in tracking_grid():
        row = {
            "controller": command_label(cmd),
            "command_vx": cmd[0], "command_vy": cmd[1], "command_wz": cmd[2],
            "falls": 0, "standing": 4,
            **{f"ratio_{a}": 1.0 if cmd[i] else math.nan for i, a in enumerate(("vx", "vy", "wz"))},
            "cross_lin_mps": 0.01, "cross_yaw_radps": 0.0 if cmd[2] == 0 else math.nan,
            "lin_rmse_mps": 0.02, "power_elec_W": 40.0,
            "cot_elec": 0.2 if cmd[0] or cmd[1] else math.nan, "lifted_share": 0.0,
        }  # fmt: skip
        row.update((changes or {}).get(cmd, {}))
        rows.append(row)
    return rows


def test_protocol_renders_its_tables_targets_and_figure(tmp_path, monkeypatch):
    """The page from a hand-built JSON of the protocol's shape: the four tables, the kinds of
    command, the heat map linked, and the tracking targets met or missed with the worst value
    and its command. Measuring the protocol (its run replaced by the hand-built tables) draws
    the heat map beside a results folder of its own, and into docs/ only for the project's."""
    nominal = _rows({
        (0.0, 0.0, 0.5): {"ratio_wz": 0.03, "lifted_share": 0.5, "power_elec_W": 120.0},
        (1.5, 0.0, -1.0): {"ratio_wz": 1.1},
        (0.0, -0.5, 0.0): {"ratio_vy": 0.25},
        (1.0, 0.0, 0.0): {"cross_yaw_radps": 0.07},
        (2.0, 0.0, 0.0): {"ratio_vx": 0.95, "lin_rmse_mps": 0.2},
    })  # fmt: skip
    randomized = _rows({(2.0, 0.0, 0.0): {"ratio_vx": math.nan, "falls": 4, "standing": 0}})
    tables = {"flat, nominal": nominal, "flat, randomized": randomized,
              "grass, nominal": _rows(), "grass, randomized": _rows()}  # fmt: skip

    def run(episodes, only=None):
        return json.loads(json.dumps(tables))

    protocol = dataclasses.replace(report.PROTOCOLS["tracking"], run=run)
    monkeypatch.setitem(report.PROTOCOLS, "tracking", protocol)
    results = tmp_path / "results"
    report.run_protocol("tracking", 4, results)
    assert (results / "tracking.png").stat().st_size > 10_000
    assert report.figure_dir(report.RESULTS_DIR) == report.DOC_PATH.parent
    page = report.render(results)
    assert "![Tracking ratios over vx x wz, each table](tracking.png)" in page
    for table in tables:
        assert f"**{table}**" in page
    assert (
        "| (0.0, 0.0, 0.5) | n/a | n/a | 0.03 | 0.01 | n/a | 0.02 | 0 | 120 | n/a | 50% |" in page
    )
    assert (
        "| (1.0, 0.0, 0.0) | 1.00 | n/a | n/a | 0.01 | 0.070 | 0.02 | 0 | 40 | 0.20 | 0% |" in page
    )
    # turning in place: one of its six commands lifts a wheel half the time at 120 W
    assert "| flat, nominal | 0% | 40 | 0% | 40 | 0% | 40 | 8% | 53 | 0% | 40 |" in page
    targets = [
        "| yaw ratio, wz +-0.5 to +-1.5 rad/s at vx 0-1.5 m/s, flat, nominal, worst "
        "(0.0, 0.0, 0.5) | 0.8-1.2 | 0.03 | **missed** |",
        "| lateral ratio, vy +-0.3 and +-0.5 m/s, flat, nominal, worst (0.0, -0.5, 0.0) | 0.7-1.3 "
        "| 0.25 | **missed** |",
        "| forward RMSE, vx 0.5-1.5 m/s straight, flat, nominal, worst (0.5, 0.0, 0.0) "
        "| <= 0.10 m/s | 0.02 | met |",
        "| forward ratio at vx 2.0 m/s (1.8 m/s reached), flat, nominal, worst (2.0, 0.0, 0.0) "
        "| >= 0.90 | 0.95 | met |",
        "| yaw drift under a straight command (vx > 0), flat, nominal, worst (1.0, 0.0, 0.0) "
        "| <= 0.05 rad/s | 0.070 | **missed** |",
        "| yaw ratio, wz +-0.5 to +-1.5 rad/s at vx 0-1.5 m/s, flat, randomized, worst "
        "(0.0, 0.0, -1.5) | 0.8-1.2 | 1.00 | met |",
        "| forward ratio at vx 2.0 m/s (1.8 m/s reached), flat, randomized, worst "
        "(2.0, 0.0, 0.0) | >= 0.90 | n/a | **missed** |",
        "| falls, every command of the grid, flat, nominal | 0 | 0 | met |",
        "| falls, every command of the grid, flat, randomized | 0 | 4 | **missed** |",
    ]
    for line in targets:
        assert line in page, line
    # the page is a pure function of the JSON: rendering again changes nothing
    assert report.render(results) == page


def test_heat_map_draws_a_table_with_a_fallen_cell(tmp_path):
    rows = _rows({(2.0, 0.0, 1.5): {"ratio_wz": math.nan, "ratio_vx": math.nan}})
    path = plot_tracking({"flat, nominal": rows}, tmp_path / "sub" / "map.png")
    assert path.exists() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
