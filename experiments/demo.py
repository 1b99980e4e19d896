"""Foundation demo: the Go2W stands on flat ground, then rolls forward on its wheels.

    python experiments/demo.py [--out results/demo] [--stand 2] [--roll 4] [--wheel-speed 5]

Writes ``stand_roll.csv`` (time, base height, forward speed, mean wheel speed) and
``stand_roll.png`` (base height and speed over time) to ``--out``, and prints a summary.
This is the README's main job until ``experiments/compare.py`` exists.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from atros_wbc.cli import ArgumentParser, finite_float, nonnegative_float
from atros_wbc.robot.constants import WHEEL_IDS, WHEEL_RADIUS
from atros_wbc.sim.runs import stand_then_roll


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/demo"), help="output folder")
    parser.add_argument("--stand", type=nonnegative_float, default=2.0, help="standing time [s]")
    parser.add_argument("--roll", type=nonnegative_float, default=4.0, help="rolling time [s]")
    parser.add_argument(
        "--wheel-speed", type=finite_float, default=5.0, help="wheel target [rad/s]"
    )
    args = parser.parse_args(argv)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: cannot create output folder {args.out}: {exc}", file=sys.stderr)
        return 2

    trace = stand_then_roll(args.stand, args.roll, args.wheel_speed)
    height = trace.base_pos[:, 2]
    speed = trace.base_lin_vel[:, 0]
    wheel = trace.dq[:, WHEEL_IDS].mean(axis=1)

    csv_path = args.out / "stand_roll.csv"
    np.savetxt(
        csv_path,
        np.column_stack([trace.time, height, speed, wheel]),
        delimiter=",",
        header="time_s,base_height_m,forward_speed_mps,wheel_speed_radps",
        comments="",
        fmt="%.6f",
    )
    fig, (ax_h, ax_v) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax_h.plot(trace.time, height)
    ax_h.set_ylabel("base height [m]")
    ax_v.plot(trace.time, speed, label="base forward speed")
    ax_v.plot(trace.time, WHEEL_RADIUS * wheel, "--", label="wheel radius x wheel speed")
    ax_v.axhline(WHEEL_RADIUS * args.wheel_speed, color="grey", lw=0.8, label="r x target")
    ax_v.set_ylabel("speed [m/s]")
    ax_v.set_xlabel("time [s]")
    ax_v.legend(loc="lower right")
    for ax in (ax_h, ax_v):
        ax.axvline(args.stand, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    fig.suptitle("Go2W on flat ground (MuJoCo): stand, then roll")
    fig.tight_layout()
    png_path = args.out / "stand_roll.png"
    fig.savefig(png_path, dpi=120)
    plt.close(fig)

    standing = trace.time <= args.stand
    steady = trace.time > args.stand + args.roll / 2
    print(f"standing base height: {height[standing][-1]:.3f} m")
    print(
        f"rolling speed: {speed[steady].mean():.3f} m/s "
        f"(wheel radius x target = {WHEEL_RADIUS * args.wheel_speed:.3f} m/s)"
    )
    print(f"wrote {csv_path} and {png_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
