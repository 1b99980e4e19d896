"""Keep a training stage's progress in a small folder that can be committed.

    python experiments/snapshot.py runs/legged/01-train checkpoints/legged-recipe-train \\
        [--iterations 925,950,975]

Writes the stage's ``run.json``, its learning curve up to the folder's latest checkpoint and the
policy-only copies of its checkpoints ``model_<iteration>.pt`` (default: the latest; e.g. a
shipped checkpoint and its neighbours; networks, optimizer, iteration, RNG and curricula,
without the environment's full state: 3.1 MB instead of 12.8 MB for the recipes' 256
environments) into the folder
(``atros_wbc.policy.recipes.snapshot_stage``). ``train.py --recipe NAME --continue-from FOLDER``
continues the stage from it on another machine or a fresh clone, every episode restarted (not
bit-identical; the stage's ``run.json`` records the continuation). A folder of another run, or
one that holds one of those checkpoints already, is refused.
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser
from atros_wbc.policy.recipes import snapshot_stage
from atros_wbc.policy.runner import CheckpointError


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stage_dir", type=Path, help="a stage's (or run's) folder")
    parser.add_argument("out_dir", type=Path, help="the snapshot folder, e.g. checkpoints/NAME")
    parser.add_argument(
        "--iterations",
        default=None,
        help="comma-separated checkpoint iterations (default: the latest checkpoint)",
    )
    args = parser.parse_args(argv)
    try:
        iterations = None
        if args.iterations is not None:
            iterations = [int(v) for v in args.iterations.split(",") if v.strip()]
            if not iterations or min(iterations) < 0:
                raise ValueError(f"--iterations {args.iterations!r}: iterations >= 0")
        targets = snapshot_stage(args.stage_dir, args.out_dir, iterations)
    except (CheckpointError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for target in targets:
        print(f"{target} ({target.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
