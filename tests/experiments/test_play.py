"""experiments/play.py and compare.py --video: MP4s recorded offscreen (or one line saying which
GL capability is missing), refusals that change nothing, a rendered stairs frame whose steps can
be told apart, and the viewer's command and sync hooks (with a stand-in viewer: these machines
have no display).

The tests that render need an offscreen GL backend (``MUJOCO_GL=egl`` or ``osmesa``: system
libraries, ``scripts/install_gl.sh``). Without one they skip, saying so; under CI (``CI=true``)
they fail instead, so a CI machine cannot pass without recording a video."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import mujoco.viewer
import numpy as np
import pytest

from atros_wbc.robot.constants import BASE_BODY_NAME
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.video import DEFAULT_FPS, DEFAULT_HEIGHT, DEFAULT_WIDTH, frame_count, frame_indices

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))

import compare  # noqa: E402
import play  # noqa: E402

GL_BACKENDS = ("egl", "osmesa")
GL_MISSING = "offscreen rendering unavailable with MUJOCO_GL="
SMALL = ["--fps", "10", "--width", "160", "--height", "120"]  # 160 x 120 px, 10 frames/s
DURATION = 0.5  # s of simulated time per recorded episode


def in_ci() -> bool:
    """Whether this run is a CI run: ``CI`` set to true, 1 or yes (CI services set CI=true)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def no_gl(reason: str) -> None:
    """Skip for want of offscreen GL with ``reason`` (and where to get it), or fail under CI."""
    message = reason
    if "scripts/install_gl.sh" not in message:
        message += "; install the GL libraries with scripts/install_gl.sh (README, Video)"
    if in_ci():
        pytest.fail(f"CI=true: the video tests must run, but {message}", pytrace=False)
    pytest.skip(message)


def run_script(script: str, args: list[str], cwd: Path, gl: str) -> subprocess.CompletedProcess:
    """``experiments/<script>`` in a fresh interpreter (MuJoCo reads MUJOCO_GL at import)."""
    env = {**os.environ, "MUJOCO_GL": gl}
    return subprocess.run(
        [sys.executable, str(ROOT / "experiments" / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("error")]


def assert_one_line_exit_2(proc: subprocess.CompletedProcess, message: str) -> str:
    errors = error_lines(proc.stderr)
    assert proc.returncode == 2, proc.stderr
    assert len(errors) == 1 and message in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    return errors[0]


def read_video(path: Path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    with imageio.get_reader(path, format="FFMPEG") as reader:
        return [np.asarray(frame) for frame in reader]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[str, Path, subprocess.CompletedProcess]:
    """``play.py --video`` under each offscreen backend in turn until one works: (backend,
    video, process). A backend that fails must say so in one line, exit 2 and leave no file;
    the tests that need a video skip only when no backend works, saying so (fail under CI)."""
    tmp = tmp_path_factory.mktemp("play")
    failures = []
    for gl in GL_BACKENDS:
        video = tmp / f"{gl}.mp4"
        args = ["--controller", "hybrid", "--terrain", "flat", "--duration", str(DURATION)]
        proc = run_script("play.py", [*args, *SMALL, "--video", str(video)], tmp, gl)
        if proc.returncode == 0:
            return gl, video, proc
        failures.append(assert_one_line_exit_2(proc, f"{GL_MISSING}{gl}"))
        assert sorted(p.name for p in tmp.iterdir()) == []  # no video, no partial file
    no_gl(
        "no offscreen GL backend (MUJOCO_GL=egl or osmesa) works on this machine; play.py "
        f"reported it in one line with exit 2: {failures[0]}"
    )


def test_play_records_an_mp4_with_the_expected_frames(recorded):
    gl, video, proc = recorded
    expected = frame_count(DURATION, 10.0)  # one frame every 0.1 s from t = 0 to 0.5 s
    assert expected == 6
    assert video.is_file() and video.stat().st_size > 0
    frames = read_video(video)
    assert len(frames) == expected, gl
    assert all(f.shape == (120, 160, 3) for f in frames)
    assert all(10.0 < f.mean() < 245.0 for f in frames)  # a scene, not a blank buffer
    assert f"wrote {video}: {expected} frames, 160 x 120 px, 10 fps" in proc.stdout
    assert sorted(p.name for p in video.parent.iterdir() if p.name.startswith(".")) == []
    assert "\r" not in proc.stderr  # stderr is a pipe: no progress bar's carriage returns


def test_no_gl_skips_for_developers_and_fails_under_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match=r"scripts/install_gl\.sh"):
        no_gl("no backend")
    for value in ("true", "TRUE", "1"):
        monkeypatch.setenv("CI", value)
        with pytest.raises(pytest.fail.Exception, match="CI=true: the video tests must run"):
            no_gl("no backend")
    monkeypatch.setenv("CI", "false")
    with pytest.raises(pytest.skip.Exception):
        no_gl("no backend")


STAIRS_FRAME = """
import sys

import mujoco
import numpy as np

from atros_wbc.evaluation import ScenarioWorld
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.video import open_renderer

width, height = 640, 480
world = ScenarioWorld(make_scenario("stairs", seed=0))
model, data = world.model, mujoco.MjData(world.model)
data.qpos[:] = world.initial_qpos(np.random.default_rng(0))
data.qpos[:2] = (-2.5, 3.5)  # the robot out of the picture
mujoco.mj_forward(model, data)
camera = mujoco.MjvCamera()
camera.type = mujoco.mjtCamera.mjCAMERA_FREE
camera.lookat[:] = (2.6, 0.0, 0.35)
camera.distance, camera.azimuth, camera.elevation = 3.0, 0.0, -20.0  # facing the risers
renderer = open_renderer(model, width, height)
renderer.update_scene(data, camera)
image = renderer.render().copy()
eye = mujoco.mjv_averageCamera(renderer.scene.camera[0], renderer.scene.camera[1])
renderer.close()
pos, forward, up = np.array(eye.pos), np.array(eye.forward), np.array(eye.up)
right = np.cross(forward, up)
half_height = 0.5 * (eye.frustum_top - eye.frustum_bottom)  # at the near plane
half_width = half_height * width / height


def pixel(point):
    d = np.asarray(point) - pos  # world [m] -> the near plane, as MuJoCo's mono camera
    scale = eye.frustum_near / (d @ forward)
    x, y = scale * (d @ right), scale * (d @ up)
    u = (x - eye.frustum_center + half_width) / (2 * half_width)
    v = (eye.frustum_top - y) / (2 * half_height)
    return round(v * height), round(u * width)


boxes = world.scenario.terrain.boxes
order = np.argsort(boxes.top)
front, top = boxes.lo[order, 0], boxes.top[order]  # riser x [m] and tread height [m] per step
treads, risers, below = [], [], 0.0
for k in range(len(order)):
    end = front[k + 1] if k + 1 < len(order) else front[k] + 0.3
    treads.append(pixel(((front[k] + end) / 2, 0.0, top[k])))
    risers.append(pixel((front[k] - 1e-3, 0.0, (below + top[k]) / 2)))
    below = top[k]
np.savez(sys.argv[1], image=image, treads=treads, risers=risers, lookat=pixel(camera.lookat))
"""


def test_a_stairs_frame_shows_every_tread_and_riser_apart(recorded, tmp_path):
    """The stairs scenario from the front: each tread's colour differs from the risers above and
    below it and from the next tread's (the steps alternate two materials), so the steps can be
    counted; measured on pixels at the projected centres of every tread and riser."""
    gl, _, _ = recorded
    out = tmp_path / "frame.npz"
    env = {**os.environ, "MUJOCO_GL": gl}
    proc = subprocess.run(
        [sys.executable, "-c", STAIRS_FRAME, str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    frame = np.load(out)
    image = frame["image"].astype(float)
    assert tuple(frame["lookat"]) == (240, 320)  # the projection: the look-at point is centred

    def colour(row_col) -> np.ndarray:  # mean RGB of 5 x 5 px there
        r, c = row_col
        return image[r - 2 : r + 3, c - 2 : c + 3].reshape(-1, 3).mean(axis=0)

    treads = [colour(p) for p in frame["treads"]]
    risers = [colour(p) for p in frame["risers"]]
    assert len(treads) == 5  # the scenario's flight

    def apart(a: np.ndarray, b: np.ndarray) -> float:  # RGB distance [0, 255]
        return float(np.linalg.norm(a - b))

    for k, tread in enumerate(treads):
        assert apart(tread, risers[k]) > 60.0, k  # the riser below it
        if k + 1 < len(treads):
            assert apart(tread, risers[k + 1]) > 60.0, k  # the riser above it
            assert apart(tread, treads[k + 1]) > 60.0, k  # the next tread
    rows = [int(p[0]) for pair in zip(frame["risers"], frame["treads"], strict=True) for p in pair]
    assert rows == sorted(rows, reverse=True)  # bottom to top: riser, tread, riser, tread, ...


def test_missing_gl_is_one_line_and_exit_2(tmp_path):
    """glfw without a display cannot render offscreen: the script names it, exits 2, no file."""
    if not sys.platform.startswith("linux"):
        pytest.skip("a display-less glfw is a Linux case")
    env_display = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    try:
        video = tmp_path / "x.mp4"
        args = ["--duration", "0.1", *SMALL, "--video", str(video)]
        proc = run_script("play.py", args, tmp_path, "glfw")
    finally:
        os.environ.update(env_display)
    line = assert_one_line_exit_2(proc, f"{GL_MISSING}glfw")
    assert "MUJOCO_GL=egl" in line  # says what to use instead
    assert list(tmp_path.iterdir()) == []


def run_main(module, args: list[str]) -> int:
    try:
        return module.main(args)
    except SystemExit as exc:  # argparse's exit, through cli.ArgumentParser
        return int(exc.code)


def test_an_existing_video_file_is_refused_without_change(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    video = tmp_path / "x.mp4"
    video.write_bytes(b"not written by play.py")
    stamp = video.stat().st_mtime_ns
    assert run_main(play, ["--duration", "0.1", "--video", str(video)]) == 2
    errors = error_lines(capsys.readouterr().err)
    assert len(errors) == 1 and f"{video} exists" in errors[0]
    assert video.read_bytes() == b"not written by play.py"
    assert video.stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == ["x.mp4"]


def test_compare_refuses_an_existing_video_before_any_episode(tmp_path, capsys):
    ours = tmp_path / "c_hybrid_safety.mp4"
    ours.write_bytes(b"keep")
    out = tmp_path / "out"
    args = ["--controllers", "hybrid,hybrid+safety", "--episodes", "1", "--duration", "0.1"]
    assert run_main(compare, [*args, "--out", str(out), "--video", str(tmp_path / "c.mp4")]) == 2
    errors = error_lines(capsys.readouterr().err)
    assert len(errors) == 1 and f"{ours} exists" in errors[0]
    assert ours.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c_hybrid_safety.mp4"]


BAD_INPUTS = [
    (["--video", "x.avi"], "the file name must end in .mp4"),
    (["--video", "x.mp4", "--width", "161"], "H.264 needs even sizes"),
    (["--video", "x.mp4", "--fps", "0"], "argument --fps: 0 must be > 0"),
    (["--video", "x.mp4", "--fps", "nan"], "argument --fps: 'nan' is not a finite number"),
    (["--video", "x.mp4", "--height", "0"], "argument --height: 0 must be at least 1"),
    (["--video", "x.mp4", "--controller", "nope"], "unknown controller 'nope'"),
    (["--video", "x.mp4", "--terrain", "moon"], "unknown terrain 'moon'"),
    (["--video", "x.mp4", "--terrain", "flat", "--riser", "0.1"], "--riser applies to"),
    (["--video", "x.mp4", "--policy", "missing"], "policy file not found"),
    (["--policy", "p", "--controller", "hybrid"], "not allowed with argument"),
    ([], "the viewer needs a display"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUTS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run_main(play, args) == 2
    err = capsys.readouterr().err
    errors = error_lines(err)
    assert len(errors) == 1 and message in errors[0], err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_compare_video_records_each_controllers_first_episode(recorded, tmp_path):
    gl, _, _ = recorded
    args = ["--terrain", "flat", "--controllers", "hybrid,hybrid+safety", "--episodes", "1"]
    args += ["--duration", "0.25", "--out", str(tmp_path / "out"), "--video", "v.mp4"]
    proc = run_script("compare.py", args, tmp_path, gl)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr  # stderr is a pipe: no progress bars
    expected = frame_count(0.25, DEFAULT_FPS)  # 8: at 0, 1/30, ..., 7/30 s
    for name in ("v_hybrid.mp4", "v_hybrid_safety.mp4"):
        frames = read_video(tmp_path / name)
        assert len(frames) == expected, name
        assert frames[0].shape == (DEFAULT_HEIGHT, DEFAULT_WIDTH, 3)
        assert f"wrote {name} ({expected} frames)" in proc.stdout
    assert (tmp_path / "out" / "summary.csv").is_file()


def test_frame_times_are_every_1_over_fps_from_zero():
    time = np.arange(1, 101) * 0.005  # a log of 0.5 s at 5 ms steps (first sample at 5 ms)
    index = frame_indices(time, 10.0)
    assert index.tolist() == [0, 19, 39, 59, 79, 99]  # t = 0 (first sample), 0.1, ..., 0.5 s
    assert frame_indices(np.zeros(0), 30.0).size == 0


def test_course_keys_follow_the_course_until_a_key_takes_over():
    scenario = make_scenario("flat")
    keys = play.CourseKeys(scenario, read_stdin=False)
    course = scenario.command(np.array([3.0]), np.array([0.1]))[0]
    assert np.allclose(keys(3.0, 0.1), course)
    keys.press("x")  # not a command key: still the course
    assert np.allclose(keys(3.0, 0.1), course)
    keys.press("w")
    held = np.clip(np.round(course / [0.1, 0.1, 0.2]) * [0.1, 0.1, 0.2], -keys.limits, keys.limits)
    assert np.allclose(keys(4.0, 0.5), held + np.array([0.1, 0.0, 0.0]))
    keys.press("q")
    assert np.allclose(keys(4.0, 0.5), held + np.array([0.1, 0.0, 0.2]))
    keys.press(" ")
    assert np.allclose(keys(4.0, 0.5), 0.0)
    keys.restart()
    assert np.allclose(keys(3.0, 0.1), course)


class FakeViewer:
    """A stand-in for mujoco.viewer's Handle: closes itself after ``syncs`` syncs and pushes the
    base up (a mouse perturbation) at every sync."""

    def __init__(self, data: mujoco.MjData, syncs: int) -> None:
        self.data, self.left, self.times = data, syncs, []
        self.cam = mujoco.MjvCamera()
        self.closed = False
        self.base = data.model.body(BASE_BODY_NAME).id

    def is_running(self) -> bool:
        return self.left > 0 and not self.closed

    def lock(self):
        return contextlib.nullcontext()

    def sync(self) -> None:
        self.times.append(float(self.data.time))
        self.data.xfrc_applied[:] = 0.0
        self.data.xfrc_applied[self.base, 2] = 5.0  # N up on the base
        self.left -= 1

    def close(self) -> None:
        self.closed = True


def test_viewer_sync_mirrors_the_episode_and_applies_perturbations():
    from atros_wbc.evaluation import ScenarioWorld

    world = ScenarioWorld(make_scenario("flat"))
    mirror, data = mujoco.MjData(world.model), mujoco.MjData(world.model)
    viewer = FakeViewer(mirror, syncs=10)
    sync = play.ViewerSync(viewer, world.model, mirror, realtime=False)
    assert sync.every == 3  # 60 Hz at 5 ms steps
    for step in range(1, 7):
        data.time = step * world.model.opt.timestep
        assert sync(data) is False
    assert viewer.times == pytest.approx([0.015, 0.03])
    assert data.xfrc_applied[viewer.base, 2] == 5.0


def test_viewer_runs_episodes_until_the_window_closes(monkeypatch, capsys):
    monkeypatch.setattr(play, "display_problem", lambda: None)
    viewers = []

    def launch_passive(model, data, **kwargs):
        viewers.append(FakeViewer(data, syncs=30))  # 30 syncs at 60 Hz: 0.5 s
        return viewers[-1]

    monkeypatch.setattr(mujoco.viewer, "launch_passive", launch_passive)
    assert run_main(play, ["--controller", "hybrid", "--duration", "0.2"]) == 0
    (viewer,) = viewers
    assert viewer.closed and viewer.cam.type == mujoco.mjtCamera.mjCAMERA_TRACKING
    out = capsys.readouterr().out
    assert "no terminal on stdin" in out
    assert "hybrid on flat (seed 0)" in out and "hybrid on flat (seed 1)" in out
    assert np.any(np.diff(viewer.times) < 0.0)  # each new episode restarts the mirrored time
