"""Benchmarks, measured side by side in one run and printed as rates and ratios.

    python experiments/benchmark.py sim [terrain] [train] [wbc] [safety] [deploy] [--quick]
        [--num-envs N] [--terrain NAME] [--symmetry]
    python experiments/benchmark.py train --profile [--terrain curriculum-stairs]
        [--num-envs 256] [--symmetry] [--learner-threads N]
    python experiments/benchmark.py sim --backend warp [--device cuda:0|cpu]
        [--sizes 1024,4096,8192] [--steps 30] [--terrain curriculum-stairs] [--native-step-path]

Areas: ``sim`` (physics limit vs environment vs per-environment baseline, thread-matched and
single-threaded), ``terrain`` (the box stair curriculum vs the plane vs the same stairs as a
5 cm height field), ``train`` (environment plus PPO update vs environment alone; with
``--profile`` the stair recipe's run, each iteration's wall time split by job into a table),
``wbc`` (whole-body QP tick per mode, the targets judged on the worst), ``safety`` (safety-filter
call), ``deploy`` (the loop's compute per tick with the physics stamped apart; the command
period and jitter in-process and over DDS through the sim-to-sim bridge, and the commands'
arrival at the bridge). ``sim --backend warp`` measures the MuJoCo Warp backend instead:
env-steps/s at each world count of ``--sizes`` on ``--device`` (physics alone, the full
environment step with randomization on, and the step path with the physics removed; with
``--native-step-path`` the native backend's step path beside it; on Warp's CPU device use a
few worlds and steps). Results
and the commands that produced them are recorded in docs/benchmarks.md; tests/test_benchmarks.py
runs every area at its smallest size.
"""

from __future__ import annotations

import os

# before torch is imported: idle OpenMP threads sleep at once (as experiments/train.py sets)
if __name__ == "__main__":  # run as a script (imported by the tests: torch is loaded already)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import sys

from atros_wbc.cli import ArgumentParser, positive_int
from atros_wbc.sim.config import PHYSICS_BACKENDS

AREAS = ("sim", "terrain", "train", "wbc", "safety", "deploy")


def run_sim(args: argparse.Namespace) -> dict:
    if args.backend == "warp":
        from atros_wbc.sim.benchmark import benchmark_warp_sim

        return benchmark_warp_sim(
            args.sizes,
            args.steps or 30,
            args.terrain or "curriculum-stairs",
            args.device,
            native_step_path=args.native_step_path,
        )
    from atros_wbc.sim.benchmark import benchmark_sim

    n = args.num_envs or (256 if args.quick else 1024)
    steps, reference_steps = (15, 3) if args.quick else (60, 6)
    terrain = args.terrain or "curriculum"
    return benchmark_sim(n, steps, reference_steps, terrain=terrain, num_threads=args.threads)


def _sizes(text: str) -> tuple[int, ...]:
    """``"1024,4096"`` -> ``(1024, 4096)``; each a positive integer."""
    return tuple(positive_int(part) for part in text.split(","))


def run_terrain(args: argparse.Namespace) -> dict:
    from atros_wbc.sim.benchmark import (
        benchmark_terrains,
        physics_by_terrain_type,
        wheel_shape_rates,
    )

    n = args.num_envs or 256
    steps = 12 if args.quick else 30
    rates = benchmark_terrains(n, steps, num_threads=args.threads)
    shapes = wheel_shape_rates(500 if args.quick else 2000)
    return {**rates, **physics_by_terrain_type(steps=steps), **shapes}


def run_train(args: argparse.Namespace) -> dict:
    from atros_wbc.policy.benchmark import benchmark_train

    if args.profile:  # the stair recipe's run: 256 environments on the stair curriculum
        n = args.num_envs or (128 if args.quick else 256)
        terrain = args.terrain or "curriculum-stairs"
    else:
        n = args.num_envs or (128 if args.quick else 512)
        terrain = args.terrain or "flat"
    return benchmark_train(
        n,
        1 if args.quick else 3,
        terrain=terrain,
        num_threads=args.threads,
        symmetry=args.symmetry,
        profile=args.profile,
        learner_threads=args.learner_threads,
    )


def run_wbc(args: argparse.Namespace) -> dict:
    from atros_wbc.baseline.benchmark import benchmark_wbc

    return benchmark_wbc(quick=args.quick)


def run_safety(args: argparse.Namespace) -> dict:
    from atros_wbc.baseline.benchmark import benchmark_safety

    return benchmark_safety(quick=args.quick)


def run_deploy(args: argparse.Namespace) -> dict:
    from atros_wbc.deploy.benchmark import benchmark_deploy

    return benchmark_deploy(duration_s=3.0 if args.quick else 10.0)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("areas", nargs="+", help=f"one or more of: {', '.join(AREAS)}")
    parser.add_argument("--quick", action="store_true", help="a smaller run, under a minute")
    parser.add_argument("--num-envs", type=positive_int, default=None)
    parser.add_argument("--terrain", default=None, help="sim: curriculum, train: flat")
    parser.add_argument("--threads", type=positive_int, default=2, help="physics threads")
    parser.add_argument(
        "--learner-threads",
        type=positive_int,
        default=None,
        help="train: torch threads of the PPO and estimator update (default: RunSettings')",
    )
    parser.add_argument("--symmetry", action="store_true", help="train: mirrored PPO batches")
    parser.add_argument(
        "--profile",
        action="store_true",
        help="train: the stair recipe's settings, each iteration's time by job (a table)",
    )
    parser.add_argument("--backend", default="native", choices=PHYSICS_BACKENDS, help="sim")
    parser.add_argument("--device", default="cuda:0", help="sim --backend warp: Warp device")
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=(1024, 4096, 8192),
        help="sim --backend warp: world counts, comma-separated",
    )
    parser.add_argument("--steps", type=positive_int, default=None, help="sim --backend warp")
    parser.add_argument(
        "--native-step-path",
        action="store_true",
        help="sim --backend warp: also time the native backend's step path at each size",
    )
    args = parser.parse_args(argv)
    if args.profile and "train" not in args.areas:
        print("error: --profile profiles the train area", file=sys.stderr)
        return 2
    if args.backend == "warp" and args.areas != ["sim"]:
        print("error: --backend warp measures the sim area only", file=sys.stderr)
        return 2
    if args.backend == "warp" and not (args.device == "cpu" or args.device.startswith("cuda")):
        print(f"error: unknown Warp device {args.device!r}; use cpu or cuda:N", file=sys.stderr)
        return 2
    unknown = [a for a in args.areas if a not in AREAS]
    if unknown:
        valid = ", ".join(AREAS)
        print(f"error: unknown benchmark {unknown[0]!r}; valid: {valid}", file=sys.stderr)
        return 2
    from atros_wbc.sim.config import TERRAIN_CHOICES

    if args.terrain is not None and args.terrain not in TERRAIN_CHOICES:
        valid = ", ".join(TERRAIN_CHOICES)
        print(f"error: unknown terrain {args.terrain!r}; valid: {valid}", file=sys.stderr)
        return 2
    runners = {
        "sim": run_sim,
        "terrain": run_terrain,
        "train": run_train,
        "wbc": run_wbc,
        "safety": run_safety,
        "deploy": run_deploy,
    }
    for area in args.areas:
        try:
            result = runners[area](args)
        except ImportError as exc:  # an optional extra (the Warp backend) is not installed
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"== {area} ==")
        for key, value in result.items():
            if area == "train" and args.profile and key.startswith("profile/"):
                continue  # the table below
            if isinstance(value, float):
                text = f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"
            else:
                text = str(value)
            print(f"  {key:34s} {text}")
        if area == "train" and args.profile:
            from atros_wbc.policy.benchmark import profile_table

            print("== train profile (s per iteration, share) ==")
            print(profile_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
