"""Watch one controller on a scenario: MuJoCo's viewer with keyboard commands, or an MP4 video.

    python experiments/play.py [--policy DIR | --controller NAME] [--terrain flat|grass|stairs|
        stairs_backward|stairs_down|slope|turn] [--seed 0] [--duration S] [--speed V]
        [--policies assets/policies] [--riser M] [--tread M] [--steps N]
        [--video out.mp4 [--fps 30] [--width 640] [--height 480]]

The controller is an exported policy folder (``--policy``: policy.onnx + policy.json) or one of
the comparison's controllers by name (``--controller``, default hybrid; evaluation.CONTROLLERS).
Episodes run as in compare.py (evaluation.run_episode: torque mode, motor law at the physics
rate) and end at the goal, at a fall or at the time limit (--duration, default the scenario's).

Without --video, MuJoCo's passive viewer (needs a display), paced to the wall clock. The robot
follows the scenario's command until a key is pressed in the terminal; from then on the keys
set the command (deploy.commands.KeyboardCommands: w/s vx +-0.1 m/s, a/d vy +-0.1 m/s, q/e yaw
rate +-0.2 rad/s, space stop; within the policy's training ranges), starting from the command
held at that moment. The keys are read from the terminal, not from the viewer window, whose own
shortcuts use these letters. Each episode is followed by the next (seed + 1) until the window
is closed or Ctrl-C; double-click a body, then drag with Ctrl held to push it (MuJoCo's
perturbation, applied to the running episode).

With --video, one episode is recorded offscreen into a new MP4 (an existing file is refused):
a frame every 1/fps s of simulated time, a camera following the base (atros_wbc.video).
Rendering uses MUJOCO_GL=egl unless MUJOCO_GL is set (osmesa works too where libOSMesa is
installed); without a working backend the script says what is missing and exits 2.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import warnings
from pathlib import Path

if any(arg == "--video" or arg.startswith("--video=") for arg in sys.argv[1:]):
    os.environ.setdefault("MUJOCO_GL", "egl")  # picked when MuJoCo is first imported

try:
    import mujoco
except RuntimeError as exc:  # an invalid MUJOCO_GL value
    print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
    raise SystemExit(2) from None
import numpy as np

from atros_wbc.cli import ArgumentParser, nonnegative_int, positive_float, positive_int
from atros_wbc.control import Controller
from atros_wbc.deploy.commands import KeyboardCommands
from atros_wbc.evaluation import (
    CONTROLLERS,
    POLICIES_DIR,
    EpisodeResult,
    EvaluationError,
    ScenarioWorld,
    make_controller,
    run_episode,
)
from atros_wbc.robot.constants import BASE_BODY_NAME
from atros_wbc.sim.scenarios import (
    SCENARIO_NAMES,
    Scenario,
    add_stair_arguments,
    make_scenario,
    stair_geometry_from,
)
from atros_wbc.video import (
    DEFAULT_FPS,
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
    VideoError,
    check_encoder,
    check_output,
    open_renderer,
    record_log,
)

DEFAULT_CONTROLLER = "hybrid"
VIEWER_SYNC_HZ = 60.0
"""Viewer refresh rate [Hz of simulated time]."""
VIEWER_DISTANCE = 2.5
"""Initial distance of the viewer's tracking camera from the base [m]."""
VIEWER_CLOSE_TIMEOUT = 5.0
"""Longest wait for the viewer's threads to end after the window is closed [s]."""


class CourseKeys(KeyboardCommands):
    """The scenario's command (with its heading hold) until the first command key, then the
    keys' (:class:`KeyboardCommands`), starting from the command held at that moment rounded to
    the key steps and clipped to the key limits. ``read_stdin``: read keys from the terminal
    (else only :meth:`press` changes them); ``echo``: print the command after each key."""

    def __init__(self, scenario: Scenario, read_stdin: bool, echo: bool = False) -> None:
        self.scenario = scenario
        self.echo = echo
        self.taken_over = False
        self.held = np.zeros(3)  # the last course command (vx [m/s], vy [m/s], yaw rate [rad/s])
        super().__init__(read_stdin=read_stdin)

    def restart(self) -> None:
        """Back to the course command (a new episode)."""
        with self._lock:
            self.taken_over = False
            self.command[:] = 0.0
            self.held[:] = 0.0

    def press(self, key: str) -> None:
        if key != " " and key not in self.STEPS:
            return
        with self._lock:
            if not self.taken_over:
                steps = np.zeros(3)
                for axis, step in self.STEPS.values():
                    steps[axis] = abs(step)
                start = np.round(np.round(self.held / steps) * steps, 3)
                self.command[:] = np.clip(start, -self.limits, self.limits)
                self.taken_over = True
        super().press(key)
        if self.echo:
            vx, vy, yaw_rate = self(0.0)
            print(f"command: vx {vx:+.1f} m/s, vy {vy:+.1f} m/s, yaw rate {yaw_rate:+.1f} rad/s")

    def __call__(self, t: float, yaw: float | None = None) -> np.ndarray:
        """The command at time ``t`` [s] for the base's world ``yaw`` [rad] (course only)."""
        with self._lock:
            if self.taken_over:
                return self.command.copy()
        course = self.scenario.command(np.array([t]), None if yaw is None else np.array([yaw]))
        self.held = course[0].copy()
        return course[0]


class ViewerSync:
    """``run_episode``'s ``on_step`` hook for a passive viewer launched on ``mirror``: every
    ``1 / VIEWER_SYNC_HZ`` s of simulated time the episode's data is copied into ``mirror``, the
    viewer synced, its mouse perturbation (``xfrc_applied``) applied back, and (``realtime``)
    the loop paced to the wall clock. Returns True (end the episode) once the window is closed.
    """

    def __init__(
        self, viewer, model: mujoco.MjModel, mirror: mujoco.MjData, realtime: bool = True
    ) -> None:
        self.viewer, self.model, self.mirror, self.realtime = viewer, model, mirror, realtime
        self.every = max(1, round(1.0 / (VIEWER_SYNC_HZ * model.opt.timestep)))
        self.data: mujoco.MjData | None = None
        self.steps = 0
        self.wall_start = 0.0  # wall clock [s] at simulated t = 0 of the current episode

    def __call__(self, data: mujoco.MjData) -> bool:
        if data is not self.data:  # a new episode
            self.data, self.steps = data, 0
            self.wall_start = time.perf_counter() - data.time
        self.steps += 1
        if self.steps % self.every:
            return False
        if not self.viewer.is_running():
            return True
        with self.viewer.lock():
            mujoco.mj_copyData(self.mirror, self.model, data)
        self.viewer.sync()
        data.xfrc_applied[:] = self.mirror.xfrc_applied
        if self.realtime:
            ahead = self.wall_start + data.time - time.perf_counter()
            if ahead > 0.0:
                time.sleep(ahead)
        return not self.viewer.is_running()


def load_controller(args) -> tuple[str, Controller]:
    """(name, controller) from ``--policy`` or ``--controller``; :class:`EvaluationError` if
    it cannot be loaded."""
    if args.policy is None:
        name = args.controller or DEFAULT_CONTROLLER
        return name, make_controller(name, args.policies)
    from atros_wbc.policy.runtime import PolicyLoadError, PolicyRuntime

    try:
        return Path(args.policy).resolve().name, PolicyRuntime(args.policy)
    except (PolicyLoadError, OSError, ValueError) as exc:
        raise EvaluationError(str(exc)) from exc


def outcome(result: EpisodeResult) -> str:
    """One line: how the episode ended, and when [s]."""
    if result.success:
        how = "reached the goal"
    elif result.fell:
        how = "fell"
    else:
        how = "stopped (time limit or window closed)"
    where = f"{result.controller} on {result.scenario} (seed {result.seed})"
    return f"{where}: {how} at t = {result.duration_s:.2f} s"


def display_problem() -> str | None:
    """Why the viewer's window cannot open (no X11 or Wayland display, GLFW cannot start), or
    None. Checked before the viewer starts, whose thread would otherwise fail silently."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "DISPLAY is not set"
    import glfw

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if not glfw.init():
            reason = " ".join(str(caught[0].message).split()) if caught else "no reason given"
            return f"GLFW cannot start: {reason}"
    glfw.terminate()  # the viewer starts it again in its own thread
    return None


def record(args, name: str, controller: Controller, world: ScenarioWorld) -> int:
    """The --video mode: one episode, recorded."""
    from tqdm import tqdm

    renderer = open_renderer(world.model, args.width, args.height)  # fails before the episode
    try:
        result = run_episode(name, controller, world, args.seed, args.duration)
        # disable=None: no bar when stderr is not a terminal (no \r updates in a log or pipe)
        bar = tqdm(desc=f"video {args.video.name}", unit="frame", leave=False, disable=None)

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        try:
            frames = record_log(
                world.model,
                result.log,
                args.video,
                args.fps,
                args.width,
                args.height,
                renderer=renderer,
                progress=progress,
            )
        finally:
            bar.close()
    finally:
        renderer.close()
    print(outcome(result))
    print(f"wrote {args.video}: {frames} frames, {args.width} x {args.height} px, {args.fps:g} fps")
    return 0


def view(args, name: str, controller: Controller, world: ScenarioWorld) -> int:
    """The viewer mode: episodes until the window is closed."""
    import mujoco.viewer

    terminal = sys.stdin.isatty()
    keys = CourseKeys(world.scenario, read_stdin=terminal, echo=terminal)
    ranges = getattr(getattr(controller, "policy", controller), "command_ranges", None)
    if ranges is not None:
        keys.limit_to(ranges)
    saved = _terminal_settings() if terminal else None
    mirror = mujoco.MjData(world.model)
    before = set(threading.enumerate())
    viewer = mujoco.viewer.launch_passive(world.model, mirror)
    viewer_threads = [t for t in threading.enumerate() if t not in before]
    with viewer.lock():
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = world.model.body(BASE_BODY_NAME).id
        viewer.cam.distance = VIEWER_DISTANCE
    if terminal:
        print("keys (in this terminal): w/s vx, a/d vy, q/e yaw rate, space stop; close the window")
    else:
        print("no terminal on stdin: the course command only; close the window to end")
    sync = ViewerSync(viewer, world.model, mirror)
    episode = 0
    try:
        while viewer.is_running():
            keys.restart()
            result = run_episode(
                name,
                controller,
                world,
                args.seed + episode,
                args.duration,
                command_source=keys,
                on_step=sync,
            )
            if viewer.is_running():
                print(outcome(result))
            episode += 1
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
        for thread in viewer_threads:  # a window torn down during interpreter exit crashes
            thread.join(timeout=VIEWER_CLOSE_TIMEOUT)
        if saved is not None:
            _restore_terminal(saved)
    return 0


def _terminal_settings():
    import termios

    try:
        return termios.tcgetattr(sys.stdin.fileno())
    except termios.error:
        return None


def _restore_terminal(saved) -> None:
    import termios

    try:
        termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, saved)
    except termios.error:
        pass


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--policy", type=Path, default=None, help="exported policy folder")
    which.add_argument(
        "--controller", default=None, help=f"{', '.join(CONTROLLERS)} (default hybrid)"
    )
    parser.add_argument("--policies", type=Path, default=POLICIES_DIR, help="for --controller")
    parser.add_argument("--terrain", default="flat", help=f"{', '.join(SCENARIO_NAMES)}")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument(
        "--duration", type=positive_float, default=None, help="s per episode, default: scenario's"
    )
    parser.add_argument(
        "--speed", type=positive_float, default=None, help="m/s, default: the scenario's"
    )
    parser.add_argument("--video", type=Path, default=None, help="record an MP4 instead")
    parser.add_argument("--fps", type=positive_float, default=DEFAULT_FPS, help="video frames/s")
    parser.add_argument("--width", type=positive_int, default=DEFAULT_WIDTH, help="video px")
    parser.add_argument("--height", type=positive_int, default=DEFAULT_HEIGHT, help="video px")
    add_stair_arguments(parser)
    args = parser.parse_args(argv)
    if args.width % 2 or args.height % 2:
        parser.error(f"--width {args.width} --height {args.height}: H.264 needs even sizes")
    try:
        stairs = stair_geometry_from(args, args.terrain)
        if args.terrain not in SCENARIO_NAMES:
            raise EvaluationError(
                f"unknown terrain {args.terrain!r}; valid: {', '.join(SCENARIO_NAMES)}"
            )
        if args.video is not None:
            check_output(args.video)
            check_encoder()
        elif (problem := display_problem()) is not None:
            raise EvaluationError(
                f"the viewer needs a display ({problem}): record offscreen with --video FILE.mp4"
            )
        name, controller = load_controller(args)
        scenario = make_scenario(args.terrain, seed=args.seed, speed=args.speed, stairs=stairs)
        world = ScenarioWorld(scenario)
        if args.video is not None:
            return record(args, name, controller, world)
        return view(args, name, controller, world)
    except (EvaluationError, VideoError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
