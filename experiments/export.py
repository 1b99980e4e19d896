"""Export a training run's latest checkpoint as an ONNX/TorchScript policy with metadata.

    python experiments/export.py RUN_DIR OUT_DIR [--checkpoint model_500.pt] [--card
        [--selection FILE.md | --screen SCREEN.json ...]]

Writes OUT_DIR/policy.onnx, policy.pt and policy.json (see atros_wbc.policy.export).
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser
from atros_wbc.policy.export import export_checkpoint
from atros_wbc.policy.runner import CheckpointError, checkpoint_iteration
from atros_wbc.policy.selection import saved_iterations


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
    parser.add_argument(
        "--screen",
        type=Path,
        nargs="+",
        default=None,
        help="with --card: the run's screen files (screen.py --out); the card's selection "
        "section is the shipping rule's on their rows, refused unless it chooses --checkpoint",
    )
    args = parser.parse_args(argv)
    if (args.selection or args.screen) and not args.card:
        print("error: --selection and --screen go with --card", file=sys.stderr)
        return 2
    if args.selection and args.screen:
        print("error: --selection or --screen, not both", file=sys.stderr)
        return 2
    if args.screen:  # refused before anything is written: the rule must choose this one
        from atros_wbc.policy.card import screen_selection

        try:
            chosen = args.checkpoint or f"model_{saved_iterations(args.run_dir)[-1]}.pt"
            screen_selection(args.run_dir, args.screen, checkpoint_iteration(chosen))
        except (OSError, IndexError, KeyError, TypeError, ValueError) as exc:
            print(f"error: --screen: {exc}", file=sys.stderr)
            return 2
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
        try:
            card = write_card(args.run_dir, args.out_dir, selection=selection, screens=args.screen)
        except (OSError, KeyError, ValueError) as exc:
            print(f"error: card: {exc}", file=sys.stderr)
            return 2
        print(f"card: {card}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
