"""Electrical power estimate from joint torques and speeds: motor Joule losses, regeneration,
a constant electronics load, and the measured battery power where a log has it.

Model, per joint ``i`` (torque ``tau`` [N m] and speed ``dq`` [rad/s] at the joint):

    I_i      = tau_i / (k_t N)                    motor current [A]
    P_elec,i = tau_i dq_i + R I_i^2               = tau_i dq_i + alpha tau_i^2,
    alpha    = R / (k_t N)^2                      [W / (N m)^2]
    P_bus,i  = max(P_elec,i, 0) + eta * min(P_elec,i, 0)
    P_bus    = sum_i P_bus,i + P_0

``k_t`` is the motor-side torque constant [N m/A], ``N`` the gear ratio, ``R`` the effective
winding resistance [ohm] defined by ``copper loss = R I^2`` (for a three-phase motor under
amplitude-invariant field-oriented control with ``I`` the q-axis current, ``R = 1.5 R_phase``),
``eta`` the regeneration efficiency in [0, 1] and ``P_0`` the electronics load [W]. Only
``alpha`` enters the energy; ``k_t`` and ``N`` separately only give the current. Friction and
inverter losses are not modelled.

Default constants (see ``docs/energy.md``), one definition in :mod:`atros_wbc.robot.constants`
shared with the motors' torque-speed envelope (:func:`atros_wbc.robot.actuation.torque_limits`).
No Go2W torque constant or resistance is published (``../shared/reference/wbc_safety_energy.md``
section 4, ``go2w_model.md`` section 11), so these are estimates, good to perhaps a factor of two
in ``alpha``:

* gear ratio 6.33 for hip, thigh and wheel: the GO-M8010-6 actuator's public reduction;
* calf: the same motor with the knee's extra linkage reduction, taken as the ratio of the knee to
  the hip limits in :mod:`atros_wbc.robot.constants` (45.43 / 23.7 = 30.1 / 15.70 = 1.917), so
  ``N = 6.33 * 1.917 = 12.13``;
* ``k_t = 0.1345`` N m/A: the back-EMF at the no-load speed, ``k_t = (sqrt(3)/2) V_bus /
  omega_rotor,max`` with the pack's nominal 29.6 V (8 Li-ion cells; 28-33.6 V) and
  ``30.1 rad/s * 6.33 = 190.5 rad/s`` at the rotor; the peak torque ``23.7 / 6.33 = 3.74 N m``
  then takes 27.8 A;
* ``R = 1.5 * 0.17 = 0.255`` ohm effective: an 80 mm-class outrunner of this size (the MIT Mini
  Cheetah / CubeMars AK80 class) has a phase resistance near 0.17 ohm, and the copper loss of
  the q-axis current under field-oriented control is ``1.5 R_phase I^2``. With these ``alpha``
  is 0.352 W/(N m)^2 at hip, thigh and wheel and 0.096 at the calf;
* wheels: the hub motors have the hip motor's ratings (23.7 N m, 30.1 rad/s), so the same motor;
* ``eta = 0`` (no regeneration, clipped per joint): an upper bound on the consumption that does
  not depend on unknowns: whether the BMS accepts charge, the drivers' regeneration efficiency,
  and how much of one joint's braking power another joint consumes on the shared bus at the
  same instant. It is also the assumption of the positive-work mechanical CoT, so the two agree
  in spirit;
* ``P_0 = 0`` W: actuators only, so controllers are compared on what they command. The onboard
  computer and boards draw a roughly constant load (tens of W, no verified figure); setting it
  adds ``P_0 / (m g v)`` to every electrical CoT.

With hardware logs, fit ``alpha`` per group from the battery power
(:func:`fit_joule_coefficients`) instead of trusting these numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from atros_wbc.arrays import constant, is_tensor, namespace
from atros_wbc.energy.metrics import integrate, joint_power
from atros_wbc.robot.constants import (
    CALF_IDS,
    GEAR_RATIO,
    HIP_IDS,
    LEG_IDS,
    MOTOR_RESISTANCE,
    MOTOR_TORQUE_CONSTANT,
    NUM_JOINTS,
    WHEEL_IDS,
)
from atros_wbc.trajectory import TrajectoryLog


@dataclass(frozen=True)
class MotorParams:
    """Electrical constants of one actuator type.

    Attributes:
        torque_constant: motor-side torque constant ``k_t`` [N m/A].
        gear_ratio: reduction ``N`` from rotor to joint [-].
        resistance: effective winding resistance ``R`` [ohm], copper loss ``R I^2``.
        name: what the numbers describe.
    """

    torque_constant: float
    gear_ratio: float
    resistance: float
    name: str = ""

    def __post_init__(self) -> None:
        for name in ("torque_constant", "gear_ratio"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"MotorParams.{name}: must be positive, got {value!r}")
        if not (np.isfinite(self.resistance) and self.resistance >= 0.0):
            raise ValueError(f"MotorParams.resistance: must be >= 0, got {self.resistance!r}")

    @property
    def joint_torque_constant(self) -> float:
        """Torque per ampere at the joint ``k_t N`` [N m/A]."""
        return self.torque_constant * self.gear_ratio

    @property
    def joule_coefficient(self) -> float:
        """``alpha = R / (k_t N)^2`` [W/(N m)^2]: copper loss per squared joint torque."""
        return self.resistance / self.joint_torque_constant**2


HIP_THIGH_MOTOR = MotorParams(
    torque_constant=MOTOR_TORQUE_CONSTANT,
    gear_ratio=float(GEAR_RATIO[HIP_IDS[0]]),
    resistance=MOTOR_RESISTANCE,
    name="GO-M8010-6 (hip, thigh), estimated",
)
CALF_MOTOR = MotorParams(
    torque_constant=MOTOR_TORQUE_CONSTANT,
    gear_ratio=float(GEAR_RATIO[CALF_IDS[0]]),
    resistance=MOTOR_RESISTANCE,
    name="GO-M8010-6 with knee linkage (calf), estimated",
)
WHEEL_MOTOR = MotorParams(
    torque_constant=MOTOR_TORQUE_CONSTANT,
    gear_ratio=float(GEAR_RATIO[WHEEL_IDS[0]]),
    resistance=MOTOR_RESISTANCE,
    name="wheel hub motor, hip ratings, estimated",
)


@dataclass(frozen=True)
class MotorModel:
    """Electrical model of the 16 actuators (module docstring for the equations).

    Attributes:
        hip_thigh, calf, wheel: constants of each actuator type.
        regen_efficiency: ``eta`` in [0, 1], the share of a joint's negative electrical power
            returned to the bus; 0 clips each joint's power at 0 (no regeneration).
        electronics_power: constant electronics load ``P_0`` [W] added to the bus power.
    """

    hip_thigh: MotorParams = field(default_factory=lambda: HIP_THIGH_MOTOR)
    calf: MotorParams = field(default_factory=lambda: CALF_MOTOR)
    wheel: MotorParams = field(default_factory=lambda: WHEEL_MOTOR)
    regen_efficiency: float = 0.0
    electronics_power: float = 0.0

    def __post_init__(self) -> None:
        for name in ("hip_thigh", "calf", "wheel"):
            if not isinstance(getattr(self, name), MotorParams):
                raise ValueError(f"MotorModel.{name}: expected MotorParams")
        if not 0.0 <= self.regen_efficiency <= 1.0:
            raise ValueError(
                f"MotorModel.regen_efficiency: must be in [0, 1], got {self.regen_efficiency!r}"
            )
        if not (np.isfinite(self.electronics_power) and self.electronics_power >= 0.0):
            raise ValueError(
                f"MotorModel.electronics_power: must be >= 0 W, got {self.electronics_power!r}"
            )

    def params_per_joint(self) -> tuple[MotorParams, ...]:
        """The :class:`MotorParams` of each joint, model order (16)."""
        params = [self.hip_thigh] * NUM_JOINTS
        for i in CALF_IDS:
            params[i] = self.calf
        for i in WHEEL_IDS:
            params[i] = self.wheel
        return tuple(params)

    @property
    def joint_torque_constant(self) -> np.ndarray:
        """``k_t N`` per joint ``(16,)`` [N m/A]."""
        return np.array([p.joint_torque_constant for p in self.params_per_joint()])

    @cached_property
    def joule_coefficient(self) -> np.ndarray:
        """``alpha = R / (k_t N)^2`` per joint ``(16,)`` [W/(N m)^2] (read-only)."""
        alpha = np.array([p.joule_coefficient for p in self.params_per_joint()])
        alpha.setflags(write=False)
        return alpha

    def current(self, tau: np.ndarray) -> np.ndarray:
        """Motor current ``I = tau / (k_t N)`` [A] of joint torques ``tau (..., 16)`` [N m]."""
        return np.asarray(tau, dtype=float) / self.joint_torque_constant

    def copper_loss(self, tau: np.ndarray) -> np.ndarray:
        """Joule loss ``R I^2 = alpha tau^2`` [W] per joint, ``tau (..., 16)`` [N m] (a NumPy
        array, or a torch tensor on its device)."""
        tau = tau if is_tensor(tau) else np.asarray(tau, dtype=float)
        return constant(self.joule_coefficient, tau) * tau**2

    def joint_electrical_power(self, tau: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Signed electrical power ``tau dq + R I^2`` [W] per joint ``(..., 16)``; negative
        while a joint generates."""
        return joint_power(tau, dq) + self.copper_loss(tau)

    def joint_bus_power(self, tau: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Power drawn from the bus per joint [W] ``(..., 16)``: the electrical power with
        generation scaled by ``regen_efficiency`` (0: clipped at 0)."""
        p = self.joint_electrical_power(tau, dq)
        xp = namespace(p)
        return xp.maximum(p, 0.0) + self.regen_efficiency * xp.minimum(p, 0.0)

    def bus_power(self, tau: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Total electrical power [W] ``(...,)``: all joints' bus power plus the electronics."""
        return self.joint_bus_power(tau, dq).sum(axis=-1) + self.electronics_power


DEFAULT_MOTORS = MotorModel()
"""The documented default constants: no regeneration, no electronics load."""


@dataclass(frozen=True)
class ElectricalEnergy:
    """Electrical energy of a run [J].

    Attributes:
        joints: per-joint bus energy ``(16,)`` (after the regeneration rule).
        joule: per-joint copper loss ``(16,)``, included in ``joints``.
        electronics: the electronics load ``P_0 * duration``.
    """

    joints: np.ndarray
    joule: np.ndarray
    electronics: float

    @property
    def total(self) -> float:
        """Actuators plus electronics [J]."""
        return float(self.joints.sum()) + self.electronics


def electrical_power(log: TrajectoryLog, motors: MotorModel | None = None) -> np.ndarray:
    """Per-joint bus power ``(T, 16)`` [W] of a log (electronics excluded)."""
    motors = DEFAULT_MOTORS if motors is None else motors
    return motors.joint_bus_power(log.tau, log.dq)


def electrical_energy(
    log: TrajectoryLog, motors: MotorModel | None = None, mask: np.ndarray | None = None
) -> ElectricalEnergy:
    """Electrical energy [J] of a log (or of the samples of ``mask (T,)``), trapezoid rule."""
    motors = DEFAULT_MOTORS if motors is None else motors
    weights_total = integrate(log.time, np.ones(len(log)), mask)
    return ElectricalEnergy(
        joints=integrate(log.time, motors.joint_bus_power(log.tau, log.dq), mask),
        joule=integrate(log.time, motors.copper_loss(log.tau), mask),
        electronics=float(motors.electronics_power * weights_total),
    )


def battery_power(log: TrajectoryLog) -> np.ndarray | None:
    """Measured battery power ``V I`` ``(T,)`` [W] (positive when discharging), or ``None``
    when the log has no battery fields."""
    if not log.has_battery:
        return None
    return log.battery_voltage * log.battery_current


def fit_joule_coefficients(log: TrajectoryLog, electronics_power: float = 0.0) -> dict[str, float]:
    """Fit ``alpha`` [W/(N m)^2] for the legs and the wheels from a log's battery power.

    Least squares over the samples with finite battery data of
    ``V I - P_0 - sum_i tau_i dq_i = alpha_legs sum_legs tau^2 + alpha_wheels sum_wheels tau^2``:
    the battery sees the net mechanical power of the shared bus plus the copper losses.
    Use the result as ``MotorParams(resistance=alpha * (k_t N)^2, ...)``.
    """
    p_batt = battery_power(log)
    if p_batt is None:
        raise ValueError("fit_joule_coefficients: the log has no battery_voltage/current")
    ok = np.isfinite(p_batt)
    tau2 = log.tau[ok] ** 2
    A = np.stack([tau2[:, LEG_IDS].sum(axis=1), tau2[:, WHEEL_IDS].sum(axis=1)], axis=1)
    b = p_batt[ok] - electronics_power - joint_power(log.tau[ok], log.dq[ok]).sum(axis=1)
    if A.shape[0] < 2 or np.linalg.matrix_rank(A) < 2:
        raise ValueError("fit_joule_coefficients: need leg and wheel torques that vary")
    (alpha_legs, alpha_wheels), *_ = np.linalg.lstsq(A, b, rcond=None)
    return {"legs": float(alpha_legs), "wheels": float(alpha_wheels)}
