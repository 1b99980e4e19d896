"""Joint trajectories for constructed logs: a stance at the default pose, and swings that
really lift a wheel (the knee flexes), so the lift/drop rule sees a step."""

from __future__ import annotations

import numpy as np

from atros_wbc.robot.constants import CALF_IDS, DEFAULT_JOINT_POS

KNEE_FLEX = -0.3
"""Extra calf angle of a swinging leg [rad]: lifts its wheel about 5 cm towards the trunk."""


def stance(T: int) -> np.ndarray:
    """``(T, 16)`` joint positions at the default pose."""
    return np.tile(DEFAULT_JOINT_POS, (T, 1))


def swing(q: np.ndarray, rows, wheel: int) -> np.ndarray:
    """Flex the knee of ``wheel`` (0-3: FR, FL, RR, RL) on ``rows`` of ``q``, in place."""
    q[rows, CALF_IDS[wheel]] += KNEE_FLEX
    return q
