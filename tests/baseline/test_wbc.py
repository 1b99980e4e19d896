"""Whole-body QP controller: rolling-contact kinematics, torques against MuJoCo's inverse
dynamics, and closed-loop runs on flat ground (drive and step modes). Deterministic (no noise)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from atros_wbc.baseline.dynamics import WheeledRobotModel, rot_z
from atros_wbc.baseline.tasks import Reference
from atros_wbc.baseline.wbc import WbcConfig, WholeBodyController, _Stack, build_formulation
from atros_wbc.control import Controller, RobotState
from atros_wbc.robot import constants as C
from atros_wbc.robot.model import standing_qpos
from atros_wbc.robot.state import quat_rotate_inverse
from atros_wbc.sim.runs import robot_state, run_controller
from atros_wbc.sim.scene import flat_scene

RAMP = 1.5  # s excluded from tracking errors (command ramp at 1 m/s^2 and settling)


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return flat_scene("torque")


@pytest.fixture(scope="module")
def robot() -> WheeledRobotModel:
    return WheeledRobotModel()


def yaw_rate(trace) -> np.ndarray:
    """World yaw rate [rad/s] from the recorded base quaternions."""
    w, x, y, z = trace.base_quat.T
    yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return np.gradient(yaw, trace.time)


def upright(trace) -> np.ndarray:
    """z component of the base z axis in the world (1 = level)."""
    w, x, y, z = trace.base_quat.T
    return w * w - x * x - y * y + z * z


def forward_speed(trace) -> np.ndarray:
    return quat_rotate_inverse(trace.base_quat, trace.base_lin_vel)[:, 0]


def drive(scene, command, duration, mode="drive", wrench_at=None, **overrides):
    ctl = WholeBodyController(WbcConfig(mode=mode, **overrides), record=True)
    trace = run_controller(
        ctl, scene, lambda t: np.asarray(command, float), duration, None, wrench_at
    )
    return ctl, trace


# ---------------------------------------------------------------------------------------------
# kinematics and dynamics of one tick
# ---------------------------------------------------------------------------------------------
def test_rolling_constraint_drift_is_the_time_derivative(robot):
    """``G vdot + Gdot v`` equals d/dt (G(q) v) along a trajectory (central differences)."""
    rng = np.random.default_rng(3)
    model = robot.model
    for _ in range(5):
        q = pin.neutral(model)
        q[:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        q[7:] = rng.uniform(-1.0, 1.0, C.NUM_JOINTS)
        v, vdot = rng.normal(size=22), rng.normal(size=22)
        robot.update(q, v)
        predicted = np.einsum("wik,k->wi", robot.G, vdot) + robot.G_drift
        dt, ends = 1e-5, []
        for sign in (1.0, -1.0):
            robot.update(
                pin.integrate(model, q, sign * dt * v + 0.5 * dt * dt * vdot), v + sign * dt * vdot
            )
            ends.append(robot.G_vel.copy())
        np.testing.assert_allclose((ends[0] - ends[1]) / (2 * dt), predicted, atol=1e-6)


def random_state(model, rng) -> tuple[np.ndarray, np.ndarray]:
    """A Pinocchio state ``(q, v)`` with a random base pose and joint angles in [-1, 1] rad."""
    q = pin.neutral(model)
    q[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-1.0, 1.0, C.NUM_JOINTS)
    return q, rng.normal(size=22)


def test_heading_of_the_update_is_the_yaw_and_its_rotation(robot):
    """The per-tick heading the tasks read equals ``yaw()`` and ``rot_z(yaw)`` exactly."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        robot.update(*random_state(robot.model, rng))
        assert robot.heading == robot.yaw()
        np.testing.assert_array_equal(robot.Rh, rot_z(robot.yaw()))
        np.testing.assert_array_equal(robot.heading_x, rot_z(robot.yaw())[:, 0])


def vectorized_contact_quantities(robot: WheeledRobotModel) -> dict[str, np.ndarray]:
    """The contact frames, offsets, rolling Jacobians and drifts of ``robot``'s last update
    written as batched NumPy array expressions over the four wheels (the plain path that
    ``_wheel_geometry`` computes in Python floats), from the wheel frames' Pinocchio
    quantities."""
    model, data, r = robot.model, robot.data, robot.radius
    ids = robot.wheel_frames
    J6 = np.stack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in ids])
    acc0 = np.stack(
        [
            pin.getFrameClassicalAcceleration(model, data, f, pin.LOCAL_WORLD_ALIGNED).vector
            for f in ids
        ]
    )
    vel = J6 @ robot.v
    rows, cols = np.arange(4), 6 + C.WHEEL_IDS
    phi = robot.v[cols][:, None]
    a, n = robot.axle, robot.normals
    J_ang = J6[:, 3:].copy()
    J_ang[rows, :, cols] = 0.0
    w_c = vel[:, 3:] - phi * a
    a_dot = np.cross(w_c, a)
    alpha_c0 = acc0[:, 3:] - phi * a_dot
    c = np.einsum("ij,ij->i", a, n)[:, None]
    inv_s = 1.0 / np.sqrt(np.maximum(1.0 - c * c, 1e-12))
    n_perp = (n - c * a) * inv_s
    d = -r * n_perp
    t = np.cross(a, n) * inv_s
    u_dot = -np.einsum("ij,ij->i", a_dot, n)[:, None] * a - c * a_dot
    n_perp_dot = (u_dot - n_perp * np.einsum("ij,ij->i", n_perp, u_dot)[:, None]) * inv_s
    axn_dot = np.cross(a_dot, n)
    t_dot = (axn_dot - t * np.einsum("ij,ij->i", t, axn_dot)[:, None]) * inv_s
    frame = np.stack([t, np.cross(n, t), n], axis=1)
    e_dot = np.stack([t_dot, np.cross(n, t_dot), np.zeros((4, 3))], axis=1)
    skew = np.zeros((4, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -d[:, 2], d[:, 1], -d[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = d[:, 2], -d[:, 1], d[:, 0]
    J_P = J6[:, :3] - skew @ J_ang
    J_P[rows, :, cols] -= r * t
    w_P = J_P @ robot.v
    drift = acc0[:, :3] + np.cross(alpha_c0, d) + np.cross(w_c, -r * n_perp_dot)
    drift -= r * phi * t_dot
    G_drift = (frame @ drift[:, :, None])[:, :, 0] + (e_dot @ w_P[:, :, None])[:, :, 0]
    return {
        "frame": frame,
        "contact_pos": robot.hub_pos + d,
        "G": frame @ J_P,
        "G_drift": G_drift,
        "G_vel": (frame @ w_P[:, :, None])[:, :, 0],
    }


def test_contact_geometry_in_python_floats_equals_the_vectorized_expressions():
    """The per-wheel contact geometry (``_wheel_geometry``, Python floats) gives the numbers
    of the same formulas as batched NumPy expressions, with tilted per-wheel normals and
    random states; the ground-normal helpers the tasks read equal their NumPy formulas. (Its
    own model: the normals it sets stay with the model.)"""
    robot = WheeledRobotModel()
    rng = np.random.default_rng(12)
    for k in range(40):
        q, v = random_state(robot.model, rng)
        normals = np.tile([0.0, 0.0, 1.0], (4, 1)) + (0.3 * rng.normal(size=(4, 3)) if k % 4 else 0)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        robot.update(q, 3.0 * v, normals)
        for name, value in vectorized_contact_quantities(robot).items():
            np.testing.assert_allclose(getattr(robot, name), value, rtol=1e-12, atol=1e-12)
        for stance in (rng.random(4) < 0.6, np.zeros(4, dtype=bool), np.ones(4, dtype=bool)):
            n = robot.normals[stance].sum(0) if stance.any() else robot.normals.sum(0)
            np.testing.assert_allclose(robot.mean_normal(stance), n / np.linalg.norm(n), atol=1e-15)
            heights = np.einsum("ij,ij->i", robot.base_pos - robot.contact_pos, robot.normals)
            mean = heights[stance].mean() if stance.any() else heights.mean()
            assert robot.height_above_contacts(stance) == pytest.approx(mean, abs=1e-14)


@pytest.mark.parametrize("mode", ["drive", "step", "hybrid"])
def test_stacks_refilled_tick_after_tick_equal_fresh_ones(robot, mode):
    """The QP matrices rewritten in place (constant entries written once at construction, the
    sliding rows only while skidding) equal those of a freshly built stack after a tick that
    skidded with other wheels in stance, then one rolling with a wheel in swing."""
    cfg = WbcConfig(mode=mode)
    weight = pin.computeTotalMass(robot.model) * C.GRAVITY
    rng = np.random.default_rng(6)
    skidding = Reference(stance=np.array([True, False, True, True]), skid=True, recentre=True)
    skidding.slip_dir[:] = rng.normal(size=(4, 2))
    skidding.com_error[:], skidding.kp_com, skidding.pitch = (0.02, -0.01), 64.0, 0.1
    rolling = Reference(stance=np.array([True, True, False, True]), brake=True)
    rolling.swing_pos[:] = rng.normal(size=(4, 3))

    def stacks() -> list[_Stack]:  # cost (A, b, w), equalities (A, b), inequalities (C, l, u)
        terms = build_formulation(cfg, weight)
        return [_Stack(t, k) for t, k in zip(terms, (2, 1, 2), strict=True)]

    old = stacks()
    robot.update(*random_state(robot.model, rng))
    for stack in old:
        stack.fill(robot, skidding)
    robot.update(*random_state(robot.model, rng))
    for stack in old:
        stack.fill(robot, rolling)
    for stack, new in zip(old, stacks(), strict=True):
        new.fill(robot, rolling)
        np.testing.assert_array_equal(stack.M, new.M)
        for a, b in zip(stack.vecs, new.vecs, strict=True):
            np.testing.assert_array_equal(a, b)


def test_contact_frame_at_the_default_pose(robot):
    q = pin.neutral(robot.model)
    q[7:] = C.DEFAULT_JOINT_POS
    robot.update(q, np.zeros(22))
    np.testing.assert_allclose(robot.frame[:, 0], np.tile([1.0, 0, 0], (4, 1)), atol=1e-9)
    np.testing.assert_allclose(robot.contact_pos[:, 2], robot.hub_pos[:, 2] - C.WHEEL_RADIUS)
    # a spinning wheel on a still robot: the contact point slides at -r phidot along t
    v = np.zeros(22)
    v[6 + C.WHEEL_IDS] = 2.0
    robot.update(q, v)
    np.testing.assert_allclose(robot.G_vel[:, 0], -2.0 * C.WHEEL_RADIUS, atol=1e-12)


@pytest.mark.parametrize(
    "mode, command", [("drive", (0.8, 0.0, 0.0)), ("drive", (0.3, 0.0, 0.5)), ("step", (0.3, 0, 0))]
)
def test_qp_torques_match_mujoco_inverse_dynamics(scene, mode, command):
    """tau of the QP = MuJoCo's inverse dynamics for the same state, accelerations and contact
    forces (applied at the contact points through mj_jac), and the base rows balance."""
    data, inv = mujoco.MjData(scene), mujoco.MjData(scene)
    data.qpos[:] = standing_qpos(scene)
    mujoco.mj_forward(scene, data)
    ctl = WholeBodyController(WbcConfig(mode=mode, latency=0.0))  # the QP on the state measured
    ctl.reset(robot_state(scene, data))
    flags = scene.opt.disableflags
    checked = 0
    for k in range(300):
        state = robot_state(scene, data)
        cmd = ctl.act(state, np.asarray(command))
        if k % 29 == 28:
            inv.qpos[:] = data.qpos
            inv.qvel[:] = np.concatenate([state.base_lin_vel, state.gyro, state.dq])
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, state.quat)
            R = R.reshape(3, 3)
            v_b = R.T @ state.base_lin_vel
            inv.qacc[:] = ctl.vdot
            inv.qacc[:3] = R @ (ctl.vdot[:3] + np.cross(state.gyro, v_b))  # local -> world
            scene.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
            mujoco.mj_inverse(scene, inv)  # M qacc + bias - passive (joint damping)
            scene.opt.disableflags = flags
            generalized = inv.qfrc_inverse.copy()
            for i, body in enumerate(C.WHEEL_BODY_NAMES):
                jacp = np.zeros((3, scene.nv))
                mujoco.mj_jac(scene, inv, jacp, None, ctl.robot.contact_pos[i], scene.body(body).id)
                generalized -= jacp.T @ (ctl.robot.frame[i].T @ ctl.forces[i])
            np.testing.assert_allclose(generalized[6:], ctl.tau, atol=1e-6)
            assert np.abs(generalized[:6]).max() < 1e-4  # QP tolerance on the base rows [N, N m]
            checked += 1
        data.ctrl[:] = cmd.torque(data.qpos[7:], data.qvel[6:])
        mujoco.mj_step(scene, data)
    assert checked >= 10


def test_is_a_controller_and_needs_the_base_state(scene):
    ctl = WholeBodyController()
    assert isinstance(ctl.control_dt, float)
    _: Controller = ctl
    data = mujoco.MjData(scene)
    data.qpos[:] = standing_qpos(scene)
    mujoco.mj_forward(scene, data)
    state = robot_state(scene, data)
    blind = RobotState(**{**state.__dict__, "base_pos": None})
    with pytest.raises(ValueError, match="base_pos"):
        ctl.reset(blind)
    ctl.reset(state)
    cmd = ctl.act(state, np.zeros(3))
    assert np.all(cmd.kp == 0) and np.all(cmd.kd == 0) and cmd.is_finite()
    assert np.all(np.abs(cmd.tau) <= C.TORQUE_LIMIT)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="mode"):
        WbcConfig(mode="fly")
    with pytest.raises(ValueError, match="control_dt"):
        WbcConfig(control_dt=0.0)


# ---------------------------------------------------------------------------------------------
# closed loop on flat ground
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("speed", [0.5, 1.0])
def test_drive_tracks_speed_for_10_s(scene, speed):
    ctl, trace = drive(scene, (speed, 0.0, 0.0), RAMP + 10.0)
    after = trace.time > RAMP
    error = np.mean(np.abs(forward_speed(trace)[after] - speed))
    assert error <= 0.1, error
    assert upright(trace).min() > 0.99
    assert abs(trace.base_pos[-1, 1]) < 0.1  # straight
    assert np.abs(trace.tau).max() <= C.TORQUE_LIMIT.max() + 1e-9
    # rolling-constraint residuals in the log (contact-point velocity in the contact frame)
    log = ctl.log.arrays()
    residual = log["residual"][log["time"] > RAMP]
    rms = np.sqrt(np.mean(residual**2, axis=(0, 1)))
    assert rms[0] < 0.01, rms  # rolling slip [m/s] (MuJoCo's soft-contact creep ~0.3 %)
    assert rms[1] < 0.005, rms  # side slip
    assert rms[2] < 0.005, rms  # normal velocity
    assert ctl.retries == 0


def test_an_unconverged_solve_is_retried_cold_and_its_result_kept_only_as_a_last_resort(scene):
    """With a 1-iteration cap many warm-started solves stop at max_iter: each such tick is
    re-solved cold once, and where that does no better the warm result still drives the robot
    (finite torques inside the limits, upright)."""
    ctl, trace = drive(scene, (0.5, 0.0, 0.0), 1.0, max_iter=1)
    status = ctl.log.arrays()["status"]
    unconverged = int(np.sum(status != "PROXQP_SOLVED"))  # after the retry: a few or none
    assert ctl.retries > 10 and ctl.retries >= unconverged
    assert np.isfinite(trace.tau).all() and np.abs(trace.tau).max() <= C.TORQUE_LIMIT.max() + 1e-9
    assert upright(trace).min() > 0.95


@pytest.mark.parametrize("command", [(0.0, 0.0, 0.5), (0.5, 0.0, 0.5), (1.0, 0.0, -0.5)])
def test_drive_tracks_yaw_rate(scene, command):
    """Yaw by skid steering (the four fixed wheels slide); mean yaw-rate error <= 0.1 rad/s."""
    ctl, trace = drive(scene, command, RAMP + 4.0)
    after = trace.time > RAMP
    yaw_error = np.mean(np.abs(yaw_rate(trace)[after] - command[2]))
    speed_error = np.mean(np.abs(forward_speed(trace)[after] - command[0]))
    assert yaw_error <= 0.1, yaw_error
    assert speed_error <= 0.1, speed_error
    assert upright(trace).min() > 0.99
    assert np.mean(ctl.log.skid[-100:]) == 1.0


@pytest.mark.parametrize("force", [(20.0, 0.0), (0.0, 20.0), (0.0, -20.0), (-20.0, 0.0)])
def test_drive_keeps_standing_under_a_20_newton_push(scene, force):
    push = np.array([*force, 0.0, 0.0, 0.0, 0.0])

    def wrench_at(t: float) -> np.ndarray:
        return push if 1.0 <= t < 1.2 else np.zeros(6)

    _, trace = drive(scene, (0.0, 0.0, 0.0), 4.0, wrench_at=wrench_at)
    assert upright(trace).min() > 0.99
    assert trace.base_pos[:, 2].min() > 0.38
    assert np.linalg.norm(trace.base_lin_vel[-1]) < 0.02  # at rest again


def test_step_mode_walks_a_few_metres(scene):
    ctl, trace = drive(scene, (0.5, 0.0, 0.0), 8.0, mode="step")
    assert trace.base_pos[-1, 0] > 2.5  # m
    assert upright(trace).min() > 0.98
    assert trace.base_pos[:, 2].min() > 0.35
    log = ctl.log.arrays()
    assert not log["stance"].all()  # it stepped
    wheel_speed = np.abs(trace.dq[:, C.WHEEL_IDS])
    assert np.median(wheel_speed) < 1.0  # braked wheels: it walked, it did not roll
