"""MuJoCo and Pinocchio agree on the same MJCF once states are converted (24 random states)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from atros_wbc.robot import constants as C
from atros_wbc.robot.model import wheel_positions_base
from atros_wbc.robot.state import (
    mujoco_to_pinocchio,
    pinocchio_to_mujoco,
    quat_rotate,
    quat_rotate_inverse,
)

from ..conftest import random_mujoco_state

NUM_STATES = 24
RTOL = 1e-6


def assert_close(actual, expected, scale=1.0):
    """Relative agreement with an absolute floor proportional to the quantity's scale."""
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale)


def velocity_map(qpos: np.ndarray) -> np.ndarray:
    """``T (22, 22)`` with ``v_pinocchio = T qvel_mujoco``."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, qpos[3:7])
    T = np.eye(22)
    T[0:3, 0:3] = rot.reshape(3, 3).T
    return T


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(2024)
    return [random_mujoco_state(rng) for _ in range(NUM_STATES)]


@pytest.fixture(scope="module")
def pair(mj_model, pin_model):
    return mj_model, mujoco.MjData(mj_model), pin_model, pin_model.createData()


def _forward(pair, qpos, qvel):
    model, data, pmodel, pdata = pair
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    q, v = mujoco_to_pinocchio(qpos, qvel)
    pin.forwardKinematics(pmodel, pdata, q, v)
    pin.updateFramePlacements(pmodel, pdata)
    return q, v


def test_state_conversion_round_trips(states):
    qpos = np.stack([s[0] for s in states])
    qvel = np.stack([s[1] for s in states])
    q, v = mujoco_to_pinocchio(qpos, qvel)
    np.testing.assert_array_equal(q[:, 6], qpos[:, 3])  # w moves last
    back_qpos, back_qvel = pinocchio_to_mujoco(q, v)
    np.testing.assert_allclose(back_qpos, qpos, atol=1e-14)
    np.testing.assert_allclose(back_qvel, qvel, atol=1e-12)


def test_quaternion_rotation_matches_mujoco(states):
    rng = np.random.default_rng(5)
    for qpos, _ in states:
        vec = rng.normal(size=3)
        expected = np.zeros(3)
        mujoco.mju_rotVecQuat(expected, vec, qpos[3:7])
        np.testing.assert_allclose(quat_rotate(qpos[3:7], vec), expected, atol=1e-12)
        np.testing.assert_allclose(quat_rotate_inverse(qpos[3:7], expected), vec, atol=1e-12)


def test_single_vector_rotation_equals_the_batched_path_to_the_bit():
    """One float64 vector (the controllers' per-tick path, in Python floats) rotates exactly as
    the same vector in a batch of one (the array path)."""
    rng = np.random.default_rng(9)
    for _ in range(500):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        vec = rng.normal(size=3) * rng.choice([1e-3, 1.0, 1e3])
        for rotate in (quat_rotate, quat_rotate_inverse):
            one = rotate(quat, vec)
            assert one.shape == (3,) and one.dtype == np.float64
            np.testing.assert_array_equal(one, rotate(quat[None], vec[None])[0], strict=True)
    qpos = rng.normal(size=C.FLOATING_BASE_NQ + C.NUM_JOINTS)
    qvel = rng.normal(size=C.FLOATING_BASE_NV + C.NUM_JOINTS)
    q, v = mujoco_to_pinocchio(qpos, qvel)
    qb, vb = mujoco_to_pinocchio(qpos[None], qvel[None])
    np.testing.assert_array_equal(q, qb[0])
    np.testing.assert_array_equal(v, vb[0])


def test_total_mass(mj_model, pin_model):
    assert_close(pin.computeTotalMass(pin_model), mujoco.mj_getTotalmass(mj_model))


def test_centre_of_mass(pair, states):
    model, data, pmodel, pdata = pair
    base = model.body(C.BASE_BODY_NAME).id
    for qpos, qvel in states:
        q, _ = _forward(pair, qpos, qvel)
        assert_close(pin.centerOfMass(pmodel, pdata, q), data.subtree_com[base], scale=1.0)


def test_kinetic_energy_of_the_same_motion(pair, states):
    model, data, pmodel, pdata = pair
    mass_matrix = np.zeros((model.nv, model.nv))
    for qpos, qvel in states:
        q, v = _forward(pair, qpos, qvel)
        mujoco.mj_fullM(model, data, mass_matrix)
        kinetic_mujoco = 0.5 * qvel @ mass_matrix @ qvel
        kinetic_pin = pin.computeKineticEnergy(pmodel, pdata, q, v)
        assert kinetic_mujoco > 1.0
        assert_close(kinetic_pin, kinetic_mujoco)


def test_gravity_torques(pair, states):
    model, data, pmodel, pdata = pair
    for qpos, _ in states:
        q, _ = _forward(pair, qpos, np.zeros(model.nv))
        gravity_pin = pin.computeGeneralizedGravity(pmodel, pdata, q)
        # generalized forces map with the transpose of the velocity map
        gravity_in_mujoco_coords = velocity_map(qpos).T @ gravity_pin
        assert_close(gravity_in_mujoco_coords, data.qfrc_bias, scale=C.GRAVITY * 19.5)


def test_wheel_centre_positions_and_jacobians(pair, states):
    model, data, pmodel, pdata = pair
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    for qpos, qvel in states:
        q, _ = _forward(pair, qpos, qvel)
        pin.computeJointJacobians(pmodel, pdata, q)
        T = velocity_map(qpos)
        for name in C.WHEEL_BODY_NAMES:
            fid = pmodel.getFrameId(name)
            assert_close(pdata.oMf[fid].translation, data.body(name).xpos, scale=1.0)
            mujoco.mj_jacBody(model, data, jacp, jacr, model.body(name).id)
            jac = pin.getFrameJacobian(pmodel, pdata, fid, pin.LOCAL_WORLD_ALIGNED)
            assert_close(jac[:3] @ T, jacp, scale=1.0)
            assert_close(jac[3:] @ T, jacr, scale=1.0)
            # the same motion gives the same wheel-centre velocity
            assert_close(jac[:3] @ (T @ qvel), jacp @ qvel, scale=10.0)


def test_trunk_frame_wheel_centres_match_pinocchio(pair, states):
    """``wheel_positions_base`` (the log analysis' kinematics) against Pinocchio's placements
    expressed in the base frame: ``R^T (p_wheel - p_base)``."""
    _, _, pmodel, pdata = pair
    base = pmodel.getFrameId(C.BASE_BODY_NAME)
    joints = np.stack([qpos[C.FLOATING_BASE_NQ :] for qpos, _ in states])
    ours = wheel_positions_base(joints)
    for k, (qpos, qvel) in enumerate(states):
        _forward(pair, qpos, qvel)
        frame = pdata.oMf[base]
        for w, name in enumerate(C.WHEEL_BODY_NAMES):
            p = pdata.oMf[pmodel.getFrameId(name)].translation
            assert_close(ours[k, w], frame.rotation.T @ (p - frame.translation))


def test_quat_to_rpy_inverts_the_zyx_composition():
    from atros_wbc.robot.state import quat_to_rpy, yaw_of

    rng = np.random.default_rng(5)
    rpy = rng.uniform([-1.5, -1.5, -3.1], [1.5, 1.5, 3.1], (20, 3))

    def axis(angle, k):  # quaternion (w, x, y, z) of a rotation about axis k
        q = np.zeros((len(angle), 4))
        q[:, 0], q[:, 1 + k] = np.cos(angle / 2), np.sin(angle / 2)
        return q

    def mul(a, b):
        w1, x1, y1, z1 = a.T
        w2, x2, y2, z2 = b.T
        w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
        return np.stack([w, x, y, z], axis=1)

    quat = mul(mul(axis(rpy[:, 2], 2), axis(rpy[:, 1], 1)), axis(rpy[:, 0], 0))
    np.testing.assert_allclose(quat_to_rpy(quat), rpy, atol=1e-9)
    np.testing.assert_allclose(yaw_of(quat), rpy[:, 2], atol=1e-9)
