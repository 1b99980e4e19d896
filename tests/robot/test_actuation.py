"""The motors' torque-speed envelope: current-limited, then voltage-limited to the no-load
speed, from the electrical model's constants."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from atros_wbc.energy.motors import DEFAULT_MOTORS
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import NO_LOAD_SPEED, motor_torque, torque_limits

speeds = st.lists(st.floats(-60.0, 60.0), min_size=16, max_size=16).map(np.array)


def test_no_load_speed_is_the_velocity_limit_and_the_envelope_its_line():
    np.testing.assert_allclose(NO_LOAD_SPEED, C.VELOCITY_LIMIT, rtol=2e-4)
    lo, hi = torque_limits(np.zeros(16))
    np.testing.assert_array_equal(hi, C.TORQUE_LIMIT)  # standstill: current-limited
    np.testing.assert_array_equal(lo, -C.TORQUE_LIMIT)
    lo, hi = torque_limits(NO_LOAD_SPEED)
    np.testing.assert_allclose(hi, 0.0, atol=1e-12)  # no motoring torque at the no-load speed
    np.testing.assert_array_equal(lo, -C.TORQUE_LIMIT)  # braking stays current-limited
    wheel = C.WHEEL_IDS[0]
    _, hi = torque_limits(np.full(16, 23.3))  # rad/s: a wheel at 2 m/s
    assert hi[wheel] == pytest.approx(19.34, abs=0.01)


def test_the_envelope_is_the_voltage_limit_of_the_electrical_model():
    """Above the knee the envelope's torque draws exactly the drive voltage:
    R I + k_t N dq = V with I = tau / (k_t N)."""
    dq = np.full(16, 0.9) * NO_LOAD_SPEED
    _, hi = torque_limits(dq)
    current = DEFAULT_MOTORS.current(hi)
    voltage = C.MOTOR_RESISTANCE * current + C.JOINT_TORQUE_CONSTANT * dq
    np.testing.assert_allclose(voltage, C.MOTOR_VOLTAGE, rtol=1e-12)


@given(speeds)
def test_envelope_is_ordered_bounded_and_monotone(dq):
    lo, hi = torque_limits(dq)
    assert np.all(lo <= hi)
    assert np.all(np.abs(lo) <= C.TORQUE_LIMIT) and np.all(np.abs(hi) <= C.TORQUE_LIMIT)
    lo2, hi2 = torque_limits(dq + 1.0)
    assert np.all(hi2 <= hi) and np.all(lo2 <= lo)  # faster forwards: less to push, more to brake
    np.testing.assert_allclose(torque_limits(-dq)[0], -hi, atol=1e-12)  # symmetric in sign


def test_motor_torque_clips_at_the_envelope_and_tensors_agree():
    rng = np.random.default_rng(0)
    q, dq = rng.normal(size=16), rng.uniform(-35.0, 35.0, 16)
    tau = motor_torque(q, dq, q + 5.0, dq + 100.0, 25.0, 0.5)
    lo, hi = torque_limits(dq)
    np.testing.assert_array_equal(tau, hi)  # every joint asks for more than the envelope has
    lo_t, hi_t = torque_limits(torch.from_numpy(dq))
    np.testing.assert_allclose(hi_t.numpy(), hi, rtol=1e-15)
    np.testing.assert_allclose(lo_t.numpy(), lo, rtol=1e-15)


def test_the_numpy_envelope_equals_clipping():
    """``torque_limits`` on NumPy arrays (``np.minimum``/``np.maximum``) gives exactly
    ``np.clip`` of the stall lines, beyond the no-load speed and at zero speed too."""
    rng = np.random.default_rng(5)
    dq = np.concatenate([rng.uniform(-1.5, 1.5, (50, 16)) * NO_LOAD_SPEED, np.zeros((1, 16))])
    x = dq / NO_LOAD_SPEED
    limit = C.TORQUE_LIMIT
    lo, hi = torque_limits(dq, limit)
    np.testing.assert_array_equal(hi, np.clip(C.VOLTAGE_STALL_TORQUE * (1.0 - x), -limit, limit))
    np.testing.assert_array_equal(lo, np.clip(-C.VOLTAGE_STALL_TORQUE * (1.0 + x), -limit, limit))
