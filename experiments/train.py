"""Train a PRPN policy with PPO (rsl-rl-lib).

    python experiments/train.py --variant hybrid --num-envs 512 --iterations 500 \\
        [--terrain flat|curriculum|grass|...] [--seed 0] [--run-dir runs/hybrid] \\
        [--resume RUN_DIR] [--init-from CHECKPOINT] [--action-std 0.8] [--heading-fraction 0.75]
        [--estimator-lr 1e-4] [--max-init-level 6] [--symmetry [--mirror-loss 1.0]]
        [--rewards JSON] [--commands JSON] [--randomization JSON]
        [--threads 2] [--learner-threads N]

    python experiments/train.py --recipe hybrid|no-energy|legged [--seed K] \\
        [--run-dir runs/<recipe>] [--continue-from checkpoints/<snapshot>]

    python experiments/train.py --backend warp --device cuda:0 --num-envs 4096 \
        [--stage train] [--time-budget-min 10] [--run-dir DIR]

``--recipe`` runs a named recipe's stages end to end (``atros_wbc.policy.recipes``: each stage
in its own folder, resumable after a kill, skipped once done; run the same command again to
continue; ``--continue-from SNAPSHOT`` first puts a committed stage snapshot, written by
``experiments/snapshot.py``, into its stage folder: a fresh clone continues the stage from the
snapshot's policy-only checkpoint, every episode restarted); with ``--seed K`` (K >= 1) on
training seed K (``recipes.with_seed``: every stage's seed shifted by ``K * SEED_STRIDE``; the
run folder defaults to ``runs/<recipe>-seed<K>``).
``--backend warp --device cuda:0`` steps the physics on MuJoCo Warp (the ``warp``
extra) and trains the networks on that device. ``--stage NAME`` takes a stage of the hybrid recipe:
its settings (``--num-envs`` and the backend over them) and, as its ``--init-from``, the last
committed checkpoint of the stage before it (``checkpoints/hybrid-<previous>``).
``--time-budget-min M`` stops before an iteration that would end later than M minutes after the
start, writing the last iteration's checkpoint. Writes TensorBoard logs, ``learning_curve.csv``
and atomic checkpoints ``model_<it>.pt`` every ``--save-interval`` iterations into the run
directory; ``--resume RUN_DIR`` continues the run (same settings, from its latest checkpoint)
until ``--iterations`` iterations are done. ``--threads`` steps the physics on that many threads
during the rollout (torch runs it on one); ``--learner-threads`` runs the PPO and estimator
update on that many torch threads (saved in ``run.json``: a resumed run keeps it); the script
sets ``OMP_WAIT_POLICY=PASSIVE`` (unless set) so that idle OpenMP threads sleep instead of
spinning.
"""

from __future__ import annotations

import os

# Before torch is imported (libgomp reads it once): OpenMP threads that sleep at once instead of
# spinning, so that the update's second torch thread (--learner-threads 2) yields its core to
# the physics pool and to other processes (spinning made the update 4-25x slower whenever
# another process held a core; docs/benchmarks.md). The rollout's single thread is unaffected.
if __name__ == "__main__":  # run as a script (imported by the tests: torch is loaded already)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from atros_wbc.cli import (
    ArgumentParser,
    action_std_type,
    finite_float,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from atros_wbc.policy.action_noise import ActionStd
from atros_wbc.policy.config import VARIANTS
from atros_wbc.policy.recipes import RECIPES, Stage, continue_stage, run_recipe, with_seed
from atros_wbc.policy.runner import CheckpointError
from atros_wbc.policy.train import RunSettings, train
from atros_wbc.robot.constants import ACTION_GROUPS
from atros_wbc.sim.config import PHYSICS_BACKENDS

CHECKPOINTS = Path(__file__).resolve().parent.parent / "checkpoints"
STAGES = {stage.name: stage for stage in RECIPES["hybrid"].stages}


def stage_start(name: str) -> tuple[Stage, Path | None]:
    """The hybrid recipe's stage ``name`` and the committed checkpoint it starts from: the one
    the recipe hands on, the last of the stage before it (``checkpoints/hybrid-<previous>/
    model_<its iterations - 1>.pt``; the folder may hold later ones); None for the first."""
    names = list(STAGES)
    index = names.index(name)
    if index == 0:
        return STAGES[name], None
    previous = STAGES[names[index - 1]]
    return STAGES[name], CHECKPOINTS / f"hybrid-{previous.name}" / (
        f"model_{previous.iterations - 1}.pt"
    )


def new_run(
    args: argparse.Namespace,
    settings: RunSettings,
    iterations: int,
    name: str,
    budget_s: float | None,
    init_from: Path | None,
    action_std: ActionStd | None,
    init_env: bool = False,
) -> None:
    """Train a new run of ``settings`` in ``--run-dir`` (default ``runs/<name>-<time stamp>``)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = args.run_dir or Path("runs") / f"{name}-{stamp}"
    train(
        settings,
        iterations,
        run_dir,
        init_from=init_from,
        action_std=action_std,
        init_env=init_env,
        time_budget_s=budget_s,
    )


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="hybrid", choices=VARIANTS)
    parser.add_argument("--num-envs", type=positive_int, default=None, help="default 512")
    parser.add_argument(
        "--iterations", type=positive_int, default=None, help="total iterations (default 500)"
    )
    parser.add_argument("--backend", default="native", choices=PHYSICS_BACKENDS)
    parser.add_argument(
        "--device", default=None, help="torch (and with --backend warp, Warp) device"
    )
    parser.add_argument(
        "--time-budget-min", type=positive_float, default=None, help="stop after M minutes"
    )
    parser.add_argument("--stage", default=None, help="a stage of the hybrid recipe")
    parser.add_argument("--terrain", default="flat")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--threads", type=positive_int, default=2, help="physics threads")
    parser.add_argument(
        "--learner-threads",
        type=positive_int,
        default=None,
        help=f"torch threads of the PPO and estimator update (default {RunSettings.learner_threads}"
        "; a resumed run keeps its own)",
    )
    parser.add_argument("--save-interval", type=positive_int, default=25)
    parser.add_argument(
        "--heading-fraction",
        type=finite_float,
        default=0.0,
        help="share of moving commands that hold a random heading (the robot crosses the terrain)",
    )
    parser.add_argument(
        "--estimator-lr",
        type=positive_float,
        default=1e-3,
        help="Adam learning rate of the PRPN estimator (stair stage D: 1e-4)",
    )
    parser.add_argument(
        "--desired-kl",
        type=positive_float,
        default=0.01,
        help="PPO's adaptive schedule target KL per update (smaller: smaller policy steps)",
    )
    parser.add_argument(
        "--symmetry",
        action="store_true",
        help="mirror every PPO mini-batch left-right (a turn one way teaches the other)",
    )
    parser.add_argument(
        "--mirror-loss",
        type=nonnegative_float,
        default=0.0,
        help="with --symmetry: weight of the mirror loss (the actor's asymmetry, action units^2)",
    )
    parser.add_argument(
        "--max-init-level",
        type=nonnegative_int,
        default=2,
        help="terrain curriculum: environments start at levels 0..this (a continued run: higher)",
    )
    parser.add_argument(
        "--promote-distance",
        type=positive_float,
        default=None,
        help="terrain curriculum: metres from the spawn point that promote (default half a tile)",
    )
    parser.add_argument(
        "--riser-start-share",
        type=nonnegative_float,
        default=0.0,
        help="share of the stair-up resets that start at rest against a riser (0..1)",
    )
    parser.add_argument(
        "--rewards",
        type=json.loads,
        default={},
        metavar="JSON",
        help="reward settings over the variant's, e.g. '{\"tracking_sigma\": 0.1}'",
    )
    parser.add_argument(
        "--commands",
        type=json.loads,
        default={},
        metavar="JSON",
        help="command settings over the variant's, e.g. '{\"stair_speed\": [0.3, 0.8]}'",
    )
    parser.add_argument(
        "--randomization",
        type=json.loads,
        default={},
        metavar="JSON",
        help="randomization settings over the defaults, e.g. '{\"leg_damping\": [0.05, 0.3]}'",
    )
    parser.add_argument("--run-dir", type=Path, default=None)
    parser.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR")
    parser.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="CHECKPOINT",
        help="start a new run from this checkpoint's networks (e.g. flat -> grass)",
    )
    parser.add_argument(
        "--init-env",
        action="store_true",
        help="with --init-from: start from its environment state too (curriculum levels kept)",
    )
    parser.add_argument(
        "--action-std",
        type=action_std_type(),
        default=None,
        help="a new run's initial action noise std (e.g. explore again after --init-from): a "
        f"number, or JSON per group ({', '.join(ACTION_GROUPS)}), e.g. '{{\"front_legs\": 0.05}}'",
    )
    parser.add_argument("--recipe", default=None, help=f"one of: {', '.join(RECIPES)}")
    parser.add_argument(
        "--continue-from",
        type=Path,
        default=None,
        metavar="SNAPSHOT",
        help="with --recipe: continue the stage of a committed snapshot (experiments/snapshot.py"
        ", e.g. checkpoints/legged-recipe-train) in --run-dir, e.g. on a fresh clone",
    )
    args = parser.parse_args(argv)
    device = args.device or ("cuda:0" if args.backend == "warp" else "cpu")
    budget_s = None if args.time_budget_min is None else 60.0 * args.time_budget_min
    if args.stage is not None:
        if args.stage not in STAGES:
            print(
                f"error: unknown stage {args.stage!r}; valid: {', '.join(STAGES)}", file=sys.stderr
            )
            return 2
        if args.recipe is not None or args.resume is not None or args.init_from is not None:
            print(
                "error: --stage picks its own start; drop --recipe/--resume/--init-from",
                file=sys.stderr,
            )
            return 2
    if args.recipe is not None:
        if args.recipe not in RECIPES:
            print(
                f"error: unknown recipe {args.recipe!r}; valid: {', '.join(RECIPES)}",
                file=sys.stderr,
            )
            return 2
        if args.resume is not None or args.init_from is not None:
            print("error: --recipe runs its own stages; drop --resume/--init-from", file=sys.stderr)
            return 2
    elif args.continue_from is not None:
        print("error: --continue-from continues a stage of a --recipe; name it", file=sys.stderr)
        return 2
    if args.resume is not None and args.learner_threads is not None:
        print(
            "error: a resumed run keeps the learner threads of its run.json (results differ "
            "between thread counts by rounding); drop --learner-threads",
            file=sys.stderr,
        )
        return 2
    if args.recipe is not None and args.learner_threads is not None:
        print(
            "error: --recipe runs its stages' own settings; drop --learner-threads",
            file=sys.stderr,
        )
        return 2
    learner_threads = (
        {} if args.learner_threads is None else {"learner_threads": args.learner_threads}
    )
    try:
        if args.recipe is not None:
            recipe = with_seed(RECIPES[args.recipe], args.seed)
            run_dir = args.run_dir or Path("runs") / recipe.run_name
            if args.continue_from is not None:
                stage_dir = continue_stage(recipe, run_dir, args.continue_from)
                print(f"{args.continue_from} put into {stage_dir}", flush=True)
            final = run_recipe(recipe, run_dir)
            print(f"recipe {recipe.run_name} done: {final}")
        elif args.stage is not None:
            stage, init_from = stage_start(args.stage)
            settings = replace(
                stage.settings,
                num_envs=args.num_envs or stage.settings.num_envs,
                num_threads=args.threads,
                backend=args.backend,
                device=device,
                **learner_threads,
            )
            name = f"{args.stage}-{args.backend}"
            iterations = args.iterations or stage.iterations
            new_run(args, settings, iterations, name, budget_s, init_from, stage.action_std)
        elif args.resume is not None:
            train(
                RunSettings(),
                args.iterations or 500,
                args.resume,
                resume=True,
                time_budget_s=budget_s,
            )
        else:
            settings = RunSettings(
                variant=args.variant,
                num_envs=args.num_envs or 512,
                terrain=args.terrain,
                seed=args.seed,
                num_threads=args.threads,
                save_interval=args.save_interval,
                heading_fraction=args.heading_fraction,
                estimator_learning_rate=args.estimator_lr,
                desired_kl=args.desired_kl,
                max_init_level=args.max_init_level,
                promote_distance=args.promote_distance,
                riser_start_share=args.riser_start_share,
                symmetry=args.symmetry,
                mirror_loss_coef=args.mirror_loss,
                reward_overrides=args.rewards,
                command_overrides=args.commands,
                randomization_overrides=args.randomization,
                backend=args.backend,
                device=device,
                **learner_threads,
            )
            name = f"{args.variant}-{args.terrain}"
            start = (args.init_from, args.action_std, args.init_env)
            new_run(args, settings, args.iterations or 500, name, budget_s, *start)
    except (CheckpointError, FileNotFoundError, FileExistsError, ValueError, ImportError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
