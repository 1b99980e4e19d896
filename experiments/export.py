"""Export a training run's latest checkpoint as an ONNX/TorchScript policy with metadata.

    python experiments/export.py RUN_DIR OUT_DIR [--checkpoint model_500.pt] [--card
        [--selection FILE.md]]

Writes OUT_DIR/policy.onnx, policy.pt and policy.json (see atros_wbc.policy.export).
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser
from atros_wbc.policy.export import export_checkpoint
from atros_wbc.policy.runner import CheckpointError


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--checkpoint", default=None, help="file name inside RUN_DIR")
    parser.add_argument(
        "--card", action="store_true", help="also evaluate and write training_card.md"
    )
    parser.add_argument(
        "--selection",
        type=Path,
        default=None,
        help="with --card: a Markdown file on how the checkpoint was chosen, put in the card",
    )
    args = parser.parse_args(argv)
    try:
        paths = export_checkpoint(args.run_dir, args.out_dir, args.checkpoint)
    except (OSError, CheckpointError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    if args.card:
        from atros_wbc.policy.card import write_card

        selection = args.selection.read_text().splitlines() if args.selection else None
        print(f"card: {write_card(args.run_dir, args.out_dir, selection=selection)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
