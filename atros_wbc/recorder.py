"""One recorder for every single-robot run: samples appended one at a time, one
:class:`~atros_wbc.trajectory.TrajectoryLog` at the end.

The single-robot simulator (:mod:`atros_wbc.sim.single`: evaluation, compare, demos, controller
tests) adds a sample after every physics step; the deployment loop (:mod:`atros_wbc.deploy.loop`)
adds one per command tick from the robot's state, simulated or real. Fields, frames and units
are those of :class:`~atros_wbc.trajectory.TrajectoryLog`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from atros_wbc.trajectory import REQUIRED_FIELDS, TrajectoryLog

_ARRAY_FIELDS: tuple[str, ...] = tuple(f for f in REQUIRED_FIELDS if f != "time")
"""The log's array fields in schema order, ``wheel_contact`` last."""


class TrajectoryRecorder:
    """Collects the samples of one run; :meth:`log` turns them into a :class:`TrajectoryLog`."""

    def __init__(self) -> None:
        self._time: list[float] = []
        self._arrays: dict[str, list[np.ndarray]] = {name: [] for name in _ARRAY_FIELDS}
        self._volts: list[float | None] = []
        self._amps: list[float | None] = []

    def __len__(self) -> int:
        return len(self._time)

    def add(
        self,
        time: float,
        base_pos: np.ndarray,
        base_quat: np.ndarray,
        base_lin_vel: np.ndarray,
        base_ang_vel: np.ndarray,
        q: np.ndarray,
        dq: np.ndarray,
        tau: np.ndarray,
        command: np.ndarray,
        wheel_contact: np.ndarray,
        battery_voltage: float | None = None,
        battery_current: float | None = None,
    ) -> None:
        """Append one sample (the arrays are copied): ``time`` [s], ``base_pos (3,)`` [m,
        world], ``base_quat (4,)`` (w, x, y, z), ``base_lin_vel (3,)`` [m/s, world frame],
        ``base_ang_vel (3,)`` [rad/s, base frame], ``q``, ``dq``, ``tau (16,)`` [rad, rad/s,
        N m, model order], ``command (3,)`` (vx, vy [m/s], yaw rate [rad/s], base frame),
        ``wheel_contact (4,)`` bool (FR, FL, RR, RL), battery [V], [A] where the robot reports
        them."""
        self._time.append(float(time))
        values = (base_pos, base_quat, base_lin_vel, base_ang_vel, q, dq, tau, command)
        for name, value in zip(_ARRAY_FIELDS[:-1], values, strict=True):
            self._arrays[name].append(np.array(value, dtype=float))
        self._arrays["wheel_contact"].append(np.array(wheel_contact, dtype=bool))
        self._volts.append(battery_voltage)
        self._amps.append(battery_current)

    def log(self, meta: dict[str, Any], unit_quat: bool = False) -> TrajectoryLog:
        """The :class:`TrajectoryLog` of the samples so far, with ``meta``. ``unit_quat``
        renormalizes the quaternions (a robot's float32 IMU, a noisy simulated one). The
        battery columns exist when any sample had a reading (NaN where one had none)."""
        columns = {name: np.array(values) for name, values in self._arrays.items()}
        if unit_quat:
            quat = np.array(self._arrays["base_quat"], dtype=float)
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
            columns["base_quat"] = quat
        battery = any(v is not None for v in self._volts)

        def series(values: list[float | None]) -> np.ndarray | None:
            return np.array([np.nan if v is None else v for v in values]) if battery else None

        return TrajectoryLog(
            time=np.array(self._time),
            **columns,
            battery_voltage=series(self._volts),
            battery_current=series(self._amps),
            meta=meta,
        )
