"""Electrical model: current, Joule loss, regeneration, electronics load, fitting."""

from __future__ import annotations

import numpy as np
import pytest

from atros_wbc.energy import (
    DEFAULT_MOTORS,
    MotorModel,
    MotorParams,
    electrical_energy,
    fit_joule_coefficients,
    summarize,
)
from atros_wbc.robot.constants import CALF_IDS, HIP_IDS, LEG_IDS, NUM_JOINTS, WHEEL_IDS
from atros_wbc.trajectory import TrajectoryLog

# k_t N = 0.6 N m/A, alpha = R / (k_t N)^2 = 0.2 / 0.36 W/(N m)^2
SIMPLE = MotorParams(torque_constant=0.1, gear_ratio=6.0, resistance=0.2)


def simple_model(**kwargs) -> MotorModel:
    return MotorModel(hip_thigh=SIMPLE, calf=SIMPLE, wheel=SIMPLE, **kwargs)


def one_joint(tau: float, dq: float, joint: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t, q = np.zeros(NUM_JOINTS), np.zeros(NUM_JOINTS)
    t[joint], q[joint] = tau, dq
    return t, q


def test_electrical_power_is_mechanical_plus_copper_loss():
    model = simple_model()
    tau, dq = one_joint(3.0, 2.0)
    assert model.current(tau)[0] == pytest.approx(5.0)  # 3 / 0.6 A
    assert model.copper_loss(tau)[0] == pytest.approx(0.2 * 25.0)  # R I^2
    assert model.joint_electrical_power(tau, dq)[0] == pytest.approx(6.0 + 5.0)
    assert model.bus_power(tau, dq) == pytest.approx(11.0)
    # holding torque at zero speed costs Joule heat only
    hold, still = one_joint(3.0, 0.0)
    assert model.bus_power(hold, still) == pytest.approx(5.0)


def test_regeneration_clipped_by_default_or_counted_with_efficiency():
    tau, dq = one_joint(-3.0, 2.0)  # braking: -6 W mechanical, 5 W copper: -1 W electrical
    assert simple_model().joint_electrical_power(tau, dq)[0] == pytest.approx(-1.0)
    assert simple_model().bus_power(tau, dq) == 0.0
    assert simple_model(regen_efficiency=0.5).bus_power(tau, dq) == pytest.approx(-0.5)
    assert simple_model(regen_efficiency=1.0).bus_power(tau, dq) == pytest.approx(-1.0)
    # clipping is per joint: a generating joint does not offset a motoring one by default
    tau2 = np.zeros(NUM_JOINTS)
    dq2 = np.zeros(NUM_JOINTS)
    tau2[[0, 1]], dq2[[0, 1]] = [-3.0, 1.0], [2.0, 2.0]  # -1 W and 2 + 0.2/0.36 W
    p_motoring = 2.0 + 0.2 / 0.36
    assert simple_model().bus_power(tau2, dq2) == pytest.approx(p_motoring)
    assert simple_model(regen_efficiency=1.0).bus_power(tau2, dq2) == pytest.approx(p_motoring - 1)


def test_electrical_energy_of_a_log_with_electronics():
    t = np.linspace(0.0, 4.0, 201)
    tau = np.zeros((t.size, NUM_JOINTS))
    dq = np.zeros_like(tau)
    tau[:, 0], dq[:, 0] = 3.0, 2.0  # 11 W
    tau[:, 1], dq[:, 1] = -3.0, 2.0  # -1 W: 0 W without regeneration
    log = TrajectoryLog.from_arrays(t, tau=tau, dq=dq)
    model = simple_model(electronics_power=20.0)
    e = electrical_energy(log, model)
    assert e.joints[0] == pytest.approx(44.0, rel=1e-12)
    assert e.joints[1] == 0.0
    assert e.joule[1] == pytest.approx(20.0, rel=1e-12)
    assert e.electronics == pytest.approx(80.0, rel=1e-12)
    assert e.total == pytest.approx(124.0, rel=1e-12)
    pos = np.zeros((t.size, 3))
    pos[:, 0] = 0.5 * t
    log = TrajectoryLog.from_arrays(t, base_pos=pos, tau=tau, dq=dq, meta={"mass": 10.0})
    s = summarize(log, motors=model)
    assert s["energy_elec_J"] == pytest.approx(124.0, rel=1e-12)
    assert s["energy_electronics_J"] == pytest.approx(80.0, rel=1e-12)
    assert s["cot_elec"] == pytest.approx(124.0 / (10.0 * 9.81 * 2.0), rel=1e-12)
    assert s["wheel_energy_share_elec"] == 0.0  # electronics excluded from the share


def test_default_constants_and_their_derivation():
    """k_t from the back-EMF at the no-load speed and the nominal pack voltage (29.6 V, 8S),
    copper loss with the effective resistance 1.5 x 0.17 ohm (field-oriented control)."""
    k_t = np.sqrt(3.0) / 2.0 * 29.6 / (30.1 * 6.33)
    assert k_t == pytest.approx(0.1345, abs=1e-4)
    alpha = DEFAULT_MOTORS.joule_coefficient
    assert alpha[HIP_IDS] == pytest.approx(1.5 * 0.17 / (k_t * 6.33) ** 2)
    assert alpha[CALF_IDS] == pytest.approx(1.5 * 0.17 / (k_t * 6.33 * 45.43 / 23.7) ** 2)
    np.testing.assert_array_equal(alpha[WHEEL_IDS], alpha[HIP_IDS])
    # the peak torque's current and the copper loss it makes at a hip: 27.8 A, 197 W
    assert DEFAULT_MOTORS.current(np.full(NUM_JOINTS, 23.7))[0] == pytest.approx(27.8, abs=0.05)
    assert DEFAULT_MOTORS.copper_loss(np.full(NUM_JOINTS, 23.7))[0] == pytest.approx(
        0.255 * (23.7 / (k_t * 6.33)) ** 2
    )
    assert DEFAULT_MOTORS.regen_efficiency == 0.0
    assert DEFAULT_MOTORS.electronics_power == 0.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"regen_efficiency": 1.5}, "regen_efficiency"),
        ({"electronics_power": -1.0}, "electronics_power"),
    ],
)
def test_model_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        MotorModel(**kwargs)
    with pytest.raises(ValueError, match="torque_constant"):
        MotorParams(torque_constant=0.0, gear_ratio=6.0, resistance=0.1)


def test_fit_joule_coefficients_recovers_alpha_from_battery_power():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 10.0, 501)
    tau = rng.normal(scale=5.0, size=(t.size, NUM_JOINTS))
    dq = rng.normal(scale=3.0, size=(t.size, NUM_JOINTS))
    a_legs, a_wheels, p0 = 0.4, 0.7, 25.0
    p = (tau * dq).sum(1) + a_legs * (tau[:, LEG_IDS] ** 2).sum(1)
    p += a_wheels * (tau[:, WHEEL_IDS] ** 2).sum(1) + p0
    volts = np.full(t.size, 30.0)
    log = TrajectoryLog.from_arrays(
        t, tau=tau, dq=dq, battery_voltage=volts, battery_current=p / volts
    )
    fit = fit_joule_coefficients(log, electronics_power=p0)
    assert fit["legs"] == pytest.approx(a_legs, rel=1e-9)
    assert fit["wheels"] == pytest.approx(a_wheels, rel=1e-9)
    s = summarize(log, mass=10.0)
    assert s["energy_battery_J"] == pytest.approx(np.trapezoid(p, t), rel=1e-12)
    with pytest.raises(ValueError, match="battery"):
        fit_joule_coefficients(TrajectoryLog.from_arrays(t))
