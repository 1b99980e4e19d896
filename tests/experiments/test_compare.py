"""End to end: experiments/compare.py with tiny settings on the shipped policies."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))

import compare  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def test_compare_writes_complete_reports(tmp_path):
    out = tmp_path / "cmp"
    controllers = "hybrid,hybrid+safety,legged,wbc-drive"
    code = compare.main(
        [
            "--terrain",
            "flat",
            "--controllers",
            controllers,
            "--episodes",
            "1",
            "--duration",
            "3",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    rows = read_csv(out / "summary.csv")
    assert [r["controller"] for r in rows] == controllers.split(",")
    for key in (
        "success_rate",
        "mean_speed_mps",
        "cot_mech",
        "cot_elec",
        "wheel_energy_share",
        "rolling_fraction",
        "falls",
        "safety_interventions",
        "cot_elec_vs_legged",
    ):
        for row in rows:
            assert math.isfinite(float(row[key])), (row["controller"], key)
    episodes = read_csv(out / "episodes.csv")
    assert len(episodes) == 4
    # a 3 s run of the 15 m course completes none of it
    assert all(ep["flat/completed"] == "0" for ep in episodes)
    assert all(float(r["flat/completed"]) == 0.0 for r in rows)
    for ep in episodes:
        trajectory = out / "trajectories" / f"{ep['controller']}_seed{ep['seed']}.csv"
        steps = read_csv(trajectory)
        assert len(steps) >= 100 and "q_FR_hip" in steps[0] and "tau_RL_wheel" in steps[0]
        assert all(
            math.isfinite(float(v)) for v in steps[-1].values() if v not in ("True", "False")
        )
    for name in ("power", "cot", "speed", "modes", "base_height"):
        data = (out / f"{name}.png").read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5000, name
    assert not (tmp_path / "cmp.partial").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--terrain", "lava"], "unknown terrain 'lava'; valid: flat, grass, stairs"),
        (["--controllers", "hybrid,magic"], "unknown controller 'magic'; valid: hybrid"),
        (["--policies", "/nonexistent/policies"], "policy file not found"),
        (["--terrain", "stairs", "--riser", "0.5"], "riser must be in [0.01, 0.3] m, got 0.5"),
        (["--terrain", "stairs", "--tread", "0.05"], "tread must be in [0.15, 1.5] m, got 0.05"),
        (["--terrain", "stairs_down", "--steps", "0"], "argument --steps: 0 must be at least 1"),
        (["--terrain", "stairs", "--steps", "21"], "steps must be an integer in [1, 20]"),
        (["--terrain", "flat", "--riser", "0.14"], "--riser applies to stairs, stairs_backward"),
    ],
)
def test_bad_input_gives_a_one_line_error(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    try:
        code = compare.main([*args, "--episodes", "1", "--duration", "0.5", "--out", str(out)])
    except SystemExit as exc:  # a bad argument, one line from atros_wbc.cli.ArgumentParser
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and message in err[-1]
    assert not out.exists()


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = compare.main(["--episodes", "1", "--duration", "0.5", "--out", str(blocker / "out")])
    assert code == 2
    assert "cannot write the output folder" in capsys.readouterr().err


def test_render_writes_snapshots_or_says_why_not(tmp_path, capsys):
    out = tmp_path / "render"
    code = compare.main(
        [
            "--controllers",
            "hybrid",
            "--episodes",
            "1",
            "--duration",
            "1",
            "--out",
            str(out),
            "--render",
        ]
    )
    assert code == 0  # the rest of the run goes on either way
    snapshots = list(out.glob("snapshots_*.png"))
    if snapshots:
        assert snapshots[0].read_bytes().startswith(PNG_SIGNATURE)
    else:
        assert "rendering unavailable" in capsys.readouterr().out
    assert (out / "summary.csv").exists()


def test_compare_runs_box_stairs_of_the_asked_flight(tmp_path):
    """--riser/--tread/--steps shape the box staircase: the segment marks, the terrain profile
    under the base-height plot and every summary column follow them."""
    out = tmp_path / "stairs"
    args = ["--terrain", "stairs", "--riser", "0.14", "--tread", "0.28", "--steps", "6"]
    code = compare.main(
        [
            *args,
            "--controllers",
            "wbc-drive",
            "--episodes",
            "1",
            "--duration",
            "2",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    row = read_csv(out / "summary.csv")[0]
    for key in ("success_rate", "ascent/completed", "runout/completed", "cot_elec"):
        assert key in row
    from atros_wbc.sim.scenarios import StairGeometry, make_scenario

    scenario = make_scenario("stairs", stairs=StairGeometry(0.14, 0.28, 6))
    up, top = scenario.segments["ascent"]
    assert top - up == pytest.approx(5 * 0.28)
    assert scenario.terrain.height_at(top + 0.01, 0.0) == pytest.approx(6 * 0.14)
    assert (out / "base_height.png").read_bytes().startswith(PNG_SIGNATURE)


def test_evaluate_scenario_takes_the_stair_flight_and_rejects_bad_values(capsys):
    import evaluate as evaluate_cli

    policy = str(ROOT / "assets" / "policies" / "hybrid")
    assert evaluate_cli.main([policy, "--scenario", "stairs", "--riser", "0.5"]) == 2
    assert "riser must be in" in capsys.readouterr().err.strip().splitlines()[-1]
    assert evaluate_cli.main([policy, "--scenario", "flat", "--tread", "0.3"]) == 2
    assert "--tread applies to" in capsys.readouterr().err
    assert evaluate_cli.main([policy, "--scenario", "moon"]) == 2
    assert "unknown scenario 'moon'" in capsys.readouterr().err
    code = evaluate_cli.main(
        [policy, "--scenario", "stairs_down", "--riser", "0.10", "--steps", "2", "--episodes", "2"]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "StairGeometry(riser=0.1, tread=0.3, steps=2)" in text
    rate = float(text.split("descent_completed")[1].split()[0])
    assert rate == 1.0  # two 10 cm steps down on the wheels: the shipped policy descends


def test_evaluate_tracking_prints_one_row_per_steering_target(capsys):
    """``--tracking targets``: the screen's steering-target commands, one table row each, the
    ratios read back equal to ``command_tracking``'s on the same seed."""
    import evaluate as evaluate_cli

    from atros_wbc.policy.selection import TARGET_COMMANDS
    from atros_wbc.policy.tracking import command_tracking

    policy = ROOT / "assets" / "policies" / "hybrid"
    args = [str(policy), "--tracking", "targets", "--episodes", "1", "--seed", "3"]
    assert evaluate_cli.main(args) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| (")]
    assert len(rows) == len(TARGET_COMMANDS)
    expected = command_tracking(policy, "flat", False, 1, 3, commands=TARGET_COMMANDS)
    for line, row in zip(rows, expected, strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == row["controller"]
        assert cells[3] == f"{row['ratio_wz']:.2f}"


def test_an_existing_folder_that_compare_did_not_write_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    notes = out / "notes.txt"
    notes.write_text("my notes")
    args = ["--controllers", "wbc-drive", "--episodes", "1", "--duration", "0.5"]
    assert compare.main([*args, "--out", str(out)]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and "is not a compare.py output folder" in errors[0]
    assert notes.read_text() == "my notes" and sorted(out.iterdir()) == [notes]
    # a folder compare.py wrote is replaced by the next run into it
    ours = tmp_path / "ours"
    assert compare.main([*args, "--out", str(ours)]) == 0
    first = (ours / "summary.csv").stat().st_mtime_ns
    assert compare.main([*args, "--out", str(ours)]) == 0
    assert (ours / "summary.csv").stat().st_mtime_ns > first


def test_compare_on_a_stair_course_prints_its_segments(tmp_path, capsys):
    """The shipped hybrid rolls down the box stairs (seed 0): the stair table shows the descent
    and the whole course completed, and the summary holds each segment's time to its end, legs
    lifted share and step events (the table prints the same); the segment-shaded base-height
    plot is written."""
    out = tmp_path / "down"
    args = ["--terrain", "stairs_down", "--controllers", "hybrid", "--episodes", "1"]
    assert compare.main([*args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = printed[printed.index("stair course (stairs_down):") :].splitlines()
    assert table[1].split()[:3] == ["controller", "descent", "course"]
    assert table[2].split()[:3] == ["hybrid", "100%", "100%"]
    row = read_csv(out / "summary.csv")[0]
    assert float(row["descent/completed"]) == 1.0
    assert 0.0 < float(row["descent/time_to_end_s"]) < float(row["runout/time_to_end_s"])
    # it rolls down: legs lifted in at most 5 % of the descent (the target), no step taken
    assert float(row["descent/legs_lifted_fraction"]) <= 0.05
    assert float(row["descent/step_events"]) == 0.0
    lifted = float(row["descent/legs_lifted_fraction"])
    assert table[2].split()[3:5] == [f"{lifted:.0%}", f"{float(row['descent/step_events']):.1f}"]
    assert (out / "base_height.png").read_bytes().startswith(PNG_SIGNATURE)


@pytest.mark.slow
def test_a_climb_reports_its_time_per_riser(tmp_path, capsys):
    """The hybrid whole-body controller climbs a two-riser flight (seed 0): the summary holds the
    climb's time per riser, the trailing wheel's time from the first riser to the last over the
    one tread between, and the stair table prints it."""
    out = tmp_path / "up"
    args = ["--terrain", "stairs", "--steps", "2", "--controllers", "wbc-hybrid", "--episodes", "1"]
    assert compare.main([*args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = printed[printed.index("stair course (stairs):") :].splitlines()
    assert "s/riser" in table[1].split()
    row = read_csv(out / "summary.csv")[0]
    assert float(row["ascent/completed"]) == 1.0
    per_riser = float(row["ascent/riser_time_s"])
    flight = float(row["ascent/time_to_end_s"]) - float(row["approach/time_to_end_s"])
    assert per_riser == pytest.approx(flight)  # one tread between the two risers
    assert 0.5 < per_riser < 8.0  # s: four wheel steps and a tread of driving
    assert f"{per_riser:.2f}" in table[2].split()
