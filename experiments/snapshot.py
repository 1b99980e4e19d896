"""Keep a training stage's progress in a small folder that can be committed.

    python experiments/snapshot.py runs/legged/01-train checkpoints/legged-recipe-train \\
        [--iteration 2500]

Writes the stage's ``run.json``, its learning curve up to the iteration and the policy-only copy
of its checkpoint ``model_<iteration>.pt`` (default: the latest; networks, optimizer, iteration,
RNG and curricula, without the tens of MB of environment state) into the folder
(``atros_wbc.policy.recipes.snapshot_stage``). ``train.py --recipe NAME --continue-from FOLDER``
continues the stage from it on another machine or a fresh clone, every episode restarted (not
bit-identical; the stage's ``run.json`` records the continuation). A folder of another run, or
one that holds that checkpoint already, is refused.
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser, nonnegative_int
from atros_wbc.policy.recipes import snapshot_stage
from atros_wbc.policy.runner import CheckpointError


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stage_dir", type=Path, help="a stage's (or run's) folder")
    parser.add_argument("out_dir", type=Path, help="the snapshot folder, e.g. checkpoints/NAME")
    parser.add_argument(
        "--iteration", type=nonnegative_int, default=None, help="default: the latest checkpoint"
    )
    args = parser.parse_args(argv)
    try:
        target = snapshot_stage(args.stage_dir, args.out_dir, args.iteration)
    except (CheckpointError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{target} ({target.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
