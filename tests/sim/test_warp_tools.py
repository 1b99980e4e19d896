"""The tools around the Warp backend: the time-boxed training, the benchmark and the GPU burst
script (run here on Warp's CPU device with tiny sizes)."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from atros_wbc.policy.train import RunSettings, train
from atros_wbc.sim import make_env

ROOT = Path(__file__).resolve().parents[2]


def _run(
    args: list[str], env: dict | None = None, timeout: float = 60
) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def test_a_time_budget_stops_training_and_leaves_the_last_checkpoint(tmp_path):
    settings = RunSettings(num_envs=8, terrain="flat", num_threads=1, save_interval=50)
    start = time.monotonic()
    runner = train(settings, 10_000, tmp_path / "run", time_budget_s=6.0)
    wall = time.monotonic() - start
    done = runner.current_learning_iteration
    assert 2 <= done < 10_000
    rows = list(csv.DictReader((tmp_path / "run" / "learning_curve.csv").open()))
    assert len(rows) == done
    last = tmp_path / "run" / f"model_{done - 1}.pt"
    state = torch.load(last, weights_only=False)
    assert state["iter"] == done - 1 and "env_state" in state
    per_iteration = float(rows[-1]["wall_time_s"]) / done
    assert wall < 6.0 + 30.0 + 3 * per_iteration  # the build (seconds) + at most a chunk over


@pytest.mark.slow
def test_a_time_boxed_run_trains_the_same_networks_as_a_plain_one(tmp_path):
    """Chunked training under a budget (chunks of 1 iteration here) continues the same
    rollouts and updates: 3 iterations equal 3 plain ones bit for bit, and resuming the
    budgeted run equals the plain run too."""
    settings = RunSettings(num_envs=8, terrain="flat", num_threads=1, save_interval=1)
    plain = train(settings, 3, tmp_path / "plain")
    boxed = train(settings, 3, tmp_path / "boxed", time_budget_s=3600.0)
    assert boxed.current_learning_iteration == plain.current_learning_iteration == 3
    for key, value in plain.alg.actor.state_dict().items():
        torch.testing.assert_close(value, boxed.alg.actor.state_dict()[key], rtol=0, atol=0)
    resumed = train(settings, 4, tmp_path / "boxed", resume=True, time_budget_s=3600.0)
    plain = train(settings, 4, tmp_path / "plain", resume=True)
    for key, value in plain.alg.actor.state_dict().items():
        torch.testing.assert_close(value, resumed.alg.actor.state_dict()[key], rtol=0, atol=0)


def _script(name: str):
    """``experiments/<name>.py`` as a module (its ``main`` runs in this process)."""
    spec = importlib.util.spec_from_file_location(
        f"{name}_cli", ROOT / "experiments" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--device", "cuda:0"], "error: the native backend runs on the cpu, not 'cuda:0'"),
        (["--stage", "nope"], "error: unknown stage 'nope'; valid: train, polish"),
        (["--stage", "train", "--resume", "x"], "error: --stage picks its own start"),
    ],
)
def test_train_cli_rejects_bad_backend_and_stage_input(args, message, capsys, tmp_path):
    assert _script("train").main([*args, "--run-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message)
    assert not (tmp_path / "run").exists()


def test_make_env_names_the_valid_backends():
    with pytest.raises(ValueError, match="unknown backend 'jax'; valid backends: native, warp"):
        make_env(1, terrain="flat", backend="jax")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--backend", "warp", "--device", "tpu"], "unknown Warp device 'tpu'"),
        (["--backend", "warp", "--sizes", "16,0"], "0 must be at least 1"),
    ],
)
def test_warp_benchmark_cli_rejects_bad_input(args, message):
    result = _run([sys.executable, "experiments/benchmark.py", "sim", *args], env=_env())
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["0", "--stage", "train", "--out", "x"], "MINUTES must be a positive number"),
        (["1", "--out", "x"], "give --stage NAME or --init-from CHECKPOINT"),
        (["1", "--stage", "a", "--init-from", "b", "--out", "x"], "not both"),
        (["1", "--init-from", "missing.pt", "--out", "x"], "checkpoint 'missing.pt' not found"),
        (["1", "--stage", "train", "--bogus", "2"], "unknown option '--bogus'"),
    ],
)
def test_gpu_burst_rejects_bad_input_before_installing(args, message):
    result = _run(["bash", "scripts/gpu_burst.sh", *args], env=_env())
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr


@pytest.mark.slow
def test_warp_benchmark_prints_a_rate_per_world_count():
    from atros_wbc.sim.benchmark import benchmark_warp_sim

    result = benchmark_warp_sim(
        (2, 3), steps=3, terrain="stairs_up", device="cpu", native_step_path=True
    )
    for n in (2, 3):
        physics = result[f"warp_{n}_physics_steps_per_s"]
        assert physics > 0
        assert 0 < result[f"warp_{n}_env_steps_per_s"] < 10 * physics
        # without the physics the step is faster than the physics alone on Warp's CPU device
        assert result[f"warp_{n}_step_path_steps_per_s"] > physics
        assert result[f"native_{n}_step_path_steps_per_s"] > 0
        ratio = (
            result[f"warp_{n}_step_path_steps_per_s"] / result[f"native_{n}_step_path_steps_per_s"]
        )
        assert result[f"warp_{n}_step_path_over_native"] == pytest.approx(ratio)
        assert result[f"warp_{n}_reset_us_per_world"] > 0
        assert result[f"warp_{n}_box_window_us_per_world"] > 0


@pytest.mark.slow
def test_gpu_burst_trains_for_its_budget_on_the_cpu_and_leaves_its_outputs(tmp_path):
    out = tmp_path / "burst"
    env = {**_env(), "BURST_PYTHON": sys.executable}
    args = ["1", "--stage", "train", "--out", str(out), "--device", "cpu"]
    args += ["--num-envs", "4", "--bench-sizes", "2", "--bench-steps", "3"]
    start = time.monotonic()
    result = _run(["bash", "scripts/gpu_burst.sh", *args], env=env, timeout=900)
    wall = time.monotonic() - start
    assert result.returncode == 0, result.stderr[-2000:]
    rows = list(csv.DictReader((out / "learning_curve.csv").open()))
    iterations = len(rows)
    assert iterations >= 2
    policy = out / f"model_{iterations - 1}.pt"
    state = torch.load(policy, weights_only=False)
    assert "env_state" not in state and state["iter"] == iterations - 1  # policy-only
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert (out / "run.json").exists()
    training = (out / "training.txt").read_text()
    assert f"iterations: {iterations}" in training and "mean samples/s" in training
    bench = (out / "benchmark.txt").read_text()
    assert "warp_2_env_steps_per_s" in bench and "device                             cpu" in bench
    # the budget: the iterations used most of the minute and stopped within about an
    # iteration of it (the first iteration compiles the kernels on a fresh cache)
    trained = float(rows[-1]["wall_time_s"])  # s, sum of the iterations' times
    per_iteration = (trained - float(rows[0]["wall_time_s"])) / (iterations - 1)
    assert 30.0 <= trained <= 60.0 + 2 * per_iteration
    assert wall < 600.0


@pytest.mark.slow
def test_a_warp_run_resumes_bit_identically_on_the_cpu_device(tmp_path):
    """1 + 1 iterations equal 2 on Warp's CPU device: the environment state (host rows, models)
    is complete for the Warp backend too, the device is refilled from it."""
    settings = RunSettings(
        num_envs=4,
        terrain="stairs_up",
        num_threads=1,
        save_interval=1,
        num_steps_per_env=8,
        backend="warp",
        device="cpu",
    )
    straight = train(settings, 2, tmp_path / "a")
    train(settings, 1, tmp_path / "b")
    resumed = train(settings, 2, tmp_path / "b", resume=True)
    assert resumed.current_learning_iteration == straight.current_learning_iteration == 2
    assert json.loads((tmp_path / "b" / "run.json").read_text())["settings"]["backend"] == "warp"
    for key, value in straight.alg.actor.state_dict().items():
        torch.testing.assert_close(value, resumed.alg.actor.state_dict()[key], rtol=0, atol=0)
