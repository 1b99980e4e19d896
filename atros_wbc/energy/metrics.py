"""Mechanical power and work, time integration, distance, cost of transport.

**Integration rule** (used by every time integral and time fraction of this package): the
trapezoid rule on the samples. Each sample ``k`` carries the weight

    w_0 = (t_1 - t_0) / 2,   w_k = (t_{k+1} - t_{k-1}) / 2,   w_{T-1} = (t_{T-1} - t_{T-2}) / 2

[s], so ``sum(w) = duration`` and ``integral f dt = sum_k w_k f_k``. A sample's weight is the time
from the midpoint before it to the midpoint after it (clipped to the log's ends): the log is
partitioned among its samples, and the integrals over disjoint sample masks (segments) add up to
the integral over the whole log. The rule is exact for a constant integrand (constant torque at
constant speed: ``W = tau * omega * duration``) and for one that varies linearly between samples.
Nonlinear functions of the power (``|P|``, ``max(P, 0)``) are evaluated at the samples and then
integrated with the same weights.

Per-sample path length (the horizontal distance attributed to sample ``k``) follows the same
partition: half of the straight step before it plus half of the step after it [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atros_wbc.arrays import is_tensor
from atros_wbc.robot.constants import GRAVITY, LEG_IDS, WHEEL_IDS
from atros_wbc.trajectory import TrajectoryLog


def trapezoid_weights(time: np.ndarray) -> np.ndarray:
    """Trapezoid weights ``(T,)`` [s] of the sample times ``time (T,)`` [s] (module docstring).

    A single sample has weight 0 (a log of no duration)."""
    time = np.asarray(time, dtype=float)
    weights = np.zeros_like(time)
    dt = np.diff(time)
    weights[:-1] += 0.5 * dt
    weights[1:] += 0.5 * dt
    return weights


def integrate(time: np.ndarray, values: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Trapezoid integral over time of ``values (T, ...)`` [unit * s], optionally over the
    samples where ``mask (T,)`` is true (their weights; see the module docstring)."""
    weights = trapezoid_weights(time)
    if mask is not None:
        weights = weights * np.asarray(mask, dtype=bool)
    return np.tensordot(weights, np.asarray(values, dtype=float), axes=(0, 0))


def joint_power(tau: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Mechanical power of each joint ``P = tau * dq`` [W], shape of the inputs ``(T, 16)``.

    Positive when the actuator does work on the robot (motoring), negative when it absorbs
    work (braking). Torch tensors stay tensors on their device."""
    if is_tensor(tau):
        return tau * dq
    return np.asarray(tau, dtype=float) * np.asarray(dq, dtype=float)


@dataclass(frozen=True)
class Work:
    """Mechanical work of each joint [J], model order ``(16,)``.

    ``absolute = integral |tau dq| dt``, ``positive = integral max(tau dq, 0) dt``; the negative
    (absorbed) work ``integral min(tau dq, 0) dt = positive - absolute`` (<= 0).
    """

    absolute: np.ndarray
    positive: np.ndarray

    @property
    def negative(self) -> np.ndarray:
        """Absorbed work per joint [J] (<= 0)."""
        return self.positive - self.absolute

    @property
    def net(self) -> np.ndarray:
        """Net work ``integral tau dq dt`` per joint [J]."""
        return 2.0 * self.positive - self.absolute


def work(time: np.ndarray, power: np.ndarray, mask: np.ndarray | None = None) -> Work:
    """Absolute and positive-only work [J] from per-joint power ``power (T, J)`` [W] at the
    sample times ``time (T,)`` [s], optionally over the samples of ``mask (T,)``."""
    power = np.asarray(power, dtype=float)
    return Work(
        absolute=integrate(time, np.abs(power), mask),
        positive=integrate(time, np.maximum(power, 0.0), mask),
    )


def mechanical_work(log: TrajectoryLog, mask: np.ndarray | None = None) -> Work:
    """Per-joint mechanical work [J] of a log (``tau * dq``), optionally over ``mask (T,)``."""
    return work(log.time, joint_power(log.tau, log.dq), mask)


def group_totals(per_joint: np.ndarray) -> dict[str, float]:
    """Sum a per-joint quantity ``(16,)`` (model order) by group: ``legs`` (the 12 hip, thigh
    and calf joints), ``wheels`` (the 4 wheel joints) and ``total``."""
    per_joint = np.asarray(per_joint, dtype=float)
    legs = float(per_joint[LEG_IDS].sum())
    wheels = float(per_joint[WHEEL_IDS].sum())
    return {"legs": legs, "wheels": wheels, "total": legs + wheels}


def sample_path_length(base_pos: np.ndarray) -> np.ndarray:
    """Horizontal distance attributed to each sample ``(T,)`` [m] of ``base_pos (T, 3)`` [m,
    world]: half the x-y step before the sample plus half the step after it. Sums to the
    horizontal path length."""
    steps = np.linalg.norm(np.diff(np.asarray(base_pos, dtype=float)[:, :2], axis=0), axis=1)
    per_sample = np.zeros(steps.size + 1)
    per_sample[:-1] += 0.5 * steps
    per_sample[1:] += 0.5 * steps
    return per_sample


def horizontal_distance(log: TrajectoryLog, mask: np.ndarray | None = None) -> float:
    """Horizontal path length of the base [m]; over ``mask (T,)`` the sum of the samples'
    attributed lengths (:func:`sample_path_length`)."""
    per_sample = sample_path_length(log.base_pos)
    if mask is not None:
        per_sample = per_sample * np.asarray(mask, dtype=bool)
    return float(per_sample.sum())


def log_mass(log: TrajectoryLog, mass: float | None = None) -> float:
    """The robot mass [kg]: ``mass`` if given, else ``log.meta["mass"]``.

    Raises ``ValueError`` when neither is given or the mass is not positive."""
    if mass is None:
        if "mass" not in log.meta:
            raise ValueError("mass: pass mass= (kg) or set log.meta['mass']")
        mass = log.meta["mass"]
    mass = float(mass)
    if not (np.isfinite(mass) and mass > 0.0):
        raise ValueError(f"mass: must be a positive number of kg, got {mass!r}")
    return mass


def energy_per_metre(energy_J: float, distance_m: float) -> float:
    """Energy per horizontal metre ``E / d`` [J/m]; NaN when ``d <= 0`` (undefined)."""
    if not distance_m > 0.0:
        return float("nan")
    return float(energy_J) / float(distance_m)


def cost_of_transport(
    energy_J: float, mass_kg: float, distance_m: float, gravity: float = GRAVITY
) -> float:
    """Dimensionless cost of transport ``CoT = E / (m g d)``.

    ``energy_J`` [J] over the run, ``mass_kg`` [kg], ``distance_m`` [m] horizontal distance,
    ``gravity`` [m/s^2]. NaN when ``d <= 0`` (a robot that does not move has no CoT)."""
    if not mass_kg > 0.0:
        raise ValueError(f"mass_kg: must be positive, got {mass_kg!r}")
    if not distance_m > 0.0:
        return float("nan")
    return float(energy_J) / (float(mass_kg) * float(gravity) * float(distance_m))
