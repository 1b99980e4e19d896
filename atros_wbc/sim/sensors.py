"""Simulation sensors: what the environment reads from MuJoCo after every physics step.

``mujoco.rollout`` returns states and sensor data only, so every per-step quantity the
observations and rewards need beyond ``qpos``/``qvel`` is a MuJoCo sensor added here (the robot
file keeps only the IMU, which the real robot has too).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from atros_wbc.arrays import is_tensor
from atros_wbc.robot.constants import ACTUATOR_NAMES, BASE_BODY_NAME, LEGS, WHEEL_BODY_NAMES

COLLISION_BODIES: tuple[str, ...] = (
    BASE_BODY_NAME,
    *(f"{leg}_{kind}" for leg in LEGS for kind in ("hip", "thigh", "calf")),
)
"""Bodies whose ground contact counts as a collision (index 0, the trunk, as a fall)."""

_CONTACT_FOUND = 1 << 0
_CONTACT_FORCE = 1 << 1
_REDUCE_NETFORCE = 3


def add_env_sensors(spec: mujoco.MjSpec) -> None:
    """Add the environment's sensors to ``spec`` (in place): actuator torques, wheel-centre
    position/velocity/axle (world frame), wheel contact (found, net force), body contacts."""
    for name in ACTUATOR_NAMES:
        spec.add_sensor(
            name=f"{name}_torque",
            type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
            objname=name,
        )
    for kind, sensor in (
        ("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
        ("vel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
        ("axle", mujoco.mjtSensor.mjSENS_FRAMEYAXIS),
    ):
        for body in WHEEL_BODY_NAMES:
            spec.add_sensor(
                name=f"{body}_{kind}", type=sensor, objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=body
            )
    for body in WHEEL_BODY_NAMES:
        _add_contact_sensor(spec, f"{body}_contact", body, _CONTACT_FOUND | _CONTACT_FORCE)
    for body in COLLISION_BODIES:
        _add_contact_sensor(spec, f"{body}_collision", body, _CONTACT_FOUND)


def _add_contact_sensor(spec: mujoco.MjSpec, name: str, body: str, data_bits: int) -> None:
    sensor = spec.add_sensor(
        name=name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname=body,
    )
    sensor.intprm[0] = data_bits
    sensor.intprm[1] = _REDUCE_NETFORCE
    sensor.intprm[2] = 1


@dataclass(frozen=True)
class SensorLayout:
    """Column ranges of the sensors in ``sensordata`` (from the compiled model)."""

    imu_quat: slice
    imu_gyro: slice
    torque: slice  # (16,) N m, model order
    wheel_pos: slice  # (4 x 3) m, world
    wheel_vel: slice  # (4 x 3) m/s, world
    wheel_axle: slice  # (4 x 3) unit vectors, world
    wheel_contact: slice  # (4 x 4): found count, net force (3) N
    collision: slice  # (len(COLLISION_BODIES),) contact counts

    def wheels_touching(self, sensordata: np.ndarray) -> np.ndarray:
        """``(..., 4)`` bool, each wheel in contact, from ``sensordata (..., S)``."""
        contact = (sensordata if is_tensor(sensordata) else np.asarray(sensordata))[
            ..., self.wheel_contact
        ]
        return contact.reshape(*contact.shape[:-1], 4, 4)[..., 0] > 0

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> SensorLayout:
        def span(first: str, last: str) -> slice:
            a, b = model.sensor(first), model.sensor(last)
            return slice(int(a.adr[0]), int(b.adr[0] + b.dim[0]))

        wheels = WHEEL_BODY_NAMES
        return cls(
            imu_quat=span("imu_quat", "imu_quat"),
            imu_gyro=span("imu_gyro", "imu_gyro"),
            torque=span(f"{ACTUATOR_NAMES[0]}_torque", f"{ACTUATOR_NAMES[-1]}_torque"),
            wheel_pos=span(f"{wheels[0]}_pos", f"{wheels[-1]}_pos"),
            wheel_vel=span(f"{wheels[0]}_vel", f"{wheels[-1]}_vel"),
            wheel_axle=span(f"{wheels[0]}_axle", f"{wheels[-1]}_axle"),
            wheel_contact=span(f"{wheels[0]}_contact", f"{wheels[-1]}_contact"),
            collision=span(f"{COLLISION_BODIES[0]}_collision", f"{COLLISION_BODIES[-1]}_collision"),
        )
