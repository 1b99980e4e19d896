"""The trajectory recorder: samples in, one schema-checked TrajectoryLog out."""

from __future__ import annotations

import numpy as np

from atros_wbc.recorder import TrajectoryRecorder


def _add(rec: TrajectoryRecorder, t: float, quat: np.ndarray, **battery) -> None:
    z3, z16 = np.zeros(3), np.zeros(16)
    rec.add(t, z3, quat, z3, z3, z16, z16, z16, np.array([0.5, 0.0, 0.0]), np.ones(4, bool),
            **battery)  # fmt: skip


def test_samples_are_copied_and_battery_columns_appear_with_a_reading() -> None:
    rec = TrajectoryRecorder()
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    _add(rec, 0.0, quat)
    quat[:] = (0.0, 1.0, 0.0, 0.0)  # the recorder kept its own copy
    _add(rec, 0.1, quat, battery_voltage=28.0, battery_current=2.5)
    log = rec.log({"mass": 15.0})
    assert len(rec) == 2 and log.meta == {"mass": 15.0}
    np.testing.assert_array_equal(log.base_quat[0], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(log.battery_voltage, [np.nan, 28.0])
    assert log.wheel_contact.dtype == bool and log.command.shape == (2, 3)

    plain = TrajectoryRecorder()
    _add(plain, 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    assert plain.log({}).battery_voltage is None


def test_unit_quat_renormalizes() -> None:
    rec = TrajectoryRecorder()
    _add(rec, 0.0, np.array([1.0004, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.linalg.norm(rec.log({}, unit_quat=True).base_quat, axis=1), 1.0)
