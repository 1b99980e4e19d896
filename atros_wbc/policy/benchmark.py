"""Training throughput (``experiments/benchmark.py train``): environment plus PPO update against
the environment alone, same configuration, measured side by side in one process."""

from __future__ import annotations

import contextlib
import io
import time

import torch

from atros_wbc.policy.train import RunSettings, build_runner


def benchmark_train(
    num_envs: int = 512,
    iterations: int = 3,
    terrain: str = "flat",
    num_threads: int = 2,
    symmetry: bool = False,
) -> dict[str, float]:
    """Env-steps/s of the environment alone (random actions) and of full PPO iterations
    (``symmetry``: mirrored mini-batches, as the stair recipe trains)."""
    torch.set_num_threads(num_threads)
    settings = RunSettings(
        num_envs=num_envs, terrain=terrain, num_threads=num_threads, symmetry=symmetry
    )
    with contextlib.redirect_stdout(io.StringIO()):
        runner = build_runner(settings, None)
        runner.logger.total_iterations = iterations + 1
        runner.learn(1)  # warm-up
        env, steps = runner.env, runner.cfg["num_steps_per_env"]
        gen = torch.Generator().manual_seed(0)
        start = time.perf_counter()
        for _ in range(steps * iterations):
            env.step(torch.randn(num_envs, env.num_actions, generator=gen) * 0.5)
        env_rate = steps * iterations * num_envs / (time.perf_counter() - start)
        start = time.perf_counter()
        runner.learn(iterations)
        train_rate = steps * iterations * num_envs / (time.perf_counter() - start)
    env.close()
    return {
        "num_envs": num_envs,
        "terrain": terrain,
        "symmetry": symmetry,
        "env_only_steps_per_s": env_rate,
        "training_steps_per_s": train_rate,
        "training_over_env": train_rate / env_rate,
    }
