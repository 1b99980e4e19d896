"""Run the controllers side by side on one scenario and report speed, success and energy.

    python experiments/compare.py
        [--terrain flat|grass|stairs|stairs_backward|stairs_down|slope|turn]
        [--controllers hybrid,hybrid+safety,no-energy,legged,wbc-drive,wbc-step] [--episodes 3]
        [--seed 0] [--duration S] [--speed V] [--out results/compare-<terrain>]
        [--policies assets/policies] [--render] [--riser M] [--tread M] [--steps N]

Writes summary.csv, episodes.csv, trajectories/*.csv and PNG plots to the output folder and
prints the summary table. The README's main job.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

if "--render" in sys.argv:  # MuJoCo picks its GL backend when it is first imported
    os.environ.setdefault("MUJOCO_GL", "osmesa")

from tqdm import tqdm

from atros_wbc.cli import ArgumentParser, nonnegative_int, positive_float, positive_int
from atros_wbc.compare import format_segment_table, format_table, run_comparison
from atros_wbc.evaluation import CONTROLLERS, POLICIES_DIR, EvaluationError
from atros_wbc.sim.scenarios import add_stair_arguments, stair_geometry_from


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--terrain", default="flat", help="scenario name")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--episodes", type=positive_int, default=3)
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument(
        "--duration", type=positive_float, default=None, help="s, default: the scenario's"
    )
    parser.add_argument(
        "--speed", type=positive_float, default=None, help="m/s, default: the scenario's"
    )
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--policies", type=Path, default=POLICIES_DIR)
    parser.add_argument(
        "--render", action="store_true", help="offscreen snapshots (MUJOCO_GL=osmesa or egl)"
    )
    add_stair_arguments(parser)
    args = parser.parse_args(argv)
    try:
        stairs = stair_geometry_from(args, args.terrain)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    out = args.out or Path("results") / f"compare-{args.terrain}"
    if not controllers:
        print("error: --controllers names no controller", file=sys.stderr)
        return 2
    bar = tqdm(total=args.episodes * len(controllers), desc=f"compare {args.terrain}", unit="ep")

    def progress(message: str) -> None:
        bar.set_postfix_str(message, refresh=False)
        bar.update(1)

    try:
        rows = run_comparison(
            args.terrain,
            controllers,
            args.episodes,
            args.seed,
            out,
            duration=args.duration,
            speed=args.speed,
            policies_dir=args.policies,
            progress=progress,
            render=args.render,
            notify=lambda message: tqdm.write(message),
            stairs=stairs,
        )
    except (EvaluationError, OSError) as exc:
        bar.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bar.close()
    print(format_table(rows))
    segment_table = format_segment_table(rows)
    if segment_table:
        print(f"\nstair course ({args.terrain}):\n{segment_table}")
    print(f"wrote {out}/ (summary.csv, episodes.csv, trajectories/, *.png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
