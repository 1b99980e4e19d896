"""Hybrid (terrain-aware driving-stepping) mode of the whole-body controller: the step planner's
decisions on synthetic height profiles, the edge swing's clearance, the unchanged drive on flat
ground, and a recorded climb of a two-riser flight in MuJoCo (QP feasibility and limits)."""

from __future__ import annotations

import numpy as np
import pytest

from atros_wbc.baseline.stairs import (
    Edge,
    HeightCache,
    StepPlanner,
    StepPlannerConfig,
    _polygon_margin,
    probe_edges,
    support_margin,
    swing_over_edge,
)
from atros_wbc.baseline.wbc import WbcConfig, WholeBodyController
from atros_wbc.evaluation import ScenarioWorld, run_episode
from atros_wbc.robot import constants as C
from atros_wbc.sim.runs import run_controller
from atros_wbc.sim.scenarios import StairGeometry, make_scenario, stair_layout
from atros_wbc.sim.scene import flat_scene

R = C.WHEEL_RADIUS
CFG = StepPlannerConfig()
# a standing robot at the origin, heading +x: hubs (FR, FL, RR, RL) and their contact points
HUBS = np.array([[0.19, -0.19, R], [0.19, 0.19, R], [-0.19, -0.19, R], [-0.19, 0.19, R]])
CONTACTS = HUBS - np.array([0.0, 0.0, R])
COM = np.array([0.0, 0.0, 0.40])
STILL = np.zeros((4, 3))


def riser(x_edge: float, height: float = 0.13):
    """Height query of one box riser across the path at world x = ``x_edge`` [m]."""
    return lambda x, y: np.where(np.asarray(x) >= x_edge, height, 0.0) + 0.0 * np.asarray(y)


def plan_once(height, speed=0.5, t=0.0, hub_vel=STILL, planner=None):
    planner = planner or StepPlanner(CFG, height)
    return planner, planner.update(t, HUBS, CONTACTS, COM, hub_vel, 0.0, speed)


# ---------------------------------------------------------------------------------------------
# step planner on synthetic height profiles
# ---------------------------------------------------------------------------------------------
def test_flat_ground_drives_at_the_commanded_speed():
    _, plan = plan_once(None, speed=0.7)
    assert plan.phase == "drive" and plan.stance.all() and not plan.near_edge
    assert plan.speed == pytest.approx(0.7)
    assert plan.com_target is None and plan.pitch == 0.0


def test_a_slope_and_grass_like_bumps_are_drivable():
    slope = lambda x, y: np.tan(np.radians(20.0)) * np.maximum(np.asarray(x) - 0.3, 0.0)  # noqa: E731
    bumps = lambda x, y: 0.03 * np.sin(2 * np.pi * np.asarray(x) / 0.4) + 0.0 * y  # noqa: E731
    for height in (slope, bumps):
        _, plan = plan_once(height)
        assert plan.phase == "drive" and not plan.near_edge
        assert plan.speed == pytest.approx(0.5)


def test_riser_far_ahead_brakes_on_the_curve_to_the_stop_point():
    x_edge = 0.19 + 0.20  # 0.20 m ahead of the front contacts
    _, plan = plan_once(riser(x_edge))
    gap = 0.20 - (R + CFG.stop_gap)
    assert plan.phase == "drive" and plan.near_edge
    assert plan.speed == pytest.approx(np.sqrt(2 * CFG.braking * gap), rel=0.05)
    assert plan.speed < 0.5
    edges = probe_edges(riser(x_edge), CONTACTS[:, :2], np.array([1.0, 0.0]), 0.6, 0.01, 0.03)
    assert [e.up for e in edges] == [True, True, True, True]
    np.testing.assert_allclose([e.distance for e in edges[:2]], 0.20, atol=0.006)
    np.testing.assert_allclose([e.distance for e in edges[2:]], 0.58, atol=0.006)
    assert edges[0].rise == pytest.approx(0.13)


def test_riser_at_the_stop_point_steps_that_leg_after_a_support_shift():
    x_edge = 0.19 + R + CFG.stop_gap + 0.005
    planner, plan = plan_once(riser(x_edge))
    assert plan.phase == "shift" and plan.leg == 0  # FR (FL ties; model order decides)
    assert plan.speed == 0.0 and plan.stance.all()
    # the CoM target: the centroid of the three other contacts, inside their triangle
    others = np.delete(CONTACTS[:, :2], 0, axis=0)
    t = 0.0
    while plan.phase == "shift":  # the CoM follows its target (a perfect tracker)
        t += 0.005
        com = np.array([*plan.com_target, 0.4])
        plan = planner.update(t, HUBS, CONTACTS, com, STILL, 0.0, 0.5)
    assert support_margin(plan.com_target, others) > CFG.support_margin
    assert plan.phase == "swing" and plan.leg == 0
    assert t == pytest.approx(CFG.shift_time, abs=0.011)
    assert list(plan.stance) == [False, True, True, True]
    end, _, _ = planner._swing.sample(CFG.swing_time)
    assert end[0] == pytest.approx(x_edge + CFG.touchdown_margin, abs=0.006)
    assert end[2] == pytest.approx(0.13 + R - CFG.touchdown_depth)


def test_a_moving_wheel_does_not_start_a_step():
    x_edge = 0.19 + R + CFG.stop_gap + 0.005
    moving = np.tile([0.3, 0.0, 0.0], (4, 1))
    _, plan = plan_once(riser(x_edge), hub_vel=moving)
    assert plan.phase == "drive" and plan.speed < 0.15


def test_backwards_the_rear_legs_meet_the_riser():
    x_edge = -(0.19 + R + CFG.stop_gap + 0.005)  # behind the rear contacts, robot backing up
    height = lambda x, y: np.where(np.asarray(x) <= x_edge, 0.13, 0.0) + 0.0 * y  # noqa: E731
    _, plan = plan_once(height, speed=-0.5)
    assert plan.phase == "shift" and plan.leg in (2, 3)


def test_a_drop_is_rolled_off_at_the_descent_speed():
    drop = riser(0.19 + 0.2, height=-0.13)
    _, plan = plan_once(drop, speed=0.5)
    assert plan.phase == "drive" and plan.near_edge
    assert plan.speed == pytest.approx(CFG.descent_speed)
    assert plan.stance.all()


def test_support_margin_sign():
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert support_margin(np.array([0.2, 0.2]), tri) == pytest.approx(0.2)
    assert support_margin(np.array([1.0, 1.0]), tri[::-1]) < 0


def test_support_margin_of_a_triangle_equals_the_polygon_path_to_the_bit():
    """The triangle path (Python floats, every tick of a support shift) gives exactly what the
    general polygon path gives, in either vertex order, inside and outside; a degenerate
    triangle and a square take the general path."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        tri = rng.normal(size=(3, 2)) * rng.choice([0.01, 0.3, 10.0])
        point = rng.normal(size=2) * 0.3
        for order in (tri, tri[::-1], np.roll(tri, 1, axis=0)):
            assert support_margin(point, order) == _polygon_margin(point, order)
    flat = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert support_margin(np.array([0.5, 0.5]), flat) == _polygon_margin(np.array([0.5, 0.5]), flat)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert support_margin(np.array([0.5, 0.25]), square) == pytest.approx(0.25)


# ---------------------------------------------------------------------------------------------
# the terrain cache and the probe against the exact query
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stairs_height():
    """The stairs scenario's exact height query (box risers on a height field) [m]."""
    return make_scenario("stairs", seed=0, stairs=StairGeometry(steps=2)).terrain.height_at


def nearest_sample(height, cell=0.01):
    """The exact query at the nearest grid sample: what the cache must return [m]."""
    return lambda x, y: height(
        np.rint(np.asarray(x) / cell) * cell, np.rint(np.asarray(y) / cell) * cell
    )


def test_height_cache_returns_the_exact_query_at_the_nearest_sample(stairs_height):
    """Random points over many tiles (negative coordinates, tile borders, a query spanning
    tiles, single points, the mosaic growing in every direction) read exactly the uncached
    query at the nearest 1 cm sample."""
    cache, exact = HeightCache(stairs_height), nearest_sample(stairs_height)
    cache.prefill(1.4, 0.0, radius=1.5)
    prefilled = cache.tiles
    assert prefilled == 6 * 6  # tiles of 0.64 m: x in [-0.1, 2.9] m -1..4, y in [-1.5, 1.5] -3..2
    rng = np.random.default_rng(3)
    for centre in ([1.4, 0.0], [3.5, 0.2], [-2.0, -1.0], [2.0, 2.5], [6.0, 0.0], [1.4, 0.0]):
        pts = np.asarray(centre) + rng.uniform(-1.0, 1.0, (4, 61, 2))
        np.testing.assert_array_equal(
            cache(pts[..., 0], pts[..., 1]), exact(pts[..., 0], pts[..., 1])
        )
        x, y = pts[0, 0]
        assert cache(x, y) == exact(x, y) and np.shape(cache(x, y)) == ()
    assert cache.tiles > prefilled
    edges = np.array([-0.005, 0.005, 0.635, 0.645, 0.64 - 1e-12])  # around tile 0's borders
    np.testing.assert_array_equal(cache(edges, -edges), exact(edges, -edges))
    assert cache(np.empty(0), np.empty(0)).shape == (0,)


def test_height_cache_too_wide_a_query_reads_the_exact_query(stairs_height):
    """A query wider than the mosaic may grow (and a non-finite point) is answered from the
    exact query at the nearest samples, uncached; the mosaic starts afresh when it would
    outgrow ``max_samples``."""
    cache, exact = HeightCache(stairs_height), nearest_sample(stairs_height)
    cache.max_samples = 4 * 64 * 64  # four tiles
    x, y = np.array([0.1, 5.0]), np.array([0.1, 0.2])  # nine tiles apart
    np.testing.assert_array_equal(cache(x, y), exact(x, y))
    assert cache.tiles == 0
    assert cache(0.1, 0.1) == exact(0.1, 0.1) and cache(5.0, 0.2) == exact(5.0, 0.2)
    assert cache.tiles == 1  # the second tile replaced the first
    with np.errstate(invalid="ignore"):  # a NaN point does not raise; the others are exact
        assert cache(np.array([np.nan, 0.1]), np.array([0.0, 0.1]))[1] == exact(0.1, 0.1)


def reference_edges(height, contacts_xy, direction_xy, length, step, threshold):
    """probe_edges written as a loop over the contact points (the definition)."""
    s = np.arange(0.0, length + step, step)
    edges = []
    for c in contacts_xy:
        z = np.asarray(height(c[0] + s * direction_xy[0], c[1] + s * direction_xy[1]))
        hits = np.flatnonzero(np.abs(np.diff(z)) > threshold)
        if hits.size == 0:
            edges.append(Edge(np.inf, 0.0, float(z[0]), float(z[0])))
            continue
        k = int(hits[0])
        level = float(z[min(k + 2, len(z) - 1)])
        edges.append(Edge(float(s[k] + 0.5 * step), level - float(z[k]), level, float(z[0])))
    return edges


def test_probe_edges_equals_the_per_wheel_probe(stairs_height):
    """The vectorized probe returns exactly the per-wheel loop's edges (distance, rise, level,
    ground) for random stances and headings on the stairs, through the cache."""
    cache = HeightCache(stairs_height)
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(200):
        centre = np.array([rng.uniform(0.5, 4.0), rng.uniform(-0.5, 0.5)])
        yaw = rng.uniform(-np.pi, np.pi)
        heading = np.array([np.cos(yaw), np.sin(yaw)])
        contacts = centre + rng.normal(0.0, 0.2, (4, 2))
        got = probe_edges(cache, contacts, heading, 0.6, 0.01, 0.03)
        assert got == reference_edges(cache, contacts, heading, 0.6, 0.01, 0.03)
        found += sum(np.isfinite(e.distance) for e in got)
    assert found > 100  # the risers were in reach


# ---------------------------------------------------------------------------------------------
# the swing trajectory clears the edge
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rise", [0.12, 0.13, 0.14])
def test_edge_swing_clears_the_riser_and_lands_on_the_tread(rise):
    """Until its hub is well past the edge, the wheel disc (radius r, centre = hub) stays at
    least ``clearance / 2`` from the riser block ``{x >= x_edge, z <= rise}`` (sampled every
    1 ms); it reaches the tread's level only past the edge and lands on the tread."""
    x_edge = 0.19 + R + CFG.stop_gap
    ahead = np.array([1.0, 0.0])
    edges = probe_edges(riser(x_edge, rise), CONTACTS[:1, :2], ahead, 0.6, 0.01, 0.03)
    swing = swing_over_edge(HUBS[0], CONTACTS[0], edges[0], ahead, CFG)
    t = np.arange(0.0, CFG.swing_time + 1e-9, 0.001)
    pos = np.array([swing.sample(ti)[0] for ti in t])
    dx = np.maximum(x_edge - pos[:, 0], 0.0)
    dz = np.maximum(pos[:, 2] - rise, 0.0)
    clearance = np.hypot(dx, dz) - R  # distance of the tyre from the block [m]
    before = pos[:, 0] < x_edge + 0.5 * CFG.touchdown_margin  # hub not yet well past the edge
    assert clearance[before].min() >= CFG.clearance / 2
    assert clearance.min() >= -CFG.touchdown_depth - 1e-9  # only the planned press at the end
    after_top = np.arange(len(t)) > np.argmax(pos[:, 2])
    landing = after_top & (pos[:, 2] <= rise + R)  # the tyre down at the tread: past the edge
    assert pos[landing, 0].min() >= x_edge + 0.5 * CFG.touchdown_margin
    assert pos[-1, 0] == pytest.approx(x_edge + CFG.touchdown_margin, abs=0.006)
    assert pos[-1, 2] == pytest.approx(rise + R - CFG.touchdown_depth)
    for ti in (0.0, CFG.swing_time):  # starts and ends at rest
        np.testing.assert_allclose(swing.sample(ti)[1], 0.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# closed loop
# ---------------------------------------------------------------------------------------------
def test_hybrid_drives_exactly_like_drive_on_flat_ground():
    """No edge within reach: the same torques tick by tick as drive mode, turning included."""
    scene = flat_scene("torque")
    command = lambda t: np.array([0.6, 0.0, 0.4 if t > 1.0 else 0.0])  # noqa: E731
    taus = []
    for mode in ("drive", "hybrid"):
        ctl = WholeBodyController(WbcConfig(mode=mode), record=True)
        run_controller(ctl, scene, command, 2.0)
        taus.append(np.asarray(ctl.log.tau))
    assert np.asarray(ctl.log.skid).any()  # the turn skid-steers in hybrid mode too
    np.testing.assert_array_equal(taus[0], taus[1])


@pytest.fixture(scope="module")
def climb():
    """A recorded climb of a two-riser flight (13 cm, 0.30 m treads), seed 0, until the
    trailing wheel is past the last riser (or 18 s)."""
    stairs = StairGeometry(steps=2)
    world = ScenarioWorld(make_scenario("stairs", seed=0, stairs=stairs))
    top = stair_layout(stairs)["ascent"][1]
    wheels = [world.model.body(name).id for name in C.WHEEL_BODY_NAMES]
    ctl = WholeBodyController(WbcConfig(mode="hybrid"), record=True)
    done = lambda data: bool(data.xpos[wheels, 0].min() > top + 0.05)  # noqa: E731
    result = run_episode("wbc-hybrid", ctl, world, 0, duration=18.0, on_step=done)
    return ctl, result, top


@pytest.mark.slow
def test_seeded_climb_of_two_risers_succeeds(climb):
    ctl, result, top = climb
    assert not result.fell
    assert result.log.base_pos[-1, 0] > top  # stopped by the hook: every wheel on the top
    assert result.duration_s < 18.0
    assert ctl.planner.steps == 8  # two risers, four wheels each
    stance = np.asarray(ctl.log.stance)
    assert (~stance).any(axis=0).all()  # every wheel swung
    # the time per planner phase: every tick counted once; eight swings, each ended by its
    # touchdown after 85 % of the swing time at the earliest
    phases = result.phase_time
    assert sum(phases.values()) == pytest.approx(result.duration_s, abs=2 * ctl.control_dt)
    swing = ctl.config.planner.swing_time
    assert 8 * 0.85 * swing - ctl.control_dt <= phases["swing"] <= 8 * swing + ctl.control_dt
    assert phases["shift"] >= 8 * ctl.config.planner.shift_time - ctl.control_dt
    from atros_wbc.compare import episode_row

    row = episode_row(result, make_scenario("stairs", stairs=StairGeometry(steps=2)).segments)
    assert (row["shift_s"], row["swing_s"]) == (phases["shift"], phases["swing"])


@pytest.mark.slow
def test_qp_stays_feasible_and_within_limits_through_the_climb(climb):
    ctl, _, _ = climb
    log = ctl.log.arrays()
    assert set(log["status"]) <= {"PROXQP_SOLVED"}
    assert np.all(np.abs(log["tau"]) <= C.TORQUE_LIMIT + 1e-4)  # before the motor's clip
    f, stance = log["forces"], log["stance"]
    mu, tol = ctl.config.friction / np.sqrt(2.0), 1e-4  # the pyramid inscribed in the cone
    ft, fl, fn = f[..., 0][stance], f[..., 1][stance], f[..., 2][stance]
    assert np.all(np.abs(ft) <= mu * fn + tol) and np.all(np.abs(fl) <= mu * fn + tol)
    assert np.all(fn >= ctl.config.f_min - tol) and np.all(fn <= ctl.config.f_max + tol)
    np.testing.assert_allclose(f[~stance], 0.0, atol=tol)  # swing wheels carry no force
