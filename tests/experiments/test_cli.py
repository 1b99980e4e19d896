"""Bad input to every command-line script: one line naming the problem, exit code 2, and no
file that existed before is changed."""

from __future__ import annotations

import importlib
import json
import shutil
import sys
from pathlib import Path

import pytest

from atros_wbc.policy.runtime import file_digest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))

POLICY = str(ROOT / "assets" / "policies" / "hybrid")

BAD_INPUTS = [
    ("compare", ["--speed", "nan"], "argument --speed: 'nan' is not a finite number"),
    ("compare", ["--speed", "inf"], "argument --speed: 'inf' is not a finite number"),
    ("compare", ["--speed", "-1"], "argument --speed: -1 must be > 0"),
    ("compare", ["--duration", "nan"], "argument --duration: 'nan' is not a finite number"),
    ("compare", ["--duration", "-5"], "argument --duration: -5 must be > 0"),
    ("compare", ["--episodes", "0"], "argument --episodes: 0 must be at least 1"),
    ("compare", ["--seed", "-1"], "argument --seed: -1 must be >= 0"),
    ("compare", ["--controllers", ","], "--controllers names no controller"),
    (
        "evaluate",
        [POLICY, "--card", "--episodes", "0"],
        "argument --episodes: 0 must be at least 1",
    ),
    ("evaluate", [POLICY, "--yaw-response", "--speed", "inf"], "'inf' is not a finite number"),
    ("evaluate", [POLICY, "--scenario", "stairs", "--steps", "x"], "'x' is not an integer"),
    ("train", ["--iterations", "0"], "argument --iterations: 0 must be at least 1"),
    ("train", ["--iterations", "-1"], "argument --iterations: -1 must be at least 1"),
    ("train", ["--save-interval", "0"], "argument --save-interval: 0 must be at least 1"),
    ("train", ["--threads", "0"], "argument --threads: 0 must be at least 1"),
    ("train", ["--promote-distance", "nan"], "'nan' is not a finite number"),
    (
        "train",
        ["--action-std", "-0.5"],
        "argument --action-std: '-0.5': the std must be a finite number > 0, got -0.5",
    ),
    (
        "train",
        ["--action-std", '{"legs": 0.1}'],
        "argument --action-std: '{\"legs\": 0.1}': the std groups must be among front_legs, "
        "rear_legs, wheels, got ['legs']",
    ),
    ("benchmark", ["sim", "--num-envs", "0"], "argument --num-envs: 0 must be at least 1"),
    ("benchmark", ["sim", "--num-envs", "-5"], "argument --num-envs: -5 must be at least 1"),
    ("benchmark", ["sim", "--terrain", "moon"], "unknown terrain 'moon'"),
    ("demo", ["--stand", "-1"], "argument --stand: -1 must be >= 0"),
    ("demo", ["--wheel-speed", "nan"], "argument --wheel-speed: 'nan' is not a finite number"),
    ("deploy", ["--duration", "nan"], "argument --duration: 'nan' is not a finite number"),
    ("deploy", ["--duration", "-5"], "argument --duration: -5 must be > 0"),
    ("screen", ["runs/none", "--episodes", "0"], "argument --episodes: 0 must be at least 1"),
    (
        "deploy",
        ["--commands", str(ROOT / "tests" / "data" / "commands_too_fast.csv")],
        "row 2: vx = 50 is outside the policy's command range [-2, 2]",
    ),
]


def run(script: str, args: list[str]) -> int:
    module = importlib.import_module(script)
    try:
        return module.main(args)
    except SystemExit as exc:  # argparse's exit, through cli.ArgumentParser
        return int(exc.code)


@pytest.mark.parametrize(("script", "args", "message"), BAD_INPUTS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, script, args, message):
    monkeypatch.chdir(tmp_path)  # every default output folder lands here, and must not appear
    before = sorted(tmp_path.rglob("*"))
    assert run(script, args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    errors = [line for line in err if line.startswith("error")]
    assert len(errors) == 1 and message in errors[0], err
    assert "Traceback" not in "\n".join(err)
    assert sorted(tmp_path.rglob("*")) == before


def test_a_truncated_network_or_an_unwritable_deploy_folder_is_one_line(tmp_path, capsys):
    policy = tmp_path / "policy"
    shutil.copytree(Path(POLICY), policy)
    data = (policy / "policy.onnx").read_bytes()
    (policy / "policy.onnx").write_bytes(data[: len(data) // 3])
    meta = json.loads((policy / "policy.json").read_text())
    digest = file_digest(policy / "policy.onnx")  # truncated at export: the digest agrees
    (policy / "policy.json").write_text(json.dumps({**meta, "onnx_sha256": digest}))
    for script, args in (
        (
            "compare",
            ["--controllers", "hybrid", "--policies", str(tmp_path), "--out", str(tmp_path / "o")],
        ),
        ("evaluate", [str(policy), "--scenario", "flat", "--episodes", "1"]),
    ):
        if script == "compare":
            (tmp_path / "hybrid").symlink_to(policy)
        assert run(script, args) == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
        assert len(errors) == 1 and "is not a readable ONNX network" in errors[0], errors
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert run("deploy", ["--out", str(blocker / "run"), "--duration", "1"]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(errors) == 1 and "cannot write the output folder" in errors[0]


CORRUPTIONS = [
    ("bad JSON", lambda meta: "{not json", "is not valid JSON"),
    ("missing key", lambda meta: {k: v for k, v in meta.items() if k != "motor"}, "'motor'"),
    (
        "wrong length",
        lambda meta: {**meta, "motor": {**meta["motor"], "kp": meta["motor"]["kp"][:12]}},
        "motor.kp: has 12 entries, expected 16",
    ),
    (
        "NaN gain",
        lambda meta: {**meta, "motor": {**meta["motor"], "kp": [float("nan")] * 16}},
        "motor.kp is not finite",
    ),
]


@pytest.mark.parametrize(
    ("kind", "corrupt", "message"), CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS]
)
@pytest.mark.parametrize("script", ["compare", "evaluate", "deploy"])
def test_bad_policy_metadata_is_one_line_in_every_script(
    tmp_path, monkeypatch, capsys, script, kind, corrupt, message
):
    """compare, evaluate and deploy refuse a corrupted policy.json with one line naming the
    field, exit 2, before anything runs (deploy: before the robot moves) and change nothing."""
    policies = tmp_path / "policies"
    policy = policies / "hybrid"
    shutil.copytree(Path(POLICY), policy)
    meta = json.loads((policy / "policy.json").read_text())
    bad = corrupt(meta)
    (policy / "policy.json").write_text(bad if isinstance(bad, str) else json.dumps(bad))
    args = {
        "compare": ["--controllers", "hybrid", "--policies", str(policies), "--episodes", "1"],
        "evaluate": [str(policy), "--scenario", "flat", "--episodes", "1"],
        "deploy": ["--policy", str(policy), "--duration", "1"],
    }[script]
    monkeypatch.chdir(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    assert run(script, args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    errors = [line for line in err if line.startswith("error")]
    assert len(errors) == 1 and message in errors[0], err
    assert "Traceback" not in "\n".join(err)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before
