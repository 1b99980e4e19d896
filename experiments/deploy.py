"""Run a policy with its QP safety layer on the Go2W, in simulation or on the robot.

    python experiments/deploy.py [--backend sim|sim-dds|go2w] [--policy assets/policies/hybrid]
        [--safety on|off] [--commands FILE] [--duration SECONDS] [--scenario flat]
        [--robot go2w|unitree-mujoco] [--crc on|off] [--release-motion on|off]
        [--release-timeout S] [--connect-timeout S]
        [--interface eth0] [--domain D] [--realtime] [--out runs/deploy/<backend>-<time>]

Stand-up, then the policy at 50 Hz behind the safety filter, motor commands at 500 Hz; at the
end the command ramps to zero, the robot stands still and lies down, then the motors are
damped; any watchdog fault damps them at once. Commands come from a CSV file
(time,vx,vy,yaw_rate) or, without --commands and with a terminal attached, from the keyboard
(w/s, a/d, q/e, space). ``--robot`` picks the profile of what answers on DDS
(atros_wbc.deploy.profiles): the Go2W, or Unitree's simulator unitree_mujoco (state CRC off, no
motion service, wheel torque capped at its 15 N m); ``--crc`` and ``--release-motion``
override the profile. Writes trajectory.csv (the shared log schema), summary.csv (energy) and
prints the outcome. Any error before the robot moves is one line and exit code 2. On the real
robot (``go2w``) read docs/deploy.md first.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from atros_wbc.cli import ArgumentParser, nonnegative_int, positive_float
from atros_wbc.deploy.backends import (
    BACKENDS,
    CONNECT_TIMEOUT_S,
    RELEASE_TIMEOUT_S,
    open_backend,
)
from atros_wbc.deploy.commands import CommandFileError, CommandSchedule, KeyboardCommands
from atros_wbc.deploy.loop import DeployLoop, LoopConfig
from atros_wbc.deploy.profiles import PROFILES, RobotProfile
from atros_wbc.energy.report import write_summary_csv
from atros_wbc.energy.summary import summarize

DEFAULT_COMMANDS = Path(__file__).resolve().parent / "commands" / "forward_5m.csv"
DEFAULT_POLICY = Path(__file__).resolve().parents[1] / "assets" / "policies" / "hybrid"


def build_controller(policy_dir: Path, safety: bool, profile: RobotProfile = PROFILES["go2w"]):
    """The exported policy, behind its safety filter with ``safety``; the filter's torque
    limits are the policy's own capped by the robot profile's (the loop's torque guard uses the
    profile's too: one source, :attr:`RobotProfile.torque_limit`)."""
    from atros_wbc.baseline.safety import SafeActionController, SafetyConfig
    from atros_wbc.policy.runtime import PolicyRuntime

    runtime = PolicyRuntime(policy_dir)
    if not safety:
        return runtime
    limit = profile.safety_torque_limit(runtime.torque_limit)
    return SafeActionController(runtime, SafetyConfig.for_policy(runtime, torque_limit=limit))


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=BACKENDS, default="sim")
    parser.add_argument("--policy", type=Path, default=DEFAULT_POLICY)
    parser.add_argument("--safety", choices=("on", "off"), default="on")
    parser.add_argument("--commands", type=Path, default=None, help="CSV time,vx,vy,yaw_rate")
    parser.add_argument("--duration", type=positive_float, default=None, help="s of policy control")
    parser.add_argument("--scenario", default="flat", help="sim, sim-dds: the world")
    parser.add_argument(
        "--robot",
        choices=tuple(PROFILES),
        default="go2w",
        help="go2w, sim-dds: what answers on DDS (the robot, or unitree_mujoco)",
    )
    parser.add_argument(
        "--crc",
        choices=("on", "off"),
        default=None,
        help="check each state's CRC (default: the profile's)",
    )
    parser.add_argument(
        "--release-motion",
        choices=("on", "off"),
        default=None,
        help="go2w: release the motion service first (default: the profile's)",
    )
    parser.add_argument(
        "--release-timeout",
        type=positive_float,
        default=RELEASE_TIMEOUT_S,
        help="s to try releasing the motion service",
    )
    parser.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=CONNECT_TIMEOUT_S,
        help="go2w: s to wait for the first state",
    )
    parser.add_argument(
        "--interface",
        default=None,
        help="network interface (go2w: required unless the profile has one)",
    )
    parser.add_argument("--domain", type=nonnegative_int, default=None, help="DDS domain id")
    parser.add_argument("--realtime", action="store_true", help="sim: pace with the wall clock")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        if args.commands is not None:
            commands = CommandSchedule.from_csv(args.commands)
        elif sys.stdin.isatty():
            commands = KeyboardCommands()
            print("keyboard: w/s vx, a/d vy, q/e yaw rate, space stop, Ctrl-C damps and exits")
        else:
            commands = CommandSchedule.from_csv(DEFAULT_COMMANDS)
            print(f"no terminal and no --commands: using {DEFAULT_COMMANDS.name}")
        flags = {"check_crc": args.crc, "release_motion_service": args.release_motion}
        profile = PROFILES[args.robot].with_overrides(
            **{k: None if v is None else v == "on" for k, v in flags.items()}
        )
        controller = build_controller(args.policy, args.safety == "on", profile)
        ranges = getattr(controller, "policy", controller).command_ranges
        if isinstance(commands, CommandSchedule):
            commands.check_ranges(ranges)
        else:
            commands.limit_to(ranges)
    except (CommandFileError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / "deploy" / f"{args.backend}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:  # before the robot moves: a run whose log cannot be written is not started
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        print(
            f"error: cannot write the output folder {out}: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    if (out / "trajectory.csv").exists():
        print(f"error: {out} holds a run already: choose another --out", file=sys.stderr)
        return 2
    duration = args.duration
    if duration is None:
        duration = commands.duration if isinstance(commands, CommandSchedule) else 60.0
    if args.backend == "go2w":
        print(profile.summary())
    try:
        backend = open_backend(
            args.backend,
            scenario=args.scenario,
            seed=args.seed,
            realtime=args.realtime,
            interface=args.interface,
            domain=args.domain,
            profile=profile,
            release_timeout_s=args.release_timeout,
            connect_timeout_s=args.connect_timeout,
            say=print,
        )
    except (ImportError, ValueError, RuntimeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # an unexpected DDS error: still one line, before the robot moves
        print(f"error: {args.backend} backend: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    name = "policy+safety" if args.safety == "on" else "policy"
    meta = {**backend.meta, "mass": backend.mass, "policy": str(args.policy), "controller": name,
            "profile": profile.name, "torque_limit": list(profile.torque_limit)}  # fmt: skip
    config = LoopConfig(duration_s=duration, torque_limit=profile.torque_limit)
    try:
        loop = DeployLoop(backend.robot, controller, commands, config, backend.clock, meta)
        result = loop.run()
    finally:
        backend.close()
    print(f"run ended: {result.reason}{' (' + result.detail + ')' if result.detail else ''}")
    if result.reason == "completed" and result.stop_time is not None:
        still = (
            f"still after {result.still_time - result.stop_time:.2f} s"
            if result.still_time is not None
            else f"not still within {loop.config.still_timeout_s:g} s of the ramp"
        )
        print(f"  ending: command ramped to zero at {result.stop_time:.2f} s, {still}, lay down, "
              f"damped at {result.damping_time:.2f} s")  # fmt: skip
    if "link" in backend.meta:
        rate = backend.meta.get("state_rate_hz")
        rate_text = f" at {rate:.0f} Hz" if rate else ""
        print(f"  robot link: {backend.meta['link']}{rate_text}")
    if result.log is None:
        return 1
    result.log.to_csv(out / "trajectory.csv")
    policy_log = result.policy_log()
    if policy_log is None:
        print(f"  the policy never ran; wrote {out}/trajectory.csv")
        return 1
    summary = summarize(policy_log)
    summary.update({
        "reason": result.reason,
        "policy_steps": result.policy_steps,
        "safety_interventions": result.interventions,
        **result.timing(loop.config.period),
    })  # fmt: skip
    write_summary_csv([summary], out / "summary.csv")
    source = result.log.meta["base_motion_source"]
    if "bridge" in backend.meta:
        b = backend.meta["bridge"]
        print(f"  bridge (ground truth): base moved {b['distance_m']:.2f} m; "
              f"{b['commands_received']} commands, {b['crc_errors']} CRC errors")  # fmt: skip
    print(
        f"  distance {summary['distance_m']:.2f} m ({source}), mean speed "
        f"{summary['mean_speed_mps']:.2f} m/s, CoT (electrical) {summary['cot_elec']:.3f}\n"
        f"  safety interventions {result.interventions} of {result.policy_steps} policy steps\n"
        f"  command period p50 {summary['period_p50_ms']:.2f} ms, p99 "
        f"{summary['period_p99_ms']:.2f} ms\n  wrote {out}/trajectory.csv, summary.csv"
    )
    return 0 if result.reason == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
