"""Loaders for the Go2W model: MuJoCo (robot spec, compiled model) and Pinocchio, from one MJCF.

Every loader checks the file against :mod:`atros_wbc.robot.constants` (joint order, limits,
timestep, wheel radius), so the constants and the MJCF cannot drift apart silently.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from atros_wbc.robot.actuation import ActuationMode, configure_actuators
from atros_wbc.robot.constants import (
    ACTUATOR_NAMES,
    BASE_BODY_NAME,
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NQ,
    FLOATING_BASE_NV,
    JOINT_NAMES,
    JOINT_RANGE,
    MODEL_PATH,
    NUM_JOINTS,
    PHYSICS_DT,
    POLICY_KD,
    POLICY_KP,
    TORQUE_LIMIT,
    WHEEL_BODY_NAMES,
    WHEEL_MASK,
    WHEEL_RADIUS,
)
from atros_wbc.robot.views import BASE_POS, BASE_QUAT, JOINT_POS


class ModelError(ValueError):
    """A model file is missing, malformed, or disagrees with the robot constants."""


def _checked_path(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    return path


def load_robot_spec(path: str | Path = MODEL_PATH) -> mujoco.MjSpec:
    """Parse the robot MJCF into an editable :class:`mujoco.MjSpec` (robot only, no ground)."""
    path = _checked_path(path)
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the XML parser's message
        raise ModelError(f"cannot parse model file {path}: {exc}") from exc


def compile_model(
    spec: mujoco.MjSpec,
    actuation: ActuationMode = "pd",
    kp: np.ndarray = POLICY_KP,
    kd: np.ndarray = POLICY_KD,
    source: str | Path = "<spec>",
) -> mujoco.MjModel:
    """Compile ``spec``, check it against the robot constants and configure the actuators."""
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"cannot compile model {source}: {exc}") from exc
    check_mujoco_model(model, source)
    configure_actuators(model, actuation, kp=kp, kd=kd)
    return model


def load_mujoco_model(
    path: str | Path = MODEL_PATH,
    actuation: ActuationMode = "pd",
    kp: np.ndarray = POLICY_KP,
    kd: np.ndarray = POLICY_KD,
) -> mujoco.MjModel:
    """Load the robot-only MuJoCo model (no ground) with its actuators in ``actuation`` mode."""
    return compile_model(load_robot_spec(path), actuation, kp=kp, kd=kd, source=path)


def check_mujoco_model(model: mujoco.MjModel, source: str | Path = "<model>") -> None:
    """Raise :class:`ModelError` naming the first way ``model`` disagrees with the constants."""

    def fail(problem: str) -> None:
        raise ModelError(f"model {source}: {problem}")

    free = [i for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1 or free[0] != 0 or model.body(model.jnt_bodyid[0]).name != BASE_BODY_NAME:
        fail(f"expected one free joint, the first joint, on body {BASE_BODY_NAME!r}")
    hinges = tuple(model.joint(i).name for i in range(1, model.njnt))
    if hinges != JOINT_NAMES:
        fail(f"joints {list(hinges)} differ from constants.JOINT_NAMES {list(JOINT_NAMES)}")
    nq, nv = FLOATING_BASE_NQ + NUM_JOINTS, FLOATING_BASE_NV + NUM_JOINTS
    if (model.nq, model.nv) != (nq, nv):
        fail(f"nq, nv = {model.nq}, {model.nv}; expected {nq}, {nv}")
    actuators = tuple(model.actuator(i).name for i in range(model.nu))
    if actuators != ACTUATOR_NAMES:
        fail(f"actuators {list(actuators)} differ from constants.ACTUATOR_NAMES")
    hinge_ids = np.arange(1, 1 + NUM_JOINTS)
    if not np.array_equal(model.actuator_trnid[:, 0], hinge_ids):
        fail("actuator i must drive joint JOINT_NAMES[i]")
    if abs(model.opt.timestep - PHYSICS_DT) > 1e-12:
        fail(f"timestep {model.opt.timestep} s differs from constants.PHYSICS_DT {PHYSICS_DT} s")
    limited = model.jnt_limited[hinge_ids].astype(bool)
    if not np.array_equal(limited, ~WHEEL_MASK):
        fail("leg joints must be limited and wheel joints continuous")
    ranges = model.jnt_range[hinge_ids]
    bad = np.flatnonzero(np.any(np.abs(ranges - JOINT_RANGE) > 1e-6, axis=1) & ~WHEEL_MASK)
    if bad.size:
        i = bad[0]
        fail(f"{JOINT_NAMES[i]} range {ranges[i]} differs from constants {JOINT_RANGE[i]}")
    force = model.actuator_forcerange
    if not model.actuator_forcelimited.all() or np.any(np.abs(force[:, 1] - TORQUE_LIMIT) > 1e-9):
        fail(f"actuator forceranges {force[:, 1]} differ from constants.TORQUE_LIMIT")
    if np.any(np.abs(force[:, 0] + TORQUE_LIMIT) > 1e-9):
        fail("actuator forceranges must be symmetric")
    for name in WHEEL_BODY_NAMES:
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(name).id]
        if len(geoms) != 1 or model.geom_type[geoms[0]] != mujoco.mjtGeom.mjGEOM_CYLINDER:
            fail(f"wheel body {name!r} needs exactly one cylinder geom")
        if abs(model.geom_size[geoms[0], 0] - WHEEL_RADIUS) > 1e-9:
            fail(f"wheel {name!r} radius {model.geom_size[geoms[0], 0]} != {WHEEL_RADIUS}")


def load_pinocchio_model(path: str | Path = MODEL_PATH) -> pin.Model:
    """Load the same MJCF into Pinocchio (free-flyer base from the MJCF free joint)."""
    path = _checked_path(path)
    try:
        model = pin.buildModelFromMJCF(str(path))
    except Exception as exc:
        raise ModelError(f"Pinocchio cannot parse model file {path}: {exc}") from exc
    names = tuple(model.names[2:])
    if model.nq != FLOATING_BASE_NQ + NUM_JOINTS or model.nv != FLOATING_BASE_NV + NUM_JOINTS:
        raise ModelError(
            f"Pinocchio model of {path}: nq {model.nq}, nv {model.nv}, expected 23, 22"
        )
    if names != JOINT_NAMES:
        raise ModelError(f"Pinocchio model of {path}: joints {list(names)} differ from JOINT_NAMES")
    return model


def standing_qpos(model: mujoco.MjModel, joint_pos: np.ndarray = DEFAULT_JOINT_POS) -> np.ndarray:
    """``qpos (nq,)``: base level, joints at ``joint_pos``, the lowest wheel touching z = 0.

    Assumes the robot's free joint comes first in ``qpos`` (as in the robot MJCF and scenes made
    from it) and the ground is the plane z = 0.
    """
    data = mujoco.MjData(model)
    qpos = model.qpos0.copy()
    qpos[BASE_POS] = 0.0
    qpos[BASE_QUAT] = (1.0, 0.0, 0.0, 0.0)
    qpos[JOINT_POS] = joint_pos
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    wheel_z = [data.body(name).xpos[2] for name in WHEEL_BODY_NAMES]
    qpos[BASE_POS][2] = WHEEL_RADIUS - min(wheel_z)
    return qpos


@lru_cache(maxsize=1)
def _kinematics_model() -> tuple[mujoco.MjModel, mujoco.MjData, list[int]]:
    model = load_mujoco_model()
    return model, mujoco.MjData(model), [model.body(n).id for n in WHEEL_BODY_NAMES]


def wheel_positions_base(q: np.ndarray) -> np.ndarray:
    """Wheel centres ``(T, 4, 3)`` [m] in the trunk frame (origin and axes of the base body),
    FR, FL, RR, RL, for joint positions ``q (T, 16)`` [rad] in model order (forward kinematics
    of this package's model; the wheel angles do not move the centres)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[-1] != NUM_JOINTS:
        raise ValueError(f"q: expected (T, {NUM_JOINTS}) joint positions, got {q.shape}")
    model, data, wheels = _kinematics_model()
    data.qpos[BASE_POS] = 0.0
    data.qpos[BASE_QUAT] = (1.0, 0.0, 0.0, 0.0)
    out = np.empty((q.shape[0], len(wheels), 3))
    for k, row in enumerate(q):
        data.qpos[JOINT_POS] = row
        mujoco.mj_kinematics(model, data)
        out[k] = data.xpos[wheels]
    return out
