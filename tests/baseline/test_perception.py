"""The perceived terrain map: the range-noise model, the calibration offset and the odometry
drift, the lag, occlusion and dropouts at edges, the filled gaps, the seeding, and the
``wbc-hybrid-perceived`` controller climbing on it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from atros_wbc.baseline.perception import PerceivedMap, PerceivedMapController, PerceptionConfig
from atros_wbc.baseline.wbc import WbcConfig, WholeBodyController
from atros_wbc.control import RobotState
from atros_wbc.evaluation import ScenarioWorld, make_controller, run_episode
from atros_wbc.robot import constants as C
from atros_wbc.sim.scenarios import StairGeometry, make_scenario, stair_layout

EXACT = PerceptionConfig(
    noise_base=0.0, noise_range=0.0, offset_std=(0.0, 0.0, 0.0), drift_std=0.0, edge_dropout=0.0
)
"""The sensor without errors: only range, footprint, occlusion and lag remain."""


def state(x: float = 0.0, y: float = 0.0, t: float = 0.0, z: float = 0.4) -> RobotState:
    """A standing robot heading +x with its base at ``(x, y, z)`` [m] at time ``t`` [s]."""
    zeros = np.zeros(C.NUM_JOINTS)
    return RobotState(
        time=t,
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        gyro=np.zeros(3),
        accel=np.zeros(3),
        q=C.DEFAULT_JOINT_POS.copy(),
        dq=zeros,
        tau=zeros,
        base_pos=np.array([x, y, z]),
        base_lin_vel=np.zeros(3),
    )


def flat(x, y):
    return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)


def drop(x_edge: float = 1.0, depth: float = 0.3):
    """Level ground at 0 ending at ``x_edge`` [m], ``depth`` [m] lower past it."""
    return lambda x, y: np.where(np.asarray(x) >= x_edge, -depth, 0.0) + 0.0 * np.asarray(y)


def riser(x_edge: float = 1.0, rise: float = 0.13):
    return lambda x, y: np.where(np.asarray(x) >= x_edge, rise, 0.0) + 0.0 * np.asarray(y)


def first_frame(truth, cfg: PerceptionConfig, at: RobotState | None = None):
    """The map reset at ``at`` and its first frame (measurements not yet fused)."""
    m = PerceivedMap(truth, cfg)
    m.reset(at or state())
    return m, m._queue[0]


def frame_points(m: PerceivedMap, frame) -> tuple[np.ndarray, np.ndarray]:
    """World x, y [m] of a frame's cells (the map's grid; no offset or drift in EXACT)."""
    iy, ix = np.divmod(frame.cells, m._n)
    c = m.config.cell
    return (ix + m._j0) * c, (iy + m._i0) * c


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="cell"):
        PerceptionConfig(cell=0.0)
    with pytest.raises(ValueError, match="edge_dropout"):
        PerceptionConfig(edge_dropout=1.5)
    with pytest.raises(ValueError, match="min_range"):
        PerceptionConfig(min_range=3.0)


# ---------------------------------------------------------------------------------------------
# the noise model
# ---------------------------------------------------------------------------------------------
def test_measurement_noise_is_gaussian_with_the_range_squared_model():
    """One frame of flat ground: every measured height is the truth plus Gaussian noise of std
    noise_base + noise_range d^2 (d the 3-D range from the sensor): the recorded variances are
    that model, the normalized errors have mean 0 and std 1 (thousands of cells)."""
    cfg = replace(EXACT, noise_base=0.002, noise_range=0.008)
    m, frame = first_frame(flat, cfg)
    x, y = frame_points(m, frame)
    sensor = np.array([0.0, 0.0, 0.4]) + np.asarray(cfg.sensor_offset)
    d = np.sqrt((x - sensor[0]) ** 2 + (y - sensor[1]) ** 2 + sensor[2] ** 2)
    np.testing.assert_allclose(np.sqrt(frame.variances), 0.002 + 0.008 * d**2, rtol=1e-12)
    z = frame.heights / np.sqrt(frame.variances)
    assert len(z) > 4000
    assert abs(z.mean()) < 0.05 and z.std() == pytest.approx(1.0, abs=0.05)
    assert np.sqrt(frame.variances).max() == pytest.approx(0.002 + 0.008 * d.max() ** 2)
    assert d.max() > 1.9  # the far cells, 3 cm of noise and more


def test_a_frame_sees_the_annulus_outside_the_footprint():
    """Horizontal range from the sensor in [min_range, max_range], nothing inside the robot's
    footprint rectangle."""
    m, frame = first_frame(flat, EXACT)
    x, y = frame_points(m, frame)
    cfg = EXACT
    rho = np.hypot(x - cfg.sensor_offset[0], y - cfg.sensor_offset[1])
    assert rho.min() >= cfg.min_range - 1e-9 and rho.max() <= cfg.max_range + 1e-9
    inside = (np.abs(x) <= cfg.footprint[0]) & (np.abs(y) <= cfg.footprint[1])
    assert not inside.any()
    assert m.stats.occluded == 0  # nothing hides flat ground


def test_calibration_offset_shifts_the_map():
    """Without noise and drift the map is the truth displaced by the episode's offset: a riser
    at x = 1 m reads at 1 m + offset_x (to a cell), its levels raised by offset_z."""
    cfg = replace(EXACT, offset_std=(0.03, 0.03, 0.02))
    m = PerceivedMap(riser(), cfg)
    start = state(y=0.013)
    m.reset(start)
    off = m.offset
    assert np.all(np.abs(off) > 0) and np.all(np.abs(off) < 0.12)  # drawn, a few cm
    m.update(replace(start, time=cfg.latency))  # the first frame fused
    xs = np.arange(0.6, 1.4, 0.005)
    z = m(xs, np.zeros_like(xs))
    edge = xs[np.argmax(z > 0.065 + off[2])]
    assert edge == pytest.approx(1.0 + off[0], abs=cfg.cell)
    assert z[xs < 0.9 + off[0]] == pytest.approx(off[2], abs=1e-12)
    assert z[xs > 1.1 + off[0]] == pytest.approx(0.13 + off[2], abs=1e-12)


def test_drift_is_a_random_walk_in_the_distance_travelled():
    """After 1 m of travel the odometry drift has std drift_std per axis (300 episodes, their
    generators seeded from their start states)."""
    cfg = replace(EXACT, drift_std=0.01, rate=1e-3, max_range=0.5, min_range=0.1, footprint=(0, 0))
    m = PerceivedMap(flat, cfg)
    drifts = []
    for k in range(300):
        start = state(x=1e-3 * k)
        m.reset(start)
        for j in range(1, 51):  # 1 m in 50 steps of 2 cm
            moved = start.base_pos + np.array([0.02 * j, 0.0, 0.0])
            m.update(replace(start, time=0.01 * j, base_pos=moved))
        drifts.append(m.drift.copy())
    drifts = np.array(drifts)
    assert np.abs(drifts.mean(0)).max() < 0.002
    np.testing.assert_allclose(drifts.std(0), 0.01, rtol=0.15)


def test_the_robot_reads_old_cells_with_the_drift_since():
    """Cells fused before the robot moved are read at its drifted position: their error is the
    drift accumulated since they were seen (x, y: the map shifted; z: the level)."""
    cfg = replace(EXACT, drift_std=0.02, rate=1e-3)  # one frame, at reset
    m = PerceivedMap(riser(x_edge=1.2), cfg)
    start = state()
    m.reset(start)
    m.update(replace(start, time=cfg.latency))
    before = m(np.array([1.0]), np.array([0.0]))
    moved = replace(start, time=0.2, base_pos=np.array([0.5, 0.0, 0.4]))
    m.update(moved)  # 0.5 m: drift drawn, no new frame
    assert np.linalg.norm(m.drift) > 0
    z = m(np.array([0.6]), np.array([0.0]))
    assert z[0] == pytest.approx(-m.drift[2], abs=1e-12)
    xs = np.arange(0.9, 1.5, 0.005)
    edge = xs[np.argmax(m(xs, np.zeros_like(xs)) > 0.065 - m.drift[2])]
    assert edge == pytest.approx(1.2 - m.drift[0], abs=cfg.cell)
    assert before[0] == 0.0


# ---------------------------------------------------------------------------------------------
# lag, occlusion, dropouts, gaps
# ---------------------------------------------------------------------------------------------
def test_a_frame_enters_the_map_after_the_latency():
    """Cells seen first by the frame at reset (beyond the ground known at the start) are not in
    the map before ``latency`` has passed, and are after."""
    m = PerceivedMap(flat, EXACT)
    start = state()
    m.reset(start)
    iy, ix = round(0.0 / EXACT.cell) - m._i0, round(1.5 / EXACT.cell) - m._j0  # 1.5 m ahead
    for t in np.arange(0.005, EXACT.latency - 1e-9, 0.005):
        m.update(replace(start, time=float(t)))
        assert np.isnan(m.height[iy, ix])
    m.update(replace(start, time=EXACT.latency))
    assert m.height[iy, ix] == 0.0


def test_the_ground_past_a_drop_edge_is_hidden():
    """Standing 0.7 m before a 30 cm drop: the cells in the shadow of the edge (the ray from
    the sensor to them passes below the edge) are not measured, those past it are; the cells
    of the upper level are."""
    m, frame = first_frame(drop(), EXACT)
    x, y = frame_points(m, frame)
    row = np.abs(y) < 1e-9
    seen = np.unique(np.round(x[row], 3))
    sensor_x = EXACT.sensor_offset[0]
    height = 0.4 + EXACT.sensor_offset[2]  # the sensor above the upper level [m]
    shadow_end = 1.0 + (1.0 - sensor_x) * 0.3 / height
    hidden = (seen > 1.0 + 2 * EXACT.cell) & (seen < shadow_end - 2 * EXACT.cell)
    assert not hidden.any()
    assert np.any(seen > shadow_end + 2 * EXACT.cell)
    upper = np.arange(15, 25) * EXACT.cell  # the row's cells from min_range to the edge
    assert np.all(np.isin(np.round(upper, 3), seen))
    assert m.stats.occluded > 100


def test_edge_cells_drop_out_at_the_configured_rate():
    """Cells beside a 13 cm riser return nothing with probability edge_dropout per frame: none
    with 1, all with 0, about half with 0.5; other cells never drop out."""
    edge_x = (0.96, 1.0)  # the cells either side of the riser at x = 1 m

    def edge_counts(p: float, frames: int = 20) -> tuple[int, int]:
        m = PerceivedMap(riser(), replace(EXACT, edge_dropout=p))
        start = state()
        m.reset(start)
        seen = total = 0
        for k in range(frames):
            frame = m._queue[-1]
            x, y = frame_points(m, frame)
            near = np.isin(np.round(x, 3), edge_x) & (np.abs(y) <= 0.3)
            seen += int(near.sum())
            total += 2 * 15  # both columns, rows y = -0.28 .. 0.28 m
            m.update(replace(start, time=(k + 1) / EXACT.rate))
        return seen, total

    assert edge_counts(1.0)[0] == 0
    seen_all, total = edge_counts(0.0)
    assert seen_all == total
    seen_half, _ = edge_counts(0.5)
    assert seen_half / total == pytest.approx(0.5, abs=0.1)


def test_gaps_read_as_the_higher_neighbour():
    """The shadow past a drop edge reads as the upper level (filled from the known cells,
    the higher first); the lower level past the shadow as itself."""
    m = PerceivedMap(drop(), EXACT)
    start = state()
    m.reset(start)
    m.update(replace(start, time=EXACT.latency))
    assert m(np.array([1.1]), np.array([0.0]))[0] == 0.0  # in the shadow: the upper level
    assert m(np.array([1.9]), np.array([0.0]))[0] == pytest.approx(-0.3)
    assert m.stats.fill[-1] > 0.0


def test_the_map_is_a_function_of_the_start_state():
    """Two maps reset at the same start state are equal cell for cell; another start state
    gives another offset and other noise."""
    maps = []
    for x in (0.0, 0.0, 0.001):
        m = PerceivedMap(riser(), PerceptionConfig())
        start = state(x=x)
        m.reset(start)
        for k in range(1, 5):
            m.update(replace(start, time=0.05 * k))
        maps.append(m)
    np.testing.assert_array_equal(maps[0].height, maps[1].height)
    np.testing.assert_array_equal(maps[0].offset, maps[1].offset)
    assert not np.array_equal(maps[0].offset, maps[2].offset)


# ---------------------------------------------------------------------------------------------
# the controller on it
# ---------------------------------------------------------------------------------------------
def test_the_registered_controller_reads_its_own_map():
    ctl = make_controller("wbc-hybrid-perceived")
    assert isinstance(ctl, PerceivedMapController) and ctl.inner.mode == "hybrid"
    ctl.set_terrain(riser())
    assert ctl.inner.terrain is ctl.map  # uncached: the map changes as the robot moves
    ctl.reset(state())
    assert math.isclose(ctl.control_dt, ctl.inner.control_dt)


@pytest.mark.slow
def test_perceived_hybrid_climbs_two_risers():
    """wbc-hybrid on the perceived map climbs a two-riser flight (seed 0) without a fall; its
    map was an estimate (offset drawn, cells filled) all the way."""
    stairs = StairGeometry(steps=2)
    world = ScenarioWorld(make_scenario("stairs", seed=0, stairs=stairs))
    top = stair_layout(stairs)["ascent"][1]
    wheels = [world.model.body(name).id for name in C.WHEEL_BODY_NAMES]
    ctl = PerceivedMapController(WholeBodyController(WbcConfig(mode="hybrid")))
    done = lambda data: bool(data.xpos[wheels, 0].min() > top + 0.05)  # noqa: E731
    result = run_episode("wbc-hybrid-perceived", ctl, world, 0, duration=20.0, on_step=done)
    assert not result.fell
    assert result.duration_s < 20.0
    assert ctl.inner.planner.steps >= 8
    assert np.linalg.norm(ctl.map.offset) > 0 and min(ctl.map.stats.fill) > 0
