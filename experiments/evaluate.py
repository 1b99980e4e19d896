"""Evaluate an exported policy: refresh its training card's table, or its robustness.

    python experiments/evaluate.py POLICY_DIR --card [--episodes 20] [--seed 100]
    python experiments/evaluate.py POLICY_DIR --robustness [--episodes 20] [--speed 1.0] [--seed 0]
    python experiments/evaluate.py POLICY_DIR --yaw-response [--episodes 4] [--speed 1.0]
    python experiments/evaluate.py POLICY_DIR --tracking targets [--randomized] [--episodes 4]
        [--seed 0]
    python experiments/evaluate.py POLICY_DIR --scenario stairs [--riser 0.14] [--tread 0.28]
        [--steps 5] [--episodes 20] [--speed 0.5] [--seed 0] [--randomized]

``--card`` re-runs the card's evaluation (flat 0.5/1.0/1.5 m/s, turn and grass 1.0 m/s) and
replaces the evaluation section of ``training_card.md`` and ``evaluation.json`` (the training
record stays).
``--robustness`` runs ``atros_wbc.policy.evaluate.ROBUSTNESS_CASES`` on flat ground (pushes,
payload, friction, latency, motor strength; evaluation randomization on, the named quantity
fixed) and prints a Markdown table.
``--scenario`` runs one evaluation course in the batched environment (nominal, or with the
evaluation randomization under ``--randomized``) and prints its success, falls, tracking and the
share of episodes that completed each segment; the stair courses take ``--riser``, ``--tread``,
``--steps``.
``--yaw-response`` holds constant commands (``--speed``, yaw rates from -1 to 1 rad/s) on flat
ground and prints the steady yaw rate the policy reaches for each (``yaw_response``).
``--tracking grid|targets`` holds each command of the tracking protocol's grid, or the tracking
targets' turns, sideways and straight commands that checkpoint screening scores
(``selection.TARGET_COMMANDS``), on flat ground
(nominal, or randomized) and prints one row per command (``command_tracking``): its ratios,
falls, share of time with a wheel off the ground and electrical cost of transport.
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser, nonnegative_int, positive_float, positive_int
from atros_wbc.policy.metadata import PolicyLoadError, read_metadata
from atros_wbc.sim.scenarios import SCENARIO_NAMES, add_stair_arguments, stair_geometry_from


def run(args, episodes: int, speed: float, braked: bool, stairs) -> None:
    """The evaluations asked for on the command line, printed."""
    if args.card:
        from atros_wbc.policy.card import refresh_evaluation

        seed = 100 if args.seed is None else args.seed
        print(f"card: {refresh_evaluation(args.policy, episodes, seed)}")
    if args.robustness:
        from atros_wbc.policy.evaluate import evaluate_robustness

        seed = 0 if args.seed is None else args.seed
        results = evaluate_robustness(args.policy, episodes, seed, speed, braked)
        print(f"{args.policy} on flat at {speed} m/s, {episodes} episodes per case\n")
        print("| case | success | falls | speed error m/s | yaw-rate error rad/s |")
        print("|---|---|---|---|---|")
        for name, r in results.items():
            print(
                f"| {name} | {r['success_rate']:.0%} | {r['fall_rate']:.0%} | "
                f"{r['speed_error_mps']:.3f} | {r['yaw_rate_error_radps']:.3f} |"
            )
    if args.yaw_response:
        from atros_wbc.policy.evaluate import yaw_response

        n = 4 if args.episodes is None else args.episodes
        rows = yaw_response(
            args.policy, speed, episodes=n, seed=args.seed or 0, wheels_braked=braked
        )
        print(f"{args.policy} on flat at {speed} m/s, {n} episodes per command\n")
        print("| yaw-rate command rad/s | yaw rate rad/s | speed m/s | falls |")
        print("|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['command_yaw_rate']:+.1f} | {r['yaw_rate']:+.2f} | {r['speed']:.2f} | "
                f"{r['falls']} |"
            )
    if args.tracking is not None:
        from atros_wbc.policy.selection import TARGET_COMMANDS
        from atros_wbc.policy.tracking import command_tracking

        n = 4 if args.episodes is None else args.episodes
        commands = TARGET_COMMANDS if args.tracking == "targets" else None
        rows = command_tracking(
            args.policy, "flat", args.randomized, n, args.seed or 0, commands=commands,
            wheels_braked=braked,
        )  # fmt: skip
        kind = "randomized" if args.randomized else "nominal"
        print(f"{args.policy}: {args.tracking} commands on flat, {kind}, {n} episodes each\n")
        print("| command (vx, vy, wz) | vx ratio | vy ratio | wz ratio | falls | wheel off | "
              "CoT elec |\n|---|---|---|---|---|---|---|")  # fmt: skip
        for r in rows:
            cells = [f"{r[k]:.2f}" for k in ("ratio_vx", "ratio_vy", "ratio_wz")]
            print(
                f"| {r['controller']} | {' | '.join(cells)} | {r['falls']} | "
                f"{r['lifted_share']:.0%} | {r['cot_elec']:.2f} |"
            )
    if args.reward_scale:
        from atros_wbc.policy.evaluate import reward_rates

        n = 4 if args.episodes is None else args.episodes
        rates = reward_rates(args.policy, speed, n, args.seed or 0, wheels_braked=braked)
        tracking = rates.get("tracking_lin_vel", float("nan"))
        print(f"{args.policy} on flat at {speed} m/s, {n} episodes, default weights\n")
        print("| term | weighted reward per s | share of tracking_lin_vel |")
        print("|---|---|---|")
        for name, rate in sorted(rates.items(), key=lambda kv: -abs(kv[1])):
            print(f"| {name} | {rate:+.2e} | {abs(rate) / tracking:.2e} |")
    if args.scenario is not None:
        from atros_wbc.policy.evaluate import evaluate_policy

        result = evaluate_policy(
            args.policy,
            args.scenario,
            episodes,
            seed=args.seed or 0,
            speed=args.speed,
            wheels_braked=braked,
            perturbation=None if args.randomized else {"enabled": False},
            stairs=stairs,
        )
        where = stairs or "default geometry"
        print(f"{args.policy} on {args.scenario} ({where}), {episodes} episodes")
        for key, value in result.items():
            print(
                f"  {key:32s} {value:.3g}" if isinstance(value, float) else f"  {key:32s} {value}"
            )


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--card", action="store_true")
    parser.add_argument("--robustness", action="store_true")
    parser.add_argument("--yaw-response", action="store_true")
    parser.add_argument(
        "--reward-scale",
        action="store_true",
        help="each reward term's weighted reward per second while driving on flat ground",
    )
    parser.add_argument("--scenario", default=None, help=", ".join(SCENARIO_NAMES))
    parser.add_argument(
        "--tracking",
        choices=("grid", "targets"),
        default=None,
        help="held commands on flat ground: the tracking grid or the tracking targets",
    )
    parser.add_argument(
        "--randomized",
        action="store_true",
        help="scenario, tracking: the evaluation randomization (model errors included)",
    )
    add_stair_arguments(parser)
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="default 20 (yaw response 4)"
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=None,
        help="m/s; robustness, yaw response: 1.0, scenario: its own",
    )
    parser.add_argument(
        "--seed", type=nonnegative_int, default=None, help="card: 100, robustness: 0"
    )
    args = parser.parse_args(argv)
    if not (
        args.card
        or args.robustness
        or args.yaw_response
        or args.reward_scale
        or args.scenario
        or args.tracking
    ):
        parser.error(
            "give --card, --robustness, --yaw-response, --reward-scale, --tracking and/or "
            "--scenario"
        )
    if not (args.policy / "policy.json").is_file():
        print(f"error: no policy.json in {args.policy}", file=sys.stderr)
        return 2
    stairs = None
    if args.scenario is not None:
        if args.scenario not in SCENARIO_NAMES:
            valid = ", ".join(SCENARIO_NAMES)
            print(f"error: unknown scenario {args.scenario!r}; valid: {valid}", file=sys.stderr)
            return 2
        try:
            stairs = stair_geometry_from(args, args.scenario)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    speed = 1.0 if args.speed is None else args.speed
    episodes = 20 if args.episodes is None else args.episodes
    try:
        braked = read_metadata(args.policy / "policy.json")["variant"] == "legged"
        run(args, episodes, speed, braked, stairs)
    except PolicyLoadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
