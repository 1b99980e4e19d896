"""Ground that is not flat: the map's local plane under each wheel (normals, heights, edges left
out), the contact frames and rolling Jacobians on it, the drive mode's slope pitch, and the
closed loop on the 20 deg ramp; with them the QP's motor envelope and inscribed pyramid."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from atros_wbc.baseline.dynamics import WheeledRobotModel
from atros_wbc.baseline.tasks import FrictionPyramid, Reference, TorqueLimits
from atros_wbc.baseline.terrain import GroundConfig, GroundEstimate, ground_normals, slope_pitch
from atros_wbc.baseline.wbc import WbcConfig, WholeBodyController
from atros_wbc.evaluation import ScenarioWorld, run_episode
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import torque_limits
from atros_wbc.robot.state import quat_to_rpy
from atros_wbc.sim.scenarios import SLOPE_DEG, make_scenario
from tests.baseline.test_wbc import random_state

CFG = GroundConfig()


def plane(gx: float, gy: float, z0: float = 0.0):
    """Height query of the plane ``z = z0 + gx x + gy y`` [m]."""
    return lambda x, y: z0 + gx * np.asarray(x) + gy * np.asarray(y)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def robot() -> WheeledRobotModel:
    return WheeledRobotModel()


# ---------------------------------------------------------------------------------------------
# the local plane of the map
# ---------------------------------------------------------------------------------------------
def test_flat_ground_gives_exactly_plus_z():
    xy = np.random.default_rng(0).uniform(-2.0, 2.0, (50, 2))
    normals, heights = ground_normals(plane(0.0, 0.0, 0.3), xy)
    np.testing.assert_array_equal(np.abs(normals), np.tile([0.0, 0.0, 1.0], (50, 1)))
    np.testing.assert_array_equal(heights, 0.3)


@pytest.mark.parametrize(
    "gx, gy", [(math.tan(math.radians(20.0)), 0.0), (0.0, -0.3), (0.25, 0.2), (-0.5, 0.1)]
)
def test_a_plane_gives_its_normal_and_height(gx, gy):
    """On any plane within the tilt cap the normal is the plane's, the height its height at the
    point (1e-9)."""
    xy = np.random.default_rng(1).uniform(-2.0, 2.0, (40, 2))
    normals, heights = ground_normals(plane(gx, gy, 0.1), xy)
    np.testing.assert_allclose(normals, np.tile(unit([-gx, -gy, 1.0]), (40, 1)), atol=1e-9)
    np.testing.assert_allclose(heights, 0.1 + gx * xy[:, 0] + gy * xy[:, 1], atol=1e-9)


def test_a_slope_steeper_than_the_cap_is_clipped_to_it():
    normals, _ = ground_normals(plane(math.tan(math.radians(60.0)), 0.0), np.zeros((1, 2)))
    assert math.degrees(math.acos(normals[0, 2])) == pytest.approx(CFG.max_tilt_deg, abs=1e-9)
    assert normals[0, 0] < 0 and abs(normals[0, 1]) < 1e-12  # still facing down the slope


@pytest.mark.parametrize("offset", [-0.07, -0.03, -0.005, 0.005, 0.03, 0.07])
def test_beside_a_riser_the_normal_is_the_tread_s(offset):
    """Within the patch of a 13 cm box riser (x = 1 m) the samples across the riser are left
    out: +z and the height of the level the point stands on, on either side."""
    riser = lambda x, y: np.where(np.asarray(x) >= 1.0, 0.13, 0.0) + 0.0 * np.asarray(y)  # noqa: E731
    xy = np.array([[1.0 + offset, 0.2]])
    normals, heights = ground_normals(riser, xy)
    np.testing.assert_allclose(normals[0], [0.0, 0.0, 1.0], atol=1e-12)
    assert heights[0] == pytest.approx(0.13 if offset > 0 else 0.0, abs=1e-12)


def test_a_ramp_beside_a_curb_keeps_the_ramp_s_normal():
    """A 20 deg ramp along x with a 10 cm curb at y = 0.05: the point beside the curb gets the
    ramp's normal from the samples on its side."""
    g = math.tan(math.radians(20.0))
    ground = lambda x, y: g * np.asarray(x) + np.where(np.asarray(y) > 0.05, 0.1, 0.0)  # noqa: E731
    normals, heights = ground_normals(ground, np.array([[0.5, 0.0]]))
    np.testing.assert_allclose(normals[0], unit([-g, 0.0, 1.0]), atol=1e-9)
    assert heights[0] == pytest.approx(0.5 * g, abs=1e-9)


def test_ground_estimate_filters_a_step_change_first_order():
    """The first update takes the map as it is; then a change of slope is followed with the
    first-order filter's time constant (63 % after filter_time), unit normals throughout."""
    dt, cfg = 0.005, GroundConfig(filter_time=0.05)
    est = GroundEstimate(cfg, dt)
    xy = np.zeros((4, 2))
    np.testing.assert_array_equal(est.update(plane(0.0, 0.0), xy), np.tile([0, 0, 1.0], (4, 1)))
    target = unit([-0.36, 0.0, 1.0])
    angles = []
    for _ in range(round(0.5 / dt)):
        n = est.update(plane(0.36, 0.0), xy)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
        angles.append(math.acos(np.clip(n[0] @ target, -1, 1)))
    full = math.acos(target[2])
    k = round(cfg.filter_time / dt) - 1
    assert 1 - angles[k] / full == pytest.approx(1 - math.exp(-1), abs=0.03)
    assert angles[-1] < 1e-3 * full


def test_slope_pitch_follows_the_ramp_less_the_deadband():
    """Wheels on a 20 deg ramp along the heading: pitch -(20 - 3) deg (nose up); heading the
    other way: +(17) deg; a 2 deg slope stays level."""
    g = math.tan(math.radians(20.0))
    contacts = np.array([[0.19, -0.19], [0.19, 0.19], [-0.19, -0.19], [-0.19, 0.19]])
    ground = g * contacts[:, 0]
    pitch = slope_pitch(ground, contacts, np.array([1.0, 0.0]), CFG)
    assert math.degrees(pitch) == pytest.approx(-(20.0 - CFG.pitch_deadband_deg), abs=1e-9)
    back = slope_pitch(-ground, -contacts, np.array([-1.0, 0.0]), CFG)  # facing downhill
    assert math.degrees(back) == pytest.approx(20.0 - CFG.pitch_deadband_deg, abs=1e-9)
    gentle = math.tan(math.radians(2.0)) * contacts[:, 0]
    mild = slope_pitch(gentle, contacts, np.array([1.0, 0.0]), CFG)
    assert mild == 0.0


# ---------------------------------------------------------------------------------------------
# contact frames and rolling Jacobians on tilted ground
# ---------------------------------------------------------------------------------------------
def random_normals(rng, max_tilt_deg: float = 30.0) -> np.ndarray:
    tilt = np.radians(rng.uniform(0.0, max_tilt_deg, 4))
    az = rng.uniform(-np.pi, np.pi, 4)
    return np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], 1)


def test_contact_frames_follow_each_wheel_s_normal(robot):
    """Per wheel: E = [t l n] orthonormal and right-handed with n the given normal, t normal to
    the axle, and the contact point one radius from the hub along -n_perp (off the axle)."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        normals = random_normals(rng)
        robot.update(*random_state(robot.model, rng), normals)
        for i in range(C.NUM_LEGS):
            E = robot.frame[i]
            np.testing.assert_allclose(E @ E.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(E) == pytest.approx(1.0)
            np.testing.assert_allclose(E[2], normals[i], atol=1e-15)
            assert abs(E[0] @ robot.axle[i]) < 1e-12
            n_perp = unit(normals[i] - (normals[i] @ robot.axle[i]) * robot.axle[i])
            np.testing.assert_allclose(
                robot.contact_pos[i], robot.hub_pos[i] - robot.radius * n_perp, atol=1e-12
            )


def test_rolling_drift_is_the_time_derivative_on_tilted_ground(robot):
    """With a different fixed normal under each wheel, ``G vdot + Gdot v`` equals d/dt (G(q) v)
    along a trajectory (central differences), as on flat ground."""
    rng = np.random.default_rng(8)
    model = robot.model
    for _ in range(5):
        normals = random_normals(rng)
        q, v = random_state(model, rng)
        vdot = rng.normal(size=22)
        robot.update(q, v, normals)
        predicted = np.einsum("wik,k->wi", robot.G, vdot) + robot.G_drift
        dt, ends = 1e-5, []
        for sign in (1.0, -1.0):
            step = pin.integrate(model, q, sign * dt * v + 0.5 * dt * dt * vdot)
            robot.update(step, v + sign * dt * vdot, normals)
            ends.append(robot.G_vel.copy())
        np.testing.assert_allclose((ends[0] - ends[1]) / (2 * dt), predicted, atol=1e-6)


def test_height_and_mean_normal_on_a_ramp(robot):
    """The robot standing on a 20 deg plane (base rotated with it): the mean stance normal is
    the plane's and the base height is measured along it (the default pose's height)."""
    a = math.radians(20.0)
    n = np.array([-math.sin(a), 0.0, math.cos(a)])
    q = pin.neutral(robot.model)
    q[7:] = C.DEFAULT_JOINT_POS
    robot.update(q, np.zeros(22), np.tile([0.0, 0.0, 1.0], (4, 1)))
    level = robot.height_above_contacts(np.ones(4, dtype=bool))
    q[3:7] = [0.0, -math.sin(a / 2), 0.0, math.cos(a / 2)]  # x-y-z-w: pitched nose up by a
    robot.update(q, np.zeros(22), np.tile(n, (4, 1)))
    np.testing.assert_allclose(robot.mean_normal(np.ones(4, dtype=bool)), n, atol=1e-15)
    assert robot.height_above_contacts(np.ones(4, dtype=bool)) == pytest.approx(level, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# the QP's inequality rows
# ---------------------------------------------------------------------------------------------
def test_torque_rows_are_the_motor_envelope(robot):
    """At joint speeds up to the no-load speed the torque rows bound tau = M_a vdot + h_a -
    G_a^T f by the envelope of robot.actuation.torque_limits, not by the current limit."""
    rng = np.random.default_rng(2)
    term = TorqueLimits()
    C_, lo, up = np.zeros((16, 34)), np.zeros(16), np.zeros(16)
    for _ in range(5):
        q, v = random_state(robot.model, rng)
        v[6:] = rng.uniform(-1.0, 1.0, 16) * 30.0
        robot.update(q, v)
        term.rows(robot, Reference(), C_, lo, up)
        tau_lo, tau_hi = torque_limits(v[6:])
        h_a = robot.h[6:]
        np.testing.assert_allclose(lo + h_a, tau_lo, atol=1e-12)
        np.testing.assert_allclose(up + h_a, tau_hi, atol=1e-12)
        assert np.any(tau_hi < C.TORQUE_LIMIT - 1.0)  # the voltage limit cuts in somewhere


def test_pyramid_is_inscribed_in_the_cone():
    """Every force the pyramid rows admit lies in the friction cone of the configured
    coefficient; the corners touch it."""
    pyramid = FrictionPyramid(0.6, 1.0, 400.0)
    C_ = np.zeros((20, 34))
    pyramid.constant_rows(C_, np.zeros(20), np.zeros(20))
    lo, up = np.zeros(20), np.zeros(20)
    pyramid.rows(None, Reference(), np.zeros((20, 34)), lo, up)
    rng = np.random.default_rng(0)
    f = np.zeros((5000, 12))
    f[:, 2::3] = rng.uniform(1.0, 100.0, (5000, 4))
    f[:, 0::3] = rng.uniform(-0.6, 0.6, (5000, 4)) * f[:, 2::3]
    f[:, 1::3] = rng.uniform(-0.6, 0.6, (5000, 4)) * f[:, 2::3]
    rows = f @ C_[:, 22:].T
    admitted = np.all((rows >= lo - 1e-12) & (rows <= up + 1e-12), axis=1)
    assert admitted.sum() > 200
    tangential = np.hypot(f[:, 0::3], f[:, 1::3])
    assert np.all(tangential[admitted] <= 0.6 * f[admitted][:, 2::3] + 1e-9)
    corner = np.array([0.6 / math.sqrt(2), 0.6 / math.sqrt(2), 1.0] + [0.0, 0.0, 1.0] * 3)
    assert np.all(corner @ C_[:, 22:].T <= up + 1e-12)


# ---------------------------------------------------------------------------------------------
# closed loop on the slope course
# ---------------------------------------------------------------------------------------------
def ramp_run(normals: bool):
    world = ScenarioWorld(make_scenario("slope", seed=0))
    ctl = WholeBodyController(WbcConfig(mode="drive", terrain_normals=normals))
    top = world.scenario.segments["ascent"][1]
    result = run_episode("wbc-drive", ctl, world, 0, duration=7.5)
    return result, top


def test_drive_climbs_the_20_deg_ramp_with_map_normals():
    """wbc-drive with the map's normals: up the ramp without a fall, past the ramp's top within
    7.5 s, the base pitched with the ramp (its deadband less) while all four wheels are on it,
    speed held."""
    result, top = ramp_run(True)
    log = result.log
    assert not result.fell
    assert log.base_pos[-1, 0] > top
    on_ramp = (log.base_pos[:, 0] > 2.5) & (log.base_pos[:, 0] < 3.5)
    pitch = np.degrees(quat_to_rpy(log.base_quat[on_ramp])[:, 1])
    assert np.median(pitch) == pytest.approx(-(SLOPE_DEG - 3.0), abs=2.0)
    speed = np.linalg.norm(log.base_lin_vel[on_ramp], axis=1)
    assert np.median(speed) == pytest.approx(0.7 / math.cos(math.radians(SLOPE_DEG)), abs=0.1)


def test_without_map_normals_the_ramp_defeats_the_drive():
    """The +z contact model on the same ramp (the behaviour before the map normals): a fall on
    the ramp."""
    result, top = ramp_run(False)
    assert result.fell
    assert result.log.base_pos[-1, 0] < top
