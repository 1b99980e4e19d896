"""Evaluate an exported policy: refresh its training card's table, or its robustness.

    python experiments/evaluate.py POLICY_DIR --card [--episodes 20] [--seed 100]
    python experiments/evaluate.py POLICY_DIR --robustness [--episodes 20] [--speed 1.0] [--seed 0]

``--card`` re-runs the card's evaluation (flat 0.5/1.0/1.5 m/s, turn and grass 1.0 m/s) and
replaces the evaluation section of ``training_card.md`` and ``evaluation.json`` (the training
record stays).
``--robustness`` runs ``atros_wbc.policy.evaluate.ROBUSTNESS_CASES`` on flat ground (pushes,
payload, friction, latency, motor strength; training randomization on, the named quantity
fixed) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--card", action="store_true")
    parser.add_argument("--robustness", action="store_true")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--speed", type=float, default=1.0, help="robustness: m/s")
    parser.add_argument("--seed", type=int, default=None, help="card: 100, robustness: 0")
    args = parser.parse_args(argv)
    if not (args.card or args.robustness):
        parser.error("give --card and/or --robustness")
    if args.card:
        from atros_wbc.policy.card import refresh_evaluation

        seed = 100 if args.seed is None else args.seed
        print(f"card: {refresh_evaluation(args.policy, args.episodes, seed)}")
    if args.robustness:
        from atros_wbc.policy.evaluate import evaluate_robustness

        seed = 0 if args.seed is None else args.seed
        braked = json.loads((args.policy / "policy.json").read_text())["variant"] == "legged"
        results = evaluate_robustness(args.policy, args.episodes, seed, args.speed, braked)
        print(f"{args.policy} on flat at {args.speed} m/s, {args.episodes} episodes per case\n")
        print("| case | success | falls | speed error m/s | yaw-rate error rad/s |")
        print("|---|---|---|---|---|")
        for name, r in results.items():
            print(
                f"| {name} | {r['success_rate']:.0%} | {r['fall_rate']:.0%} | "
                f"{r['speed_error_mps']:.3f} | {r['yaw_rate_error_radps']:.3f} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
