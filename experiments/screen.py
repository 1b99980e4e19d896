"""Screen a training run's checkpoints on the box stair courses, on screening seeds only.

    python experiments/screen.py RUN_DIR [--iterations 100,150 | --every 50] [--episodes 40]
        [--seed 1000] [--nominal] [--out screen.json]

Exports each checkpoint, runs ``stairs`` (ascent), ``stairs_backward`` (ascent) and
``stairs_down`` (descent) in the batched environment with the evaluation randomization
(``EVALUATION_RANDOMIZATION``: the default one and the drive-train model errors; or nominal)
on seeds from 1000 (``atros_wbc.policy.selection``: report seeds lie below), and prints
a Markdown table. ``--courses stairs,flat,yaw`` adds flat-ground tracking at 1.5 m/s
(nominal model; its speed error in m/s) and the turning response to +-1 rad/s at 1.0 m/s (the
weaker direction's yaw rate in rad/s); ``steer`` the weakest yaw ratio of +-1 rad/s turns in
place and at 1.0 m/s and the weaker lateral ratio at +-0.3 m/s (randomized); ``roll`` the
largest share of time with a wheel off the ground driving straight at 0.5, 1.0 and 1.5 m/s and
the electrical cost of transport at 1.0 m/s (randomized; a hybrid should roll there);
``targets`` the smallest and largest yaw ratio over the steering targets' turns (0.5-1.5 rad/s
both ways at 0, 0.5, 1.0 and 1.5 m/s) and lateral ratio (0.3 and 0.5 m/s both ways), the
largest forward RMSE straight at 0.5-1.5 m/s, the forward ratio at 2 m/s and the largest yaw
drift straight ahead (m/s, -, rad/s); ``grid`` (and ``grid_nominal``) the falls over the
report's whole flat command grid (every ``vx x wz`` pair: the share of all its episodes and of
the worst command's). Choose a
checkpoint here, then report it and its neighbours on report seeds (``compare.py``,
``evaluate.py --card``). ``--levels`` runs no episode: it prints the terrain curriculum's mean
level per terrain type at each checkpoint (the stair types with their riser height), which the
training's one mean level hides; ``--rewards`` what each reward term paid around each
checkpoint (from the run's TensorBoard events). ``--out FILE`` writes the rows to a JSON file as
each checkpoint finishes; the same command again continues a screen that was stopped (the
checkpoints already in the file are read, not run again), and a file that holds a screen of
other settings, or no screen, is refused. ``--select`` applies the shipping rule to the rows
(``selection.choose_checkpoint``: the targets of ``selection.SHIP_TARGETS``, a checkpoint and its
two screened neighbours meeting all of them, the latest such; else the fewest misses) and
prints each row's misses and the choice; it needs the courses of ``selection.SHIP_COURSES``.
``--jobs N`` screens N checkpoints at once, each in a process of its own (the same rows).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from pathlib import Path

from atros_wbc.cli import ArgumentParser, action_std_type, nonnegative_int, positive_int
from atros_wbc.policy.selection import (
    REWARD_WINDOW,
    SCREEN_COURSES,
    SCREEN_SEED,
    SHIP_COURSES,
    TRACKING_COURSES,
    TRACKING_SPEED,
    TURN_RATE,
    cell,
    choose_checkpoint,
    curriculum_levels,
    reward_rates,
    run_name,
    run_wheels_braked,
    saved_iterations,
    screen_checkpoint,
    single_thread_worker,
)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--iterations", default=None, help="comma-separated checkpoint iterations")
    parser.add_argument(
        "--every", type=positive_int, default=None, help="every Nth saved iteration"
    )
    parser.add_argument(
        "--episodes",
        type=positive_int,
        default=40,
        help="per course (40: a 78 %% rate reads 78 +- 7 %%; 10 episodes read 100 %% for it)",
    )
    parser.add_argument("--seed", type=nonnegative_int, default=SCREEN_SEED)
    parser.add_argument("--nominal", action="store_true", help="randomization off")
    parser.add_argument(
        "--action-noise",
        type=action_std_type(allow_zero=True),
        default=0.0,
        help="std of Gaussian noise on every action, or JSON per action group, e.g. "
        "'{\"front_legs\": 0.08}' (a deadlock probe; 0 = as deployed)",
    )
    parser.add_argument(
        "--courses",
        default=None,
        help="comma-separated screened courses ("
        + ", ".join(course for course, _ in SCREEN_COURSES)
        + "; default all; steep: forwards ascent of 15 cm risers on 0.27 m treads; "
        + f"flat: speed error at {TRACKING_SPEED} m/s, nominal; yaw: the "
        + f"weaker turning response to +-{TURN_RATE} rad/s at 1.0 m/s; steer: the weakest "
        + "yaw ratio of turns in place and at 1 m/s and the weaker lateral ratio at 0.3 m/s; "
        + "roll: the largest share of time with a wheel lifted driving straight at 0.5-1.5 m/s "
        + "and the electrical CoT at 1 m/s; targets: the smallest and largest yaw ratio of "
        + "0.5-1.5 rad/s turns at 0-1.5 m/s, lateral ratio at 0.3 and 0.5 m/s, forward RMSE at "
        + "0.5-1.5 m/s, ratio at 2 m/s and yaw drift straight; "
        + "targets_nominal: the same on the nominal model; grid, grid_nominal: the falls "
        + "over the report's whole flat command grid, randomized and nominal)",
    )
    parser.add_argument(
        "--levels",
        action="store_true",
        help="no episodes: the terrain curriculum's mean level per terrain type at each "
        "checkpoint (and the stair types' riser height there)",
    )
    parser.add_argument(
        "--rewards",
        action="store_true",
        help="no episodes: each reward term's rate per second of episode around each "
        f"checkpoint (the run's TensorBoard events, mean of {REWARD_WINDOW} iterations)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="JSON file of the rows, written as each checkpoint finishes; the same command "
        "again continues the screen (checkpoints in the file are not run again)",
    )
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=1,
        help="checkpoints screened at once, each in its own process on one core (rows as in "
        "one process: every episode's seed is the screen's)",
    )
    parser.add_argument(
        "--select",
        action="store_true",
        help="apply the shipping rule to the rows: each row's missed targets and the chosen "
        "checkpoint (needs the courses " + ",".join(SHIP_COURSES) + ")",
    )
    args = parser.parse_args(argv)
    courses = SCREEN_COURSES
    if args.courses is not None:
        wanted = [c.strip() for c in args.courses.split(",") if c.strip()]
        known = dict(SCREEN_COURSES + TRACKING_COURSES)
        unknown = [c for c in wanted if c not in known]
        if unknown or not wanted:
            valid = ", ".join(known)
            print(f"error: --courses {args.courses!r}: valid courses are {valid}", file=sys.stderr)
            return 2
        courses = tuple((c, known[c]) for c in wanted)
    saved = saved_iterations(args.run_dir)
    if not saved:
        print(f"error: no checkpoint (model_<iteration>.pt) in {args.run_dir}", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    try:
        if args.iterations:
            iterations = [int(v) for v in args.iterations.split(",") if v.strip()]
        elif args.every:
            if args.every < 1:
                raise ValueError("--every must be at least 1")
            iterations = [i for i in saved if i % args.every == 0]
        else:
            iterations = saved[-1:]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    missing = [i for i in iterations if i not in saved]
    if missing or not iterations:
        print(f"error: no checkpoint for iterations {missing} in {args.run_dir}", file=sys.stderr)
        return 2
    if args.out is not None and (args.levels or args.rewards):
        print("error: --out writes a screen's episodes, not --levels or --rewards", file=sys.stderr)
        return 2
    if args.select and (args.levels or args.rewards):
        print("error: --select chooses from a screen's episodes, not --levels or --rewards",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.select:
        absent = [c for c in SHIP_COURSES if c not in dict(courses)]
        if absent or len(iterations) < 3:
            need = f"the courses {','.join(absent)}" if absent else "three or more iterations"
            print(f"error: --select needs {need}", file=sys.stderr)
            return 2
        try:
            braked = run_wheels_braked(args.run_dir)
        except (OSError, KeyError, ValueError) as exc:
            print(f"error: {args.run_dir}: no variant in run.json ({exc})", file=sys.stderr)
            return 2
    if args.levels:
        return _print_levels(args.run_dir, iterations)
    if args.rewards:
        return _print_rewards(args.run_dir, iterations)
    screen = {
        "run_dir": run_name(args.run_dir),
        "episodes": args.episodes,
        "seed": args.seed,
        "randomized": not args.nominal,
        "courses": [course for course, _ in courses],
        "action_noise": args.action_noise,
    }
    done: dict[int, dict] = {}
    if args.out is not None and args.out.exists():
        try:
            done = _read_screen(args.out, screen)
        except ValueError as exc:
            print(f"error: --out {args.out}: {exc}; use another --out", file=sys.stderr)
            return 2
    todo = [i for i in iterations if i not in done]
    job = partial(
        screen_checkpoint,
        args.run_dir,
        episodes=args.episodes,
        seed=args.seed,
        randomized=not args.nominal,
        courses=courses,
        action_noise=args.action_noise,
    )
    try:
        for iteration, row in _screen_all(job, todo, args.jobs):
            done[iteration] = row
            if args.out is not None:
                _write_screen(args.out, screen, done)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = [done[i] for i in iterations]
    keys = [k for k in rows[0] if k != "iteration"]
    condition = "nominal" if args.nominal else "randomized"
    if args.action_noise:
        condition += f", action noise std {args.action_noise}"
    print(f"{args.run_dir}: {args.episodes} episodes per cell, seeds {args.seed}+, {condition}\n")
    print("| iteration | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for row in rows:
        cells = [cell(k, row[k]) for k in keys]
        print(f"| {row['iteration']} | " + " | ".join(cells) + " |")
    if args.select:
        selection = choose_checkpoint(rows, braked)
        print("\nmissed targets" + (" (wheels braked: no rolling target)" if braked else ""))
        for iteration, missed in selection.misses.items():
            print(f"- {iteration}: " + (", ".join(missed) or "none"))
        print("\n" + selection.summary())
    return 0


def _screen_all(job, iterations: list[int], jobs: int):
    """``(iteration, row)`` of ``job`` for each iteration as it finishes: in this process, or
    in ``jobs`` worker processes (spawned: no forked simulator or torch threads)."""
    if jobs == 1 or len(iterations) <= 1:
        yield from (job(i) for i in iterations)
        return
    context = multiprocessing.get_context("spawn")
    workers = min(jobs, len(iterations))
    with ProcessPoolExecutor(workers, mp_context=context, initializer=single_thread_worker) as pool:
        futures = [pool.submit(job, i) for i in iterations]
        for future in as_completed(futures):
            yield future.result()


def _read_screen(path: Path, screen: dict) -> dict[int, dict]:
    """The rows of the screen file ``path`` by iteration; ValueError unless it holds a screen
    with exactly the settings ``screen`` (run folder, episodes, seed, randomization, courses,
    action noise)."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"not a screen file ({exc})") from None
    if not isinstance(saved, dict) or "rows" not in saved or "screen" not in saved:
        raise ValueError("not a screen file (no 'screen' and 'rows')")
    if saved["screen"] != screen:
        differ = sorted(k for k in screen if saved["screen"].get(k) != screen[k])
        raise ValueError(f"holds a screen of other settings ({', '.join(differ) or 'keys'})")
    return {int(row["iteration"]): row for row in saved["rows"]}


def _write_screen(path: Path, screen: dict, rows: dict[int, dict]) -> None:
    """Write the screen file atomically (a temporary file beside it, then renamed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    record = {"screen": screen, "rows": [rows[i] for i in sorted(rows)]}
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, path)


def _print_levels(run_dir: Path, iterations: list[int]) -> int:
    """The ``--levels`` table: mean curriculum level per terrain type per checkpoint."""
    try:
        terrain = json.loads((run_dir / "run.json").read_text())["settings"]["terrain"]
        rows = {i: curriculum_levels(run_dir / f"model_{i}.pt", terrain) for i in iterations}
    except (OSError, KeyError, ValueError) as exc:
        print(f"error: {run_dir}: {exc}", file=sys.stderr)
        return 2
    types = list(next(iter(rows.values())))
    print(f"{run_dir}: mean terrain level per type ({terrain}; riser height of the stair types)\n")
    print("| iteration | " + " | ".join(types) + " |")
    print("|---" * (len(types) + 1) + "|")
    for i, levels in rows.items():
        cells = [
            f"{mean:.1f}" + (f" ({100 * riser:.0f} cm)" if riser == riser else "")
            for mean, riser in (levels[t] for t in types)
        ]
        print(f"| {i} | " + " | ".join(cells) + " |")
    return 0


def _print_rewards(run_dir: Path, iterations: list[int]) -> int:
    """The ``--rewards`` table: each reward term's rate per checkpoint, one row per term."""
    try:
        rows = reward_rates(run_dir, iterations)
    except (OSError, ValueError) as exc:
        print(f"error: {run_dir}: {exc}", file=sys.stderr)
        return 2
    terms = list(next(iter(rows.values())))
    print(
        f"{run_dir}: reward per second of episode by term, mean of the {REWARD_WINDOW} "
        "iterations to each\n"
    )
    print("| term | " + " | ".join(str(i) for i in iterations) + " |")
    print("|---" * (len(iterations) + 1) + "|")
    for term in terms:
        print(f"| {term} | " + " | ".join(f"{rows[i][term]:+.4f}" for i in iterations) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
