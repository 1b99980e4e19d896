"""Shared fixtures: models are loaded once per session; every random draw is seeded.

Test tiers (markers registered in pyproject.toml): ``slow`` tests run in the full suite (CI,
the README's command) and not in the everyday ``pytest -m "not slow"``; ``hardware`` tests need
the hardware extra (Unitree SDK2 + cyclonedds) and skip only when it is absent. Hypothesis runs
its full 10,000 cases per property in the full suite and :data:`DEV_EXAMPLES` in the fast tier
(profile ``dev``; ``--hypothesis-profile`` overrides either).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from atros_wbc.control import RobotState
from atros_wbc.robot import constants as C
from atros_wbc.robot.model import load_mujoco_model, load_pinocchio_model

FULL_EXAMPLES = 10_000
DEV_EXAMPLES = 300
_PROFILE = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow], "derandomize": True}
settings.register_profile("ci", max_examples=FULL_EXAMPLES, **_PROFILE)
settings.register_profile("dev", max_examples=DEV_EXAMPLES, **_PROFILE)


def pytest_configure(config: pytest.Config) -> None:
    """The fast tier (a marker expression that leaves the slow tests out) samples fewer cases."""
    if config.getoption("hypothesis_profile", None):
        return
    fast = "not slow" in (config.option.markexpr or "")
    settings.load_profile("dev" if fast else "ci")


@pytest.fixture(scope="session")
def mj_model() -> mujoco.MjModel:
    """Robot-only MuJoCo model in torque mode (the file Pinocchio reads too)."""
    return load_mujoco_model(actuation="torque")


@pytest.fixture(scope="session")
def pin_model():
    return load_pinocchio_model()


def random_mujoco_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random MuJoCo ``(qpos (23,), qvel (22,))``: any base pose, joints inside their ranges."""
    qpos = np.empty(C.FLOATING_BASE_NQ + C.NUM_JOINTS)
    qpos[0:3] = rng.uniform(-2.0, 2.0, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    low = np.where(C.WHEEL_MASK, -np.pi, C.JOINT_RANGE[:, 0])
    high = np.where(C.WHEEL_MASK, np.pi, C.JOINT_RANGE[:, 1])
    qpos[7:] = rng.uniform(low, high)
    qvel = rng.normal(scale=2.0, size=C.FLOATING_BASE_NV + C.NUM_JOINTS)
    return qpos, qvel


def standing_state() -> RobotState:
    """A level, still robot at the default pose (t = 0, gravity on the accelerometer)."""
    return RobotState(
        time=0.0,
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        gyro=np.zeros(3),
        accel=np.array([0.0, 0.0, 9.81]),
        q=C.DEFAULT_JOINT_POS.copy(),
        dq=np.zeros(C.NUM_JOINTS),
        tau=np.zeros(C.NUM_JOINTS),
    )
