"""Run the controllers side by side on one scenario and report speed, success and energy.

    python experiments/compare.py
        [--terrain flat|grass|stairs|stairs_backward|stairs_down|slope|turn]
        [--controllers hybrid,hybrid+safety,no-energy,legged,wbc-drive,wbc-step] [--episodes 3]
        [--seed 0] [--duration S] [--speed V] [--out results/compare-<terrain>]
        [--policies assets/policies] [--render] [--riser M] [--tread M] [--steps N]
        [--video PATH.mp4]

Writes summary.csv, episodes.csv, trajectories/*.csv and PNG plots to the output folder and
prints the summary table. The README's main job.

With --video PATH.mp4, each controller's first episode is also recorded offscreen (replayed
from its trajectory, atros_wbc.video) into its own MP4 beside PATH, named after PATH's stem and
the controller ('+' written '_'): ``--video results/stairs.mp4`` writes results/stairs_hybrid.mp4,
results/stairs_hybrid_safety.mp4, ... Any of those files that exists already is refused before
an episode runs, as is a machine without offscreen GL (MUJOCO_GL=egl unless set).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

if "--render" in sys.argv or any(a == "--video" or a.startswith("--video=") for a in sys.argv):
    # MuJoCo picks its GL backend when it is first imported; Mesa's EGL needs no GPU or display
    os.environ.setdefault("MUJOCO_GL", "egl")

from tqdm import tqdm

from atros_wbc.cli import ArgumentParser, nonnegative_int, positive_float, positive_int
from atros_wbc.compare import format_segment_table, format_table, run_comparison
from atros_wbc.evaluation import (
    CONTROLLERS,
    POLICIES_DIR,
    PRIVILEGED_TERRAIN,
    TERRAIN_INPUT,
    EvaluationError,
    ScenarioWorld,
)
from atros_wbc.sim.scenarios import (
    StairGeometry,
    add_stair_arguments,
    make_scenario,
    stair_geometry_from,
)
from atros_wbc.trajectory import TrajectoryLog
from atros_wbc.video import (
    VideoError,
    check_encoder,
    check_output,
    check_suffix,
    probe_offscreen,
    record_log,
)


def video_paths(path: Path, controllers: list[str]) -> dict[str, Path]:
    """The MP4 of each controller's first episode: ``<stem>_<controller><suffix>`` beside
    ``path`` (``+`` in a controller's name written ``_``)."""
    return {
        name: path.with_name(f"{path.stem}_{name.replace('+', '_')}{path.suffix}")
        for name in controllers
    }


def record_videos(
    videos: dict[str, Path], terrain: str, seed: int, out: Path, stairs: StairGeometry | None = None
) -> list[tuple[Path, int]]:
    """Replay each controller's first episode (seed ``seed``) from ``out/trajectories`` into
    its video; returns (path, frames) per video."""
    world = ScenarioWorld(make_scenario(terrain, seed=seed, stairs=stairs))
    written = []
    for name, path in videos.items():
        log = TrajectoryLog.from_csv(out / "trajectories" / f"{name}_seed{seed}.csv")
        with tqdm(desc=f"video {path.name}", unit="frame", leave=False, disable=None) as bar:

            def progress(done: int, total: int, bar=bar) -> None:
                bar.total = total
                bar.update(done - bar.n)

            written.append((path, record_log(world.model, log, path, progress=progress)))
    return written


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
        "--render", action="store_true", help="offscreen snapshots (MUJOCO_GL=egl unless set)"
    )
    parser.add_argument(
        "--video", type=Path, default=None, help="PATH.mp4: MP4 of each controller's episode 1"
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
    videos = video_paths(args.video, controllers) if args.video is not None else {}
    if videos:
        try:  # before any episode: refuse existing files and a machine that cannot render
            check_suffix(args.video)
            for path in videos.values():
                check_output(path)
            check_encoder()
            probe_offscreen()
        except VideoError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    total = args.episodes * len(controllers)
    # disable=None: no bar when stderr is not a terminal (a log file or pipe gets no \r updates)
    bar = tqdm(total=total, desc=f"compare {args.terrain}", unit="ep", disable=None)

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
    privileged = [c for c in controllers if c in PRIVILEGED_TERRAIN]
    if privileged:
        print(
            f"note: {', '.join(privileged)} read(s) the scenario's terrain height map "
            "(privileged input; the learned policies are proprioceptive)"
        )
    perceived = [c for c in controllers if TERRAIN_INPUT.get(c) == "perceived map"]
    if perceived:
        print(
            f"note: {', '.join(perceived)} read(s) a perceived map (simulated range sensor: "
            "noise, offset, drift, lag, missing cells; atros_wbc/baseline/perception.py)"
        )
    print(f"wrote {out}/ (summary.csv, episodes.csv, trajectories/, *.png)")
    if videos:
        try:
            written = record_videos(videos, args.terrain, args.seed, out, stairs=stairs)
        except VideoError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        for path, frames in written:
            print(f"wrote {path} ({frames} frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
