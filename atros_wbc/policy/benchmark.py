"""Training throughput (``experiments/benchmark.py train``): environment plus PPO update against
the environment alone, same configuration, measured side by side in one process; with
``profile`` also where an iteration's time goes (:func:`profile_learn`)."""

from __future__ import annotations

import contextlib
import io
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import torch

from atros_wbc.policy.recipes import HYBRID
from atros_wbc.policy.runner import PRPNRunner
from atros_wbc.policy.train import RunSettings, build_runner
from atros_wbc.profiling import profiling, shares, wrap_method

PROFILE_SECTIONS: dict[str, str] = {
    # the environment step (Go2WEnv.step and what it calls)
    "physics": "mujoco.rollout: the physics steps of every environment (BatchedSim.step)",
    "torque_envelope": "actuator force ranges from the torque-speed envelope, model by model",
    "batch_rest": "rest of BatchedSim.step: targets, delay, state copies, divergence check",
    "state": "SimState from the batch's rows (its terrain queries apart)",
    "terrain_queries": "Ground.height_at: base, wheels, riser ring, height scan, spawns",
    "ground_windows": "height-field and box windows following the robots (follow, recenter)",
    "terminations": "falls, time limits, out of bounds, done masks",
    "rewards": "reward inputs and terms, episode sums",
    "resets": "resets: curriculum, spawn poses, bookkeeping (the jobs below apart)",
    "randomization": "domain randomization of the reset environments' models",
    "reset_forward": "mj_forward of every reset environment (BatchedSim.set_state)",
    "commands": "command resampling, heading steering, pushes",
    "observations": "policy frame, history, critic observation with the height scan",
    "env_step_rest": "rest of Go2WEnv.step: action checks, host copies, extras",
    # the learner
    "policy_inference": "rollout's PPO.act: actor (PRPN estimator + MLP), critic, log-probs",
    "rollout_storage": "PPO.process_env_step and the logger's episode bookkeeping",
    "returns": "critic on the last observation, GAE",
    "ppo_update": "PPO epochs x mini-batches: forward, backward, optimizer steps",
    "ppo_mirror_batch": "mirroring the mini-batches, once per update (Symmetry.augment_batch)",
    "ppo_mirror_loss": "the mirror loss from the main pass's means (Symmetry.compute_loss)",
    "estimator_update": "PRPN estimator: velocity and swap losses, its optimizer",
    "estimator_kl_probe": "the estimator update's policy drift: actor on 2048 samples, twice",
    "logging": "CompactLogger.log: rsl-rl's statistics, learning curve, console line",
}
"""Every section of a profiled training iteration (:func:`profile_learn`), in table order, with
what it times. Each is exclusive (the sections nested in it apart); ``other`` is the rest of
the iteration (rsl-rl's loop, NaN checks, device moves)."""

_NAMES = list(PROFILE_SECTIONS)
ENV_SECTIONS: tuple[str, ...] = tuple(_NAMES[: _NAMES.index("env_step_rest") + 1])
"""The sections inside the environment step (``physics`` to ``env_step_rest``)."""


def stair_recipe_settings(
    num_envs: int,
    terrain: str,
    num_threads: int,
    symmetry: bool,
    learner_threads: int | None = None,
) -> RunSettings:
    """The hybrid recipe's main stage's settings (:data:`atros_wbc.policy.recipes.HYBRID`:
    its commands, rewards and randomization, mirrored batches with the mirror loss) at
    ``num_envs`` environments on ``terrain``; without ``symmetry`` no mirroring and no mirror
    loss; ``learner_threads`` None: the recipe's."""
    train = HYBRID.stages[0].settings
    return replace(
        train,
        num_envs=num_envs,
        terrain=terrain,
        num_threads=num_threads,
        symmetry=symmetry,
        mirror_loss_coef=train.mirror_loss_coef if symmetry else 0.0,
        learner_threads=train.learner_threads if learner_threads is None else learner_threads,
    )


def instrument(runner: PRPNRunner) -> Callable[[], None]:
    """Time, as :data:`PROFILE_SECTIONS`, the calls made outside this package's marked code:
    the environment step as a whole, the ground's height query, rsl-rl's rollout methods,
    the mirroring and the logger, by wrapping them on ``runner``'s instances. The wrappers
    only time (a no-op while no profile is active); returns the function that removes them."""
    env, alg, logger = runner.env, runner.alg, runner.logger
    wraps = [
        (env, "step", "env_step_rest"),
        (env.ground, "height_at", "terrain_queries"),
        (alg, "act", "policy_inference"),
        (alg, "process_env_step", "rollout_storage"),
        (logger, "process_env_step", "rollout_storage"),
        (alg, "compute_returns", "returns"),
        (logger, "log", "logging"),
    ]
    if alg.symmetry is not None:
        wraps += [
            (alg.symmetry, "augment_batch", "ppo_mirror_batch"),
            (alg.symmetry, "compute_loss", "ppo_mirror_loss"),
        ]
    undo = [wrap_method(obj, attr, name) for obj, attr, name in wraps]

    def remove() -> None:
        for step in reversed(undo):
            step()

    return remove


@dataclass(frozen=True)
class IterationProfile:
    """Where ``iterations`` training iterations spent their ``total_s`` [s] of wall time:
    exclusive ``seconds`` [s] and entry counts ``calls`` per section of
    :data:`PROFILE_SECTIONS` (0 for a section never entered)."""

    iterations: int
    total_s: float
    seconds: dict[str, float]
    calls: dict[str, int]

    def rows(self) -> dict[str, tuple[float, float]]:
        """``section -> (s per iteration, share of the iteration)``, every section of
        :data:`PROFILE_SECTIONS` and ``other`` (the shares add up to 1)."""
        total = shares(self.seconds, self.total_s)
        return {name: (s / self.iterations, share) for name, (s, share) in total.items()}


def profile_learn(runner: PRPNRunner, iterations: int) -> IterationProfile:
    """Run ``iterations`` training iterations of ``runner`` (``runner.learn``) with every
    section of :data:`PROFILE_SECTIONS` timed; the iterations compute exactly what unprofiled
    ones do (tests/test_benchmarks.py)."""
    remove = instrument(runner)
    try:
        with profiling() as profile:
            start = profile.clock()
            runner.learn(iterations)
            total = profile.clock() - start
    finally:
        remove()
    unknown = set(profile.seconds) - set(PROFILE_SECTIONS)
    if unknown:
        raise RuntimeError(f"sections not in PROFILE_SECTIONS: {sorted(unknown)}")
    return IterationProfile(
        iterations=iterations,
        total_s=total,
        seconds={name: profile.seconds.get(name, 0.0) for name in PROFILE_SECTIONS},
        calls={name: profile.calls.get(name, 0) for name in PROFILE_SECTIONS},
    )


def profile_table(result: dict) -> str:
    """The profile of a :func:`benchmark_train` result (``profile/<section>_s``,
    ``profile/<section>_share``) as a text table: section, s per iteration, share, and the
    environment step's and the learner's subtotals."""
    names = [*PROFILE_SECTIONS, "other"]
    lines = [f"  {'section':20s} {'s/iteration':>11s} {'share':>7s}"]
    for name in names:
        s, share = result[f"profile/{name}_s"], result[f"profile/{name}_share"]
        lines.append(f"  {name:20s} {s:11.3f} {100 * share:6.1f} %")
    env = sum(result[f"profile/{n}_share"] for n in ENV_SECTIONS)
    lines.append(f"  {'total':20s} {result['profile/total_s']:11.3f} {100.0:6.1f} %")
    physics = result["profile/physics_share"]
    lines.append(
        f"  environment step {100 * env:.1f} % (physics {100 * physics:.1f}"
        f" %), learner and the rest {100 * (1 - env):.1f} %"
    )
    lines.append(
        f"  physics / environment step {physics / env:.2f} (the environment alone at that "
        "share of its physics' rate; same iterations)"
    )
    return "\n".join(lines)


def benchmark_train(
    num_envs: int = 512,
    iterations: int = 3,
    terrain: str = "flat",
    num_threads: int = 2,
    symmetry: bool = False,
    profile: bool = False,
    learner_threads: int | None = None,
) -> dict[str, float]:
    """Env-steps/s of the environment alone (random actions) and of full PPO iterations
    (``symmetry``: mirrored mini-batches, as the stair recipe trains), threaded as
    ``experiments/train.py`` trains: the physics on ``num_threads``, the rest of the rollout
    (and the environment alone) on one torch thread, the update on ``learner_threads`` (None:
    the settings' default, :attr:`RunSettings.learner_threads`).

    ``profile``: the run as the stair recipe trains instead (:func:`stair_recipe_settings`),
    the training iterations profiled (:func:`profile_learn`): ``profile/<section>_s`` [s per
    iteration] and ``profile/<section>_share`` for every section of :data:`PROFILE_SECTIONS`
    and ``other``, ``profile/total_s`` the iteration's wall time (the training rate is of the
    same iterations)."""
    if profile:
        settings = stair_recipe_settings(num_envs, terrain, num_threads, symmetry, learner_threads)
    else:
        settings = RunSettings(
            num_envs=num_envs, terrain=terrain, num_threads=num_threads, symmetry=symmetry
        )
        if learner_threads is not None:
            settings = replace(settings, learner_threads=learner_threads)
    torch_threads = 1
    torch.set_num_threads(torch_threads)
    result: dict = {}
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
        if profile:
            found = profile_learn(runner, iterations)
            train_rate = steps * iterations * num_envs / found.total_s
            result["profile/total_s"] = found.total_s / iterations
            for name, (s, share) in found.rows().items():
                result[f"profile/{name}_s"] = s
                result[f"profile/{name}_share"] = share
        else:
            start = time.perf_counter()
            runner.learn(iterations)
            train_rate = steps * iterations * num_envs / (time.perf_counter() - start)
    env.close()
    head = {
        "num_envs": num_envs,
        "terrain": terrain,
        "symmetry": symmetry,
        "settings": "stair recipe" if profile else "RunSettings defaults",
        "torch_threads": torch_threads,
        "learner_threads": settings.learner_threads,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "unset"),
        "env_only_steps_per_s": env_rate,
        "training_steps_per_s": train_rate,
        "training_over_env": train_rate / env_rate,
    }
    return {**head, **result}
