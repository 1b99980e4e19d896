"""Physical behaviour of the model on flat ground: standing, rolling, skid steering, torque
limits."""

from __future__ import annotations

import numpy as np
import pytest

from atros_wbc.robot import constants as C
from atros_wbc.robot.model import wheel_positions_base
from atros_wbc.robot.state import quat_rotate_inverse, yaw_of
from atros_wbc.sim.runs import stand_then_roll

STAND_S, ROLL_S, WHEEL_SPEED = 5.0, 4.0, 5.0


@pytest.fixture(scope="module")
def trace():
    return stand_then_roll(stand_s=STAND_S, roll_s=ROLL_S, wheel_speed=WHEEL_SPEED)


def test_stands_for_5_s_without_drifting_or_falling(trace):
    stand = trace.time <= STAND_S
    settled = stand & (trace.time >= 1.0)
    z = trace.base_pos[stand, 2]
    assert 0.38 <= z[-1] <= 0.45, f"standing base height {z[-1]:.3f} m"
    assert np.ptp(trace.base_pos[settled, 2]) < 2e-3  # no sinking once settled
    xy = trace.base_pos[stand, :2]
    assert np.linalg.norm(xy[-1] - xy[0]) < 0.05  # initial settle only
    assert np.linalg.norm(trace.base_pos[settled, :2][-1] - trace.base_pos[settled, :2][0]) < 5e-3
    up = quat_rotate_inverse(trace.base_quat[stand], np.array([0.0, 0.0, 1.0]))
    assert np.degrees(np.arccos(up[:, 2].min())) < 3.0  # never tilts past 3 degrees


def test_rolls_forward_at_wheel_radius_times_wheel_speed(trace):
    steady = trace.time > STAND_S + ROLL_S - 2.0
    speed = trace.base_lin_vel[steady, 0].mean()
    nominal = C.WHEEL_RADIUS * WHEEL_SPEED  # 0.43 m/s
    assert abs(speed - nominal) <= 0.10 * nominal, f"speed {speed:.3f} m/s vs {nominal:.3f}"
    # and the wheels roll without slipping: base speed = r x measured wheel spin
    wheel_spin = trace.dq[steady][:, C.WHEEL_IDS].mean()
    assert abs(speed - C.WHEEL_RADIUS * wheel_spin) <= 0.02 * speed
    assert abs(trace.base_lin_vel[steady, 1].mean()) < 0.01  # straight line
    assert trace.base_pos[-1, 2] > 0.38  # still standing while rolling


def test_applied_torques_never_exceed_limits(trace):
    assert np.all(np.abs(trace.tau) <= C.TORQUE_LIMIT + 1e-9)
    assert np.all(np.isfinite(trace.tau))


def test_skid_steering_turns_with_the_wheel_speed_difference_and_slips_heavily():
    """Default pose with standing gains, right wheels forward and left wheels backward at +-w:
    the robot yaws left, faster for a larger difference, far below the no-slip rate r w / b, and
    hardly at all for a small difference. Its wheels are as far from the centre along x as
    across (a ~ b ~ 0.19 m): the sideways friction a yaw drags the wheels against is about the
    moment the wheel forces can apply, so the wheels must spin to turn it (docs/training-log.md,
    "Turning")."""
    sign = np.array([1.0 if leg.endswith("R") else -1.0 for leg in C.LEGS])  # right: forward
    speeds = np.array([0.0, 2.5, 5.0, 10.0])  # rad/s, each side
    yaw = []
    for w in speeds:
        trace = stand_then_roll(stand_s=1.0, roll_s=3.0, wheel_speed=w * sign)
        assert trace.base_pos[:, 2].min() > 0.35  # standing throughout
        steady = trace.time > 2.0
        heading = np.unwrap(yaw_of(trace.base_quat[steady]))
        yaw.append((heading[-1] - heading[0]) / (trace.time[steady][-1] - trace.time[steady][0]))
    yaw = np.array(yaw)
    wheels = wheel_positions_base(C.DEFAULT_JOINT_POS[None])[0]
    a, b = np.abs(wheels[:, 0]).mean(), np.abs(wheels[:, 1]).mean()
    assert 0.9 < a / b < 1.2
    no_slip = C.WHEEL_RADIUS * speeds / b  # rad/s
    assert abs(yaw[0]) < 0.01
    assert np.all(np.diff(yaw) > 0.0), f"yaw rates {yaw} rad/s"
    assert yaw[1] < 0.05 * no_slip[1], f"{yaw[1]:.3f} rad/s at +-{speeds[1]} rad/s"  # dead band
    assert 1.0 < yaw[3] < 0.5 * no_slip[3], f"{yaw[3]:.3f} rad/s vs no-slip {no_slip[3]:.2f}"
