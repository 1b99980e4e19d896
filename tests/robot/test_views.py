"""The named state views address the robot's own joints in MuJoCo's qpos / qvel."""

from __future__ import annotations

import mujoco
import numpy as np

from atros_wbc.robot import constants as C
from atros_wbc.robot import views as V
from tests.conftest import random_mujoco_state


def test_views_are_the_joints_addresses_in_the_compiled_model(mj_model: mujoco.MjModel) -> None:
    kinds = list(mj_model.jnt_type)
    free = kinds.index(mujoco.mjtJoint.mjJNT_FREE)
    assert mj_model.jnt_qposadr[free] == V.BASE_POS.start and mj_model.jnt_dofadr[free] == 0
    qpos_adr = [mj_model.joint(name).qposadr[0] for name in C.JOINT_NAMES]
    dof_adr = [mj_model.joint(name).dofadr[0] for name in C.JOINT_NAMES]
    assert qpos_adr == list(range(mj_model.nq))[V.JOINT_POS]
    assert dof_adr == list(range(mj_model.nv))[V.JOINT_VEL]
    assert V.BASE_QUAT == slice(3, 7) and V.BASE_ANG_VEL == slice(3, 6)


def test_views_write_through_and_keep_batch_axes(mj_model: mujoco.MjModel) -> None:
    data = mujoco.MjData(mj_model)
    V.joint_pos(data.qpos)[C.LEG_IDS] = 0.3
    V.base_xy(data.qpos)[:] = (1.0, -2.0)
    assert np.all(data.qpos[7 + C.LEG_IDS] == 0.3) and tuple(data.qpos[0:2]) == (1.0, -2.0)
    batch = np.zeros((5, 2, mj_model.nq))
    assert V.joint_pos(batch).shape == (5, 2, C.NUM_JOINTS)
    assert V.base_ang_vel(np.zeros((4, mj_model.nv))).shape == (4, 3)


def test_set_pose_round_trips_a_state() -> None:
    rng = np.random.default_rng(3)
    qpos, qvel = random_mujoco_state(rng)
    out = V.set_pose(np.zeros_like(qpos), V.base_pos(qpos), V.base_quat(qpos), V.joint_pos(qpos))
    np.testing.assert_array_equal(out, qpos)
    np.testing.assert_array_equal(
        np.concatenate([V.base_lin_vel(qvel), V.base_ang_vel(qvel), V.joint_vel(qvel)]), qvel
    )
