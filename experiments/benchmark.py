"""Benchmarks, measured side by side in one run and printed as rates and ratios.

    python experiments/benchmark.py sim [terrain] [train] [wbc] [safety] [deploy] [--quick]
        [--num-envs N] [--terrain NAME] [--symmetry]

Areas: ``sim`` (physics limit vs environment vs per-environment baseline, thread-matched and
single-threaded), ``terrain`` (the box stair curriculum vs the plane vs the same stairs as a
5 cm height field), ``train`` (environment plus PPO update vs environment alone), ``wbc``
(whole-body QP tick per mode, the targets judged on the worst), ``safety`` (safety-filter
call), ``deploy`` (the loop's compute per tick with the physics stamped apart; the command
period and jitter in-process and over DDS through the sim-to-sim bridge, and the commands'
arrival at the bridge). Results and the commands that produced them are recorded in
docs/benchmarks.md; tests/test_benchmarks.py runs every area at its smallest size.
"""

from __future__ import annotations

import argparse
import sys

from atros_wbc.cli import ArgumentParser, positive_int

AREAS = ("sim", "terrain", "train", "wbc", "safety", "deploy")


def run_sim(args: argparse.Namespace) -> dict:
    from atros_wbc.sim.benchmark import benchmark_sim

    n = args.num_envs or (256 if args.quick else 1024)
    steps, reference_steps = (15, 3) if args.quick else (60, 6)
    terrain = args.terrain or "curriculum"
    return benchmark_sim(n, steps, reference_steps, terrain=terrain, num_threads=args.threads)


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

    n = args.num_envs or (128 if args.quick else 512)
    terrain = args.terrain or "flat"
    return benchmark_train(
        n,
        1 if args.quick else 3,
        terrain=terrain,
        num_threads=args.threads,
        symmetry=args.symmetry,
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
    parser.add_argument("--threads", type=positive_int, default=2)
    parser.add_argument("--symmetry", action="store_true", help="train: mirrored PPO batches")
    args = parser.parse_args(argv)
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
        result = runners[area](args)
        print(f"== {area} ==")
        for key, value in result.items():
            if isinstance(value, float):
                text = f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"
            else:
                text = str(value)
            print(f"  {key:34s} {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
