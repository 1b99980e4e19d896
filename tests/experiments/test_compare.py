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
    ],
)
def test_bad_input_gives_a_one_line_error(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    code = compare.main([*args, "--episodes", "1", "--duration", "0.5", "--out", str(out)])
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
