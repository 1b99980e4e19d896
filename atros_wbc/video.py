"""Offscreen MP4 videos of episodes: ``experiments/play.py --video`` and ``compare.py --video``.

An episode is replayed from its :class:`~atros_wbc.trajectory.TrajectoryLog` (base pose and
joint positions per physics step) on the scenario's MuJoCo model: one frame every ``1 / fps``
seconds of simulated time, from t = 0 to the log's last sample, seen by a camera that follows
the base at a fixed distance, azimuth and elevation (world frame). Frames are rendered with
:class:`mujoco.Renderer` and encoded as H.264 MP4 by ``imageio`` with the ``ffmpeg`` binary
that the ``imageio-ffmpeg`` package ships (no system ffmpeg).

Headless rendering needs an offscreen GL backend, chosen by ``MUJOCO_GL`` before MuJoCo is
first imported: ``egl`` (Mesa's software EGL works without a GPU) or ``osmesa`` (libOSMesa).
Both are system libraries that pip does not install: :data:`GL_PACKAGES` on Debian/Ubuntu,
``scripts/install_gl.sh`` installs them (README, "Video"). Every problem is raised as
:class:`VideoError` with a one-line message for the scripts to print.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from atros_wbc.robot.views import set_pose
from atros_wbc.trajectory import TrajectoryLog

DEFAULT_FPS = 30.0
"""Frames per second of simulated time [1/s]."""
DEFAULT_WIDTH, DEFAULT_HEIGHT = 640, 480
"""Frame size [px] (MuJoCo's default offscreen buffer)."""
CAMERA_DISTANCE = 2.5
"""Distance of the camera from the base [m]."""
CAMERA_AZIMUTH = 120.0
"""Camera azimuth about world z [deg] (90: looking along +y, the course's +x to the right)."""
CAMERA_ELEVATION = -15.0
"""Camera elevation [deg] (negative: looking down)."""
SUFFIX = ".mp4"
GL_PACKAGES = "libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri (EGL), libosmesa6 (OSMesa)"
"""The Debian/Ubuntu packages of the offscreen GL backends (``scripts/install_gl.sh``)."""
_TIME_TOLERANCE = 1e-9  # s: a frame time this close to a sample's time is that sample's


class VideoError(RuntimeError):
    """A video that cannot be written (file exists, no GL backend, no encoder); one line."""


def check_suffix(path: Path) -> None:
    """Refuse a video path whose name does not end in ``.mp4``."""
    if Path(path).suffix.lower() != SUFFIX:
        raise VideoError(f"--video {path}: the file name must end in {SUFFIX}")


def check_output(path: Path) -> None:
    """Refuse a video path that is not ``.mp4`` or that exists (nothing is overwritten)."""
    path = Path(path)
    check_suffix(path)
    if path.exists() or path.is_symlink():
        raise VideoError(f"{path} exists: choose another --video (nothing was changed)")


def check_encoder() -> None:
    """Raise :class:`VideoError` unless ``imageio`` and its packaged ``ffmpeg`` are usable."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as exc:
        raise VideoError(
            f"writing MP4 needs imageio and imageio-ffmpeg ({_one_line(exc)}): "
            "pip install imageio imageio-ffmpeg"
        ) from exc


def gl_backend() -> str:
    """The GL backend MuJoCo uses in this process (``MUJOCO_GL``; glfw when unset)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "glfw"


def open_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A :class:`mujoco.Renderer` of ``width`` x ``height`` px for ``model`` (its offscreen
    buffer enlarged if needed), or :class:`VideoError` naming the missing GL capability."""
    gl = model.vis.global_
    gl.offwidth, gl.offheight = max(gl.offwidth, width), max(gl.offheight, height)
    with warnings.catch_warnings(record=True) as caught:  # glfw warns before it fails
        warnings.simplefilter("always")
        try:
            return mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:  # no GL library, no context, no display for glfw
            causes = [_one_line(w.message) for w in caught[:1]]  # the first says why
            causes.append(f"{type(exc).__name__}: {_one_line(exc)}")
            hint = (
                f"install {GL_PACKAGES} (Debian/Ubuntu: sudo bash scripts/install_gl.sh) and "
                "set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
            )
            raise VideoError(
                f"offscreen rendering unavailable with MUJOCO_GL={gl_backend()} "
                f"({'; '.join(causes)}); {hint}"
            ) from exc


def probe_offscreen(width: int = 16, height: int = 16) -> None:
    """Render one frame of an empty world: :class:`VideoError` if this process cannot."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    renderer = open_renderer(model, width, height)
    try:
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        renderer.update_scene(data)
        renderer.render()
    except Exception as exc:
        raise VideoError(
            f"offscreen rendering failed with MUJOCO_GL={gl_backend()} "
            f"({type(exc).__name__}: {_one_line(exc)})"
        ) from exc
    finally:
        renderer.close()


def frame_indices(time: np.ndarray, fps: float) -> np.ndarray:
    """Indices into a log's ``time`` [s] (increasing) of the frames at ``k / fps`` s,
    ``k = 0 .. floor(time[-1] * fps)``: the first sample at or after each frame time (the first
    sample for t = 0, which a log starts one physics step after)."""
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return np.zeros(0, dtype=int)
    count = math.floor(time[-1] * fps + _TIME_TOLERANCE) + 1
    frame_times = np.arange(count) / fps
    index = np.searchsorted(time, frame_times - _TIME_TOLERANCE, side="left")
    return np.minimum(index, time.size - 1)


def frame_count(duration: float, fps: float) -> int:
    """Frames of an episode that lasted ``duration`` [s]: ``floor(duration * fps) + 1``."""
    return math.floor(duration * fps + _TIME_TOLERANCE) + 1


def record_log(
    model: mujoco.MjModel,
    log: TrajectoryLog,
    path: Path,
    fps: float = DEFAULT_FPS,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    renderer: mujoco.Renderer | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Replay ``log`` on ``model`` (the episode's world) into the MP4 ``path``; returns the
    number of frames. The video is encoded into a hidden ``.partial`` file next to ``path`` and
    renamed when complete, so a failed run leaves no half video; ``path`` must not exist.
    ``renderer``: one of ``width`` x ``height`` to reuse (opened and closed here if None);
    ``progress(done, total)`` after each frame."""
    import imageio.v2 as imageio

    path = Path(path)
    check_output(path)
    if width % 2 or height % 2:
        raise VideoError(f"video size {width} x {height} px: H.264 needs even numbers")
    own = renderer is None
    if renderer is None:
        renderer = open_renderer(model, width, height)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial{SUFFIX}")
    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.distance, camera.azimuth = CAMERA_DISTANCE, CAMERA_AZIMUTH
    camera.elevation = CAMERA_ELEVATION
    indices = frame_indices(log.time, fps)
    try:
        writer = imageio.get_writer(
            partial,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,  # even sizes pass unscaled
            ffmpeg_log_level="error",
        )
        try:
            for done, k in enumerate(indices, start=1):
                set_pose(data.qpos, log.base_pos[k], log.base_quat[k], log.q[k])
                mujoco.mj_forward(model, data)
                camera.lookat[:] = log.base_pos[k]
                renderer.update_scene(data, camera)
                writer.append_data(renderer.render())
                if progress is not None:
                    progress(done, len(indices))
        finally:
            writer.close()
    except BaseException as exc:
        partial.unlink(missing_ok=True)
        if isinstance(exc, OSError | RuntimeError) and not isinstance(exc, VideoError):
            raise VideoError(f"cannot write the video {path}: {_one_line(exc)}") from exc
        raise
    finally:
        if own:
            renderer.close()
    if path.exists():  # created by someone else meanwhile: keep theirs
        raise VideoError(f"{path} appeared while recording: the video is left in {partial}")
    partial.replace(path)
    return len(indices)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
