"""The ``unitree_go`` messages as the SDK's IDL objects: encoding a
:class:`~atros_wbc.control.MotorCommand` into a ``LowCmd_`` and a
:class:`~atros_wbc.deploy.interface.LowState` into a ``LowState_`` (model order -> SDK2 slots),
decoding them back, and the robot's CRC32 of a message. The reference the wire codec
(:mod:`atros_wbc.deploy.unitree.wire`) is tested against."""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import operator
import struct
from typing import TYPE_CHECKING, Any

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState
from atros_wbc.deploy.unitree.sdk import load_sdk
from atros_wbc.robot.constants import NUM_JOINTS, from_hardware_order, to_hardware_order
from atros_wbc.robot.state import quat_to_rpy

if TYPE_CHECKING:  # pragma: no cover - type hints only
    from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_


NUM_MOTOR_SLOTS = 20  # motor slots of LowCmd_ / LowState_ (16 used by the Go2W)
HEAD = (0xFE, 0xEF)  # LowCmd_.head / LowState_.head
LEVEL_FLAG_LOWLEVEL = 0xFF  # LowCmd_.level_flag: low-level control
MOTOR_MODE_SERVO = 0x01  # MotorCmd_.mode: FOC servo (the motor law above); 0x00: motor off


def as_float32(name: str, x: np.ndarray, n: int) -> np.ndarray:
    """``x`` as float32 of shape ``(n,)``; :class:`ValueError` when not finite in float32."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    with np.errstate(over="ignore"):
        a32 = a.astype(np.float32)
    if not np.all(np.isfinite(a32)):
        raise ValueError(f"{name}: not finite in float32: {a}")
    return a32


# The bytes the robot's CRC covers: each message as the C struct of unitree_sdk2 (little-endian,
# natural alignment), the layout the SDK's Python ``CRC`` packs too (LowCmd_ 812 bytes,
# LowState_ 1180), every 32-bit word but the last (the ``crc`` field itself).
CRC_LAYOUTS = {
    "unitree_go.msg.dds_.LowCmd_": struct.Struct("<4B4IH2x" + "B3x5f3I" * 20 + "4B" + "55Bx2I"),
    "unitree_go.msg.dds_.LowState_": struct.Struct(
        "<4B4IH2x" + "13fb3x" + "B3x7fb3x3I" * 20 + "4BiH4b15H" + "8hI41B3xf2b2x2f4h2I"
    ),
}


@functools.cache
def struct_getter(cls: type) -> operator.attrgetter | None:
    """One getter of all fields of IDL struct class ``cls``, in declaration order (the order
    of its C struct); None for other types."""
    if not dataclasses.is_dataclass(cls):
        return None
    return operator.attrgetter(*(f.name for f in dataclasses.fields(cls)))


def _leaves(value: Any, out: list[Any]) -> None:
    """Append the scalar fields of an IDL message to ``out`` in declaration order (the order of
    its C struct)."""
    for item in struct_getter(type(value))(value):
        if isinstance(item, (list, bytes)):  # arrays (uint8 ones arrive from DDS as bytes)
            if item and struct_getter(type(item[0])) is not None:
                for element in item:
                    _leaves(element, out)
            else:
                out.extend(item)
        elif struct_getter(type(item)) is not None:
            _leaves(item, out)
        else:
            out.append(item)


def message_crc(msg: LowCmd_ | LowState_) -> int:
    """The robot's CRC32 of a ``LowCmd_`` or ``LowState_``, equal to the SDK's ``CRC().Crc``.

    The SDK packs field by field in Python, 0.2-0.7 ms a message, a large part of the sim
    bridge's 500 Hz state stream; here the struct is packed in one call and its words go
    to the SDK's C CRC core as one array (1.7-1.9 x faster: ``benchmark.py deploy``).
    Off Linux (no C core) the SDK's own.
    Raises ``struct.error`` for a field that does not pack, ``KeyError`` for another message."""
    crc = load_sdk().crc
    core = getattr(crc, "crc_lib", None)
    if core is None:
        return int(crc.Crc(msg))
    values: list[Any] = []
    _leaves(msg, values)
    packed = CRC_LAYOUTS[msg.__idl_typename__].pack(*values)
    words = np.frombuffer(packed, dtype="<u4")[:-1].astype(np.uint32)  # native order, owned
    pointer = words.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32))
    return int(core.crc32_core(pointer, words.size))


def crc_ok(msg: LowCmd_ | LowState_) -> bool:
    """Whether ``msg.crc`` is the CRC32 of the message (``LowCmd_`` or ``LowState_``)."""
    try:
        return message_crc(msg) == int(msg.crc)
    except (OverflowError, TypeError, ValueError, struct.error):  # a field that does not pack
        return False


def encode_lowcmd(cmd: MotorCommand) -> LowCmd_:
    """The ``LowCmd_`` of ``cmd`` (model order -> SDK2 slots), CRC set.

    Slots 0..15 (SDK2 motor order) get mode 0x01 and ``q`` [rad], ``dq`` [rad/s], ``kp``
    [N m/rad], ``kd`` [N m s/rad], ``tau`` [N m] of their motor; slots 16..19 stay mode 0 with
    zeros. Header ``0xFE 0xEF``, ``level_flag`` 0xFF. Raises :class:`ValueError` for a command
    that is not finite in float32: the robot must never receive one.
    """
    sdk = load_sdk()
    fields = {
        name: to_hardware_order(as_float32(f"MotorCommand.{name}", getattr(cmd, name), NUM_JOINTS))
        for name in ("q", "dq", "kp", "kd", "tau")
    }
    msg = sdk.default_lowcmd()
    msg.head = list(HEAD)
    msg.level_flag = LEVEL_FLAG_LOWLEVEL
    msg.gpio = 0
    for i in range(NUM_JOINTS):
        slot = msg.motor_cmd[i]
        slot.mode = MOTOR_MODE_SERVO
        slot.q = float(fields["q"][i])
        slot.dq = float(fields["dq"][i])
        slot.kp = float(fields["kp"][i])
        slot.kd = float(fields["kd"][i])
        slot.tau = float(fields["tau"][i])
    msg.crc = message_crc(msg)
    return msg


def decode_lowcmd(msg: LowCmd_) -> MotorCommand:
    """The :class:`MotorCommand` (model order) of a ``LowCmd_`` (the CRC is not checked here).

    A motor whose slot is not in servo mode (0x01) is off on the robot: it gets all-zero
    targets and gains (no torque), as the drivers do.
    """
    slots = msg.motor_cmd[:NUM_JOINTS]
    on = np.array([s.mode == MOTOR_MODE_SERVO for s in slots])

    def field(name: str) -> np.ndarray:
        hw = np.array([getattr(s, name) for s in slots], dtype=np.float64)
        return from_hardware_order(np.where(on, hw, 0.0))

    return MotorCommand(
        q=field("q"), dq=field("dq"), kp=field("kp"), kd=field("kd"), tau=field("tau")
    )


def encode_lowstate(state: LowState) -> LowState_:
    """The ``LowState_`` the robot would publish for ``state`` (the sim-to-sim bridge), CRC set.

    IMU: quaternion (w, x, y, z), gyroscope [rad/s], accelerometer [m/s^2] (base frame), and
    roll-pitch-yaw [rad] from the quaternion. Slots 0..15: ``q``, ``dq``, ``tau_est`` in SDK2
    order, mode 0x01. ``tick = round(stamp * 1000)`` [ms] (modulo 2^32); ``power_v`` [V] /
    ``power_a`` [A] when the state has a battery reading. Ground-truth fields are not sent.
    """
    sdk = load_sdk()
    quat = as_float32("LowState.quat", state.quat, 4)
    gyro = as_float32("LowState.gyro", state.gyro, 3)
    accel = as_float32("LowState.accel", state.accel, 3)
    q = to_hardware_order(as_float32("LowState.q", state.q, NUM_JOINTS))
    dq = to_hardware_order(as_float32("LowState.dq", state.dq, NUM_JOINTS))
    tau = to_hardware_order(as_float32("LowState.tau_est", state.tau_est, NUM_JOINTS))
    if not (np.isfinite(state.stamp) and state.stamp >= 0.0):
        raise ValueError(f"LowState.stamp must be finite and >= 0, got {state.stamp}")
    msg = sdk.default_lowstate()
    msg.head = list(HEAD)
    msg.level_flag = LEVEL_FLAG_LOWLEVEL
    imu = msg.imu_state
    imu.quaternion = [float(v) for v in quat]
    imu.gyroscope = [float(v) for v in gyro]
    imu.accelerometer = [float(v) for v in accel]
    imu.rpy = [float(v) for v in quat_to_rpy(quat.astype(np.float64))]
    for i in range(NUM_JOINTS):
        slot = msg.motor_state[i]
        slot.mode = MOTOR_MODE_SERVO
        slot.q = float(q[i])
        slot.dq = float(dq[i])
        slot.tau_est = float(tau[i])
    msg.tick = round(state.stamp * 1000.0) & 0xFFFFFFFF
    if state.battery_voltage is not None:
        msg.power_v = float(state.battery_voltage)
    if state.battery_current is not None:
        msg.power_a = float(state.battery_current)
    msg.crc = message_crc(msg)
    return msg


def decode_lowstate(msg: LowState_) -> LowState:
    """The :class:`LowState` (model order, SI) of a ``LowState_`` (the CRC is not checked here).

    ``stamp = tick / 1000`` [s]; battery voltage / current from ``power_v`` / ``power_a`` when
    nonzero (``None`` otherwise); the ground-truth fields are ``None``.
    """
    imu = msg.imu_state
    slots = msg.motor_state[:NUM_JOINTS]

    def motor(name: str) -> np.ndarray:
        return from_hardware_order(np.array([getattr(s, name) for s in slots], dtype=np.float64))

    return LowState(
        stamp=msg.tick / 1000.0,
        quat=np.array(imu.quaternion, dtype=np.float64),
        gyro=np.array(imu.gyroscope, dtype=np.float64),
        accel=np.array(imu.accelerometer, dtype=np.float64),
        q=motor("q"),
        dq=motor("dq"),
        tau_est=motor("tau_est"),
        battery_voltage=float(msg.power_v) if msg.power_v != 0.0 else None,
        battery_current=float(msg.power_a) if msg.power_a != 0.0 else None,
    )
