"""The ground under each wheel, from a height map: contact normals and the slope the base follows.

The whole-body QP writes every wheel's rolling rows, its friction pyramid and its normal force
in the wheel's contact frame ``E = [t l n]`` (:mod:`~atros_wbc.baseline.dynamics`); ``n`` is
the ground normal under the wheel. On flat ground it is +z; on a ramp it is the ramp's normal,
and a +z normal there makes the rolling rows ask the contact point to stay at its height while
the wheel climbs (the QP fights the slope, the robot falls: 10 of 10 on the 20 deg ``slope``
course before this module).

:func:`ground_normals` takes the map's **local plane** at each contact point: a least-squares
plane through a square patch of map samples about it (``patch``, ``samples``). Samples that are
not on the wheel's ground are left out: those steeper from the patch's centre than
``max_grade_deg`` (plus ``edge_tolerance``) cross an edge (a box riser, a curb), and, fitted
again, those farther than ``fit_tolerance`` from the first plane; beside a riser the normal is
the tread's. The normals are tilted at most ``max_tilt_deg`` from +z. :class:`GroundEstimate`
low-pass filters them per wheel (``filter_time``) and gives the ground heights under the
wheels, from which the drive mode's base pitch reference follows the slope along the heading
(:func:`slope_pitch`).

Heights are world z [m] from a height query ``height(x, y) -> z`` (world frame); normals are
unit vectors in the world frame, one row per wheel in model order (FR, FL, RR, RL).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from atros_wbc.baseline.stairs import HeightQuery, pair_means
from atros_wbc.robot.constants import NUM_LEGS


@dataclass(frozen=True)
class GroundConfig:
    """How the local plane under a wheel is read from the map (SI units, degrees)."""

    patch: float = 0.08  # m: half side of the square patch fitted about each contact point
    samples: int = 5  # samples per side of the patch (spacing 2 patch / (samples - 1))
    max_grade_deg: float = 40.0  # a sample steeper than this from the centre is off the plane
    edge_tolerance: float = 0.02  # m added to that (a noisy map's centre sample included)
    fit_tolerance: float = 0.02  # m: the second fit keeps the samples this close to the first
    max_tilt_deg: float = 35.0  # largest normal tilt from +z
    filter_time: float = 0.03  # s, first-order low-pass of each wheel's normal
    pitch_gain: float = 1.0  # drive mode: base pitch reference per radian of slope (heading)
    pitch_deadband_deg: float = 3.0  # slopes below this leave the base level (grass, bumps)
    pitch_filter: float = 0.15  # s, low-pass of the drive mode's pitch reference
    refit_distance: float = 0.01  # m a contact moves before its plane is fitted again

    def __post_init__(self) -> None:
        for name in ("patch", "max_grade_deg", "max_tilt_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GroundConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "edge_tolerance",
            "filter_time",
            "pitch_filter",
            "pitch_deadband_deg",
            "refit_distance",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"GroundConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.samples < 3 or self.samples % 2 == 0:
            raise ValueError(f"GroundConfig.samples must be odd and >= 3, got {self.samples}")


@functools.lru_cache(maxsize=8)
def _patch(half: float, samples: int) -> tuple[np.ndarray, ...]:
    """The patch (read-only): sample offsets ``(k, 2)`` [m] (row-major, the centre in the
    middle), their distances from the centre [m], the indices of the inner 3 x 3, the plane's
    design matrix ``(k, 3)`` (rows ``(1, dx, dy)``) and its least-squares solution ``(k, 3)``
    for a patch with every sample (``z @ fit``)."""
    u = np.linspace(-half, half, samples)
    gx, gy = np.meshgrid(u, u)
    offsets = np.stack([gx.ravel(), gy.ravel()], axis=1)
    mid = samples // 2
    inner = np.array([(mid + i) * samples + mid + j for i in (-1, 0, 1) for j in (-1, 0, 1)])
    design = np.stack([np.ones(len(offsets)), offsets[:, 0], offsets[:, 1]], axis=1)
    fit = np.linalg.pinv(design).T  # (k, 3): the plane of a full patch is z @ fit
    out = (offsets, np.hypot(offsets[:, 0], offsets[:, 1]), inner, design, fit)
    for a in out:
        a.flags.writeable = False
    return out


_RIDGE = np.diag([0.0, 1e-10, 1e-10])
"""Ridge on the slopes [m^2]: negligible beside a patch (sum of w dx^2 ~ 0.1 m^2); a patch left
with one line of samples gets slope 0 across it."""


def ground_normals(
    height: HeightQuery, xy: np.ndarray, cfg: GroundConfig = GroundConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """The map's local plane at points ``xy (n, 2)`` (world [m]): unit normals ``(n, 3)``
    (world frame) and the plane's heights ``(n,)`` [m] at the points.

    A least-squares plane ``z = a + b dx + c dy`` through the samples of a square patch (half
    side ``patch``, ``samples`` per side) about each point, leaving out the samples that are
    not on the point's ground: first those farther in height from the median of the inner
    3 x 3 than ``edge_tolerance`` plus ``max_grade_deg`` over their distance (across a riser,
    off a curb) or not finite, then, fitted again, those farther than ``fit_tolerance`` from
    that first plane (what a slope let through beside an edge). The slope is then clipped to
    ``max_tilt_deg``. A patch of one height, or of level pieces (its samples on the point's
    ground all at the point's height: a tread beside a riser), is level at once (+z, no fit).
    One height query of ``samples^2 n`` points."""
    offsets, dist, inner, design, fit = _patch(float(cfg.patch), int(cfg.samples))
    xy = np.asarray(xy, dtype=float)
    z = np.asarray(height(xy[:, 0:1] + offsets[:, 0], xy[:, 1:2] + offsets[:, 1]), dtype=float)
    n = len(xy)
    normals = np.zeros((n, 3))
    normals[:, 2] = 1.0
    uneven = np.any(z != z[:, :1], axis=1)  # (NaN != NaN: a patch with a hole is uneven)
    if not uneven.any():
        return normals, z[:, 0].copy()
    rows = np.flatnonzero(uneven)
    zu = z[rows]
    if np.isnan(zu).any():
        centre = np.nanmedian(zu[:, inner], axis=1)
    else:
        centre = np.sort(zu[:, inner], axis=1)[:, len(inner) // 2]
    zc = zu - centre[:, None]
    finite = np.isfinite(zc)
    zc[~finite] = 0.0
    limit = dist * math.tan(math.radians(cfg.max_grade_deg)) + cfg.edge_tolerance
    first = finite & (np.abs(zc) <= limit)
    stepped = np.any(first & (zc != 0.0), axis=1)  # else level pieces: a tread beside a riser
    heights = z[:, 0].copy()  # a level patch: its height
    if not stepped.all():
        heights[rows[~stepped]] = centre[~stepped]
        rows, zc, first, finite, centre = (
            a[stepped] for a in (rows, zc, first, finite, centre)
        )  # fmt: skip
        if not rows.size:
            return normals, heights
    full = bool(first.all())  # a ramp, grass: every sample on the ground (one product)
    coef = zc @ fit if full else _plane_fit(first, zc, design)
    residual = zc - coef @ design.T
    keep = finite & (np.abs(residual) <= cfg.fit_tolerance)
    keep[:, len(design) // 2] = True  # the point itself is on its ground
    if not (full and keep.all()):
        coef = _plane_fit(keep, zc, design)
    a, b, c = coef.T
    grade = np.sqrt(b * b + c * c)
    cap = math.tan(math.radians(cfg.max_tilt_deg))
    scale = np.where(grade > cap, cap / np.maximum(grade, 1e-12), 1.0)
    b, c = b * scale, c * scale
    inv = 1.0 / np.sqrt(1.0 + b * b + c * c)
    normals[rows, 0], normals[rows, 1], normals[rows, 2] = -b * inv, -c * inv, inv
    heights[rows] = centre + a
    return normals, heights


def _plane_fit(w: np.ndarray, z: np.ndarray, design: np.ndarray) -> np.ndarray:
    """Weighted least-squares planes of ``m`` patches: weights (bool) and heights ``(m, k)``,
    the design matrix ``(k, 3)``; the coefficients ``(m, 3)`` of ``(1, dx, dy)``."""
    wx = w[:, :, None] * design  # (m, k, 3)
    normal = np.matmul(wx.transpose(0, 2, 1), design) + _RIDGE
    normal[:, 0, 0] = np.maximum(normal[:, 0, 0], 1.0)
    rhs = np.matmul(wx.transpose(0, 2, 1), z[:, :, None])
    return np.linalg.solve(normal, rhs)[:, :, 0]


def slope_pitch(
    ground: np.ndarray, contacts_xy: np.ndarray, heading_xy: np.ndarray, cfg: GroundConfig
) -> float:
    """Base pitch reference [rad] (+: nose down, about the heading frame's y axis) that follows
    the ground under the wheels along the heading: ``-pitch_gain`` times the angle of the line
    from the rear pair's mean ground height to the front pair's (``ground (4,)`` [m] at the
    contact points ``contacts_xy (4, 2)``, ``heading_xy (2,)`` the unit heading), less a
    deadband of ``pitch_deadband_deg`` (soft: the angle shrunk by it toward 0)."""
    x_front, x_rear = pair_means((contacts_xy @ heading_xy).tolist())
    z_front, z_rear = pair_means(np.asarray(ground, dtype=float).tolist())
    dx, dz = x_front - x_rear, z_front - z_rear
    if not (math.isfinite(dz) and dx > 1e-3):
        return 0.0
    angle = math.atan2(dz, dx)
    band = math.radians(cfg.pitch_deadband_deg)
    angle = math.copysign(max(abs(angle) - band, 0.0), angle)
    return -cfg.pitch_gain * angle


class GroundEstimate:
    """Per-wheel ground normals from a height query, filtered over time (one per controller).

    The planes are fitted again when a contact point has moved ``refit_distance`` since the last
    fit, the query is another, or the map changed (its ``version`` attribute, where it has one:
    a perceived map that fuses frames; a query without one is a fixed map); else the last fit
    is filtered on (a map cell is centimetres, a tick moves a contact millimetres).

    Args:
        config: the stencil, edge test and filters.
        dt: control period [s] (the filter's step).
    """

    def __init__(self, config: GroundConfig | None = None, dt: float = 0.005) -> None:
        self.config = GroundConfig() if config is None else config
        self.dt = float(dt)
        self.normals = np.tile([0.0, 0.0, 1.0], (NUM_LEGS, 1))  # (4, 3) filtered, world
        self.ground = np.zeros(NUM_LEGS)  # (4,) map height at the contact points [m]
        self.pitch = 0.0  # filtered slope_pitch [rad]
        self._fresh = True
        self._fit: tuple | None = None  # (query, version, contacts_xy, normals, heights)

    def reset(self) -> None:
        """Forget the filter state: the next ``update`` takes the map's normals as they are."""
        self.normals[:] = (0.0, 0.0, 1.0)
        self.pitch = 0.0
        self._fresh = True
        self._fit = None

    def update(
        self, height: HeightQuery, contacts_xy: np.ndarray, heading_xy: np.ndarray | None = None
    ) -> np.ndarray:
        """Normals ``(4, 3)`` under the wheels' contact points ``contacts_xy (4, 2)`` (world [m]);
        with ``heading_xy (2,)`` (unit heading) also the filtered :func:`slope_pitch`."""
        cfg = self.config
        version = getattr(height, "version", None)
        fit = self._fit
        if (
            fit is None
            or fit[0] is not height
            or fit[1] != version
            or np.abs(contacts_xy - fit[2]).max() >= cfg.refit_distance
        ):
            normals, heights = ground_normals(height, contacts_xy, cfg)
            xy = np.array(contacts_xy, dtype=float)
            fit = self._fit = (height, version, xy, normals, heights)
        raw = fit[3]
        self.ground[:] = fit[4]
        alpha = 1.0 if self._fresh else self.dt / (cfg.filter_time + self.dt)
        if alpha >= 1.0:
            self.normals[:] = raw
        elif not (raw == self.normals).all():  # (level ground: +z and +z, nothing to do)
            self.normals += alpha * (raw - self.normals)
            self.normals /= np.sqrt(np.einsum("ij,ij->i", self.normals, self.normals))[:, None]
        if heading_xy is not None:
            target = slope_pitch(self.ground, contacts_xy, heading_xy, cfg)
            beta = 1.0 if self._fresh else self.dt / (cfg.pitch_filter + self.dt)
            self.pitch += min(beta, 1.0) * (target - self.pitch)
        self._fresh = False
        return self.normals
