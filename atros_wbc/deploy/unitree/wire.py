"""The wire codec: ``unitree_go`` samples as serialized bytes, built in a preallocated buffer
(:class:`LowCmdEncoder`, :class:`LowStateEncoder`) and checked and decoded from their bytes
(:func:`lowcmd_from_wire`, :func:`lowstate_from_wire`), CRC included, without IDL objects."""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import struct
import zlib
from typing import Any, ClassVar

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState
from atros_wbc.deploy.unitree.codec import (
    CRC_LAYOUTS,
    HEAD,
    LEVEL_FLAG_LOWLEVEL,
    MOTOR_MODE_SERVO,
    as_float32,
    crc_ok,
    decode_lowcmd,
    decode_lowstate,
    struct_getter,
)
from atros_wbc.deploy.unitree.sdk import load_sdk
from atros_wbc.robot.constants import HARDWARE_FROM_MODEL, MODEL_FROM_HARDWARE, NUM_JOINTS

# cyclonedds-python builds a LowState_ object, serializes it field by field in Python (about
# 0.7-1.0 ms a message) and deserializes likewise (0.5-0.8 ms): most of what a 500 Hz state
# stream costs. Both messages are fixed-size structs, so their CDR (XCDR1, little-endian) bytes
# are a fixed layout: these formats, with CDR's alignment (every primitive aligned to its size,
# counted from the end of the 4-byte encapsulation header; no padding after a struct). The
# tests pin the bytes against the SDK's own serializer and the CRC against its CRC.
CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little-endian, no options
_CDR_LAYOUTS = {
    "unitree_go.msg.dds_.LowCmd_": "<4B4IH" + "Bx5f3I" + "B3x5f3I" * 19 + "4B" + "55Bx2I",
    "unitree_go.msg.dds_.LowState_": "<4B4IH2x13fB"
    + "B2x7fB3x3I"
    + "B3x7fB3x3I" * 19
    + "4BiH4B15H"
    + "8hI41B3xf2B2x2f4H2I",
}
_FORMAT_ITEM = re.compile(r"(\d*)([xbBhHiIf])")


def _scalar_offsets(fmt: str) -> list[tuple[int, int]]:
    """``(byte offset, size)`` of every scalar of a little-endian ``struct`` format, in order
    (padding ``x`` skipped)."""
    out: list[tuple[int, int]] = []
    offset = 0
    for count, code in _FORMAT_ITEM.findall(fmt.lstrip("<")):
        n = int(count or 1)
        size = struct.calcsize("<" + code)
        if code != "x":
            out.extend((offset + k * size, size) for k in range(n))
        offset += n * size
    return out


def _leaf_paths(value: Any, prefix: str, out: list[str]) -> None:
    """Append the dotted field path of every scalar of an IDL message to ``out``, in the order
    of :func:`_leaves` (array elements share their path: ``motor_state.q`` 20 times)."""
    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        path = prefix + f.name
        if isinstance(item, (list, bytes)):
            if item and struct_getter(type(item[0])) is not None:
                for element in item:
                    _leaf_paths(element, path + ".", out)
            else:
                out.extend([path] * len(item))
        elif struct_getter(type(item)) is not None:
            _leaf_paths(item, path + ".", out)
        else:
            out.append(path)


_REVERSED_BITS = np.array([int(f"{b:08b}"[::-1], 2) for b in range(256)], dtype=np.uint8)
"""Each byte value with its 8 bits in reverse order."""


def _reverse32(x: int) -> int:
    """The 32-bit value ``x`` with its bits in reverse order."""
    return int(f"{x:032b}"[::-1], 2)


class CrcMismatch(ValueError):  # noqa: N818 (what it is: not an error of this process)
    """A received sample whose ``crc`` is not the CRC32 of its contents (the robot drops it).

    ``stored`` is the sample's ``crc`` field: 0 from a sender that does not set it (Unitree's
    simulator), else a CRC that does not match."""

    def __init__(self, message: str, stored: int | None = None) -> None:
        super().__init__(message)
        self.stored = stored


class WireLayout:
    """Byte layout of one ``unitree_go`` message type on the wire and under the robot's CRC.

    ``size`` [bytes] is the CDR payload (after the 4-byte header); ``offsets[path]`` the payload
    offsets of the scalars of field ``path`` (``"imu_state.quaternion"``, ``"motor_state.q"``:
    one per array element); ``template`` the SDK's default message serialized (header
    included). The CRC covers the message as the C struct of unitree_sdk2
    (:data:`CRC_LAYOUTS`); :meth:`crc` gathers those bytes from the payload in one step.
    """

    def __init__(self, message_type: type, default_message: Any) -> None:
        typename = message_type.__idl_typename__
        cdr_fmt = _CDR_LAYOUTS[typename]
        self.cdr = struct.Struct(cdr_fmt)
        self.size = self.cdr.size
        c_struct = CRC_LAYOUTS[typename]
        cdr_items, c_items = _scalar_offsets(cdr_fmt), _scalar_offsets(c_struct.format)
        paths: list[str] = []
        _leaf_paths(default_message, "", paths)
        if not len(paths) == len(cdr_items) == len(c_items) or any(
            a[1] != b[1] for a, b in zip(cdr_items, c_items, strict=True)
        ):
            raise RuntimeError(f"{typename}: the wire and CRC layouts do not match its fields")
        offsets: dict[str, list[int]] = {}
        gather = np.zeros(c_struct.size, dtype=np.intp)
        pad = np.ones(c_struct.size, dtype=bool)
        for path, (cdr_at, size), (c_at, _) in zip(paths, cdr_items, c_items, strict=True):
            offsets.setdefault(path, []).append(cdr_at)
            gather[c_at : c_at + size] = np.arange(cdr_at, cdr_at + size)
            pad[c_at : c_at + size] = False
        self.offsets = {k: np.array(v) for k, v in offsets.items()}
        # the CRC's bytes: the C struct's words but the last (the crc field), each word's bytes
        # in reverse order (see crc); padding reads as 0
        words = c_struct.size // 4 - 1
        self._crc_gather = gather.reshape(-1, 4)[:words, ::-1].reshape(-1)
        self._crc_pads = np.flatnonzero(pad.reshape(-1, 4)[:words, ::-1].reshape(-1))
        self.template = bytes(message_type.serialize(default_message))
        if len(self.template) != len(CDR_LE_HEADER) + self.size:
            raise RuntimeError(f"{typename}: serialized {len(self.template)} bytes, expected "
                               f"{len(CDR_LE_HEADER) + self.size}")  # fmt: skip

    def at(self, path: str) -> int:
        """Offset of field ``path``'s first scalar in the serialized sample (header included)."""
        return len(CDR_LE_HEADER) + int(self.offsets[path][0])

    def bytes_at(self, path: str, count: int | None = None) -> np.ndarray:
        """Offsets in the serialized sample (header included) of the first ``count`` (all:
        ``None``) scalars of field ``path`` (uint8 fields need not be evenly spaced: slot 0's
        ``mode`` follows ``bandwidth`` without padding)."""
        return self.offsets[path][:count] + len(CDR_LE_HEADER)

    def view(self, data: Any, path: str, count: int, width: int = 1) -> np.ndarray:
        """Float32 array view ``(count, width)`` (``(count,)`` for width 1) of ``data``, a
        serialized sample (header included): row ``i`` starts at field ``path``'s ``i``-th
        scalar, its columns are the float32 fields that follow it in the same struct (e.g.
        ``motor_cmd.q``, width 5: ``q dq tau kp kd`` of each slot). Writable when ``data`` is;
        :class:`ValueError` when the rows are not evenly spaced."""
        at = self.offsets[path][:count]
        stride = int(at[1] - at[0]) if at.size > 1 else 4 * width
        if np.any(np.diff(at) != stride) or stride < 4 * width:
            raise ValueError(f"{path}: {count} rows of {width} float32 are not evenly spaced")
        shape, strides = ((count,), (stride,)) if width == 1 else ((count, width), (stride, 4))
        offset = len(CDR_LE_HEADER) + int(at[0])
        return np.ndarray(shape, dtype="<f4", buffer=data, offset=offset, strides=strides)

    def crc(self, data: Any) -> int:
        """The robot's CRC32 of the serialized sample ``data`` (header included): equal to
        :func:`message_crc` of the message it holds (tested on every field).

        The robot's CRC (the SDK's ``crc32_core``) is CRC-32/MPEG-2: polynomial 0x04C11DB7,
        initial value 0xFFFFFFFF, no reflection, no final XOR, fed the C struct's 32-bit words
        most significant bit first. ``zlib.crc32`` is the reflected CRC-32 of the same
        polynomial (bytes fed least significant bit first, initial and final XOR 0xFFFFFFFF):
        fed each word bit-reversed (its bytes in reverse order, each byte's bits reversed) it
        sees the same bit stream, and its register is the robot's bit-reversed. So one gather
        (C layout, byte order reversed per word), one table lookup and one ``zlib.crc32``
        (C, a few microseconds) give the robot's CRC."""
        payload = np.frombuffer(data, dtype=np.uint8, count=self.size, offset=len(CDR_LE_HEADER))
        stream = _REVERSED_BITS[payload[self._crc_gather]]
        stream[self._crc_pads] = 0
        return _reverse32(zlib.crc32(stream) ^ 0xFFFFFFFF)

    def stored_crc(self, data: Any) -> int:
        """The ``crc`` field of the serialized sample ``data``."""
        return struct.unpack_from("<I", data, self.at("crc"))[0]

    def plain(self, data: bytes) -> bool:
        """Whether ``data`` is a sample in this layout (little-endian plain CDR, this size)."""
        return len(data) == len(CDR_LE_HEADER) + self.size and data[:2] == CDR_LE_HEADER[:2]


@functools.cache
def wire_layout(kind: str) -> WireLayout:
    """The :class:`WireLayout` of ``"LowCmd_"`` or ``"LowState_"`` (built once)."""
    sdk = load_sdk()
    if kind == "LowCmd_":
        return WireLayout(sdk.LowCmd_, sdk.default_lowcmd())
    if kind == "LowState_":
        return WireLayout(sdk.LowState_, sdk.default_lowstate())
    raise KeyError(kind)


def _float32_fields(owner: str, values: dict[str, Any], sizes: dict[str, int]) -> np.ndarray:
    """The fields ``values[name]`` (``sizes[name]`` elements each) concatenated as float32, in
    one conversion; :class:`ValueError` naming the first field that is not finite in
    float32 (or has the wrong shape)."""
    try:
        flat = np.concatenate([np.asarray(values[n], dtype=np.float64).reshape(-1) for n in sizes])
    except (TypeError, ValueError):
        flat = None
    if flat is not None and flat.size == sum(sizes.values()):
        with np.errstate(over="ignore"):
            out = flat.astype(np.float32)
        if np.isfinite(out).all():
            return out
    for name, n in sizes.items():  # name the culprit
        as_float32(f"{owner}.{name}", values[name], n)
    raise AssertionError("unreachable")  # pragma: no cover


def _rpy(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (Z-Y-X) of the unit quaternion ``w, x, y, z``: the formula of
    :func:`~atros_wbc.robot.state.quat_to_rpy`, on scalars."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(1.0, max(-1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class _WireEncoder:
    """A preallocated serialized message whose fields are written through numpy views (one
    encoder per writing thread: the buffer is reused)."""

    kind = ""

    def __init__(self, slots: str, sealed: bool = True) -> None:
        self.layout = layout = wire_layout(self.kind)
        self.sealed = sealed
        self._buffer = bytearray(layout.template)
        if sealed:
            head = layout.at("head")
            self._buffer[head : head + 2] = bytes(HEAD)
            self._buffer[layout.at("level_flag")] = LEVEL_FLAG_LOWLEVEL
            for at in layout.bytes_at(f"{slots}.mode", NUM_JOINTS):  # the used slots: servo
                self._buffer[at] = MOTOR_MODE_SERVO
        self._crc_at = layout.at("crc")

    def _seal(self) -> bytes:
        """Set the CRC (``sealed``; else it stays 0); the sample's bytes."""
        buf = self._buffer
        if self.sealed:
            struct.pack_into("<I", buf, self._crc_at, self.layout.crc(buf))
        return bytes(buf)


class LowCmdEncoder(_WireEncoder):
    """Serialized ``LowCmd_`` samples, byte for byte what :func:`encode_lowcmd` and the SDK's
    serializer give (tested), without an IDL object (about 10x faster)."""

    kind = "LowCmd_"
    _SIZES: ClassVar[dict[str, int]] = dict.fromkeys(("q", "dq", "tau", "kp", "kd"), NUM_JOINTS)
    """The encoded fields and their sizes, in MotorCmd_ order."""

    def __init__(self) -> None:
        super().__init__("motor_cmd")
        self._motors = self.layout.view(self._buffer, "motor_cmd.q", NUM_JOINTS, 5)

    def encode(self, cmd: MotorCommand) -> bytes:
        """The serialized ``LowCmd_`` of ``cmd`` (model order -> SDK2 slots, as
        :func:`encode_lowcmd`); :class:`ValueError` when a field is not finite in float32 (the
        robot must never receive one), before anything is written."""
        values = {name: getattr(cmd, name) for name in self._SIZES}
        flat = _float32_fields("MotorCommand", values, self._SIZES)
        self._motors[:] = flat.reshape(5, NUM_JOINTS).T[MODEL_FROM_HARDWARE]
        return self._seal()


class LowStateEncoder(_WireEncoder):
    """Serialized ``LowState_`` samples, byte for byte what :func:`encode_lowstate` and the
    SDK's serializer give (tested), without an IDL object (about 10x faster: the sim-to-sim
    bridge's 500 Hz stream).

    ``sealed=False`` writes the sample as Unitree's simulator (unitree_mujoco's
    ``simulate_python``) does: the IMU's quaternion, gyroscope and accelerometer and the
    motors' ``q``, ``dq``, ``tau_est`` only; header, ``level_flag``, motor modes, ``rpy``,
    ``tick``, battery and ``crc`` stay 0 (the bridge's conformance mode)."""

    kind = "LowState_"
    _SIZES: ClassVar[dict[str, int]] = {"quat": 4, "gyro": 3, "accel": 3, "q": NUM_JOINTS,
                                        "dq": NUM_JOINTS, "tau_est": NUM_JOINTS}  # fmt: skip

    def __init__(self, sealed: bool = True) -> None:
        super().__init__("motor_state", sealed)
        layout = self.layout
        self._imu = layout.view(self._buffer, "imu_state.quaternion", 1, 13)[0]
        imu_paths = ("quaternion", "gyroscope", "accelerometer", "rpy")  # 4 + 3 + 3 + 3 float32
        at = np.concatenate([layout.offsets[f"imu_state.{n}"] for n in imu_paths])
        if at.size != 13 or np.any(np.diff(at) != 4):
            raise RuntimeError("LowState_.imu_state: its 13 floats are not contiguous")
        # q dq ddq tau_est of each slot (MotorState_ order); ddq is left at 0
        self._motors = layout.view(self._buffer, "motor_state.q", NUM_JOINTS, 4)
        self._tick_at, self._power_at = layout.at("tick"), layout.at("power_v")
        if layout.at("power_a") != self._power_at + 4:
            raise RuntimeError("LowState_: power_a does not follow power_v")

    def encode(self, state: LowState) -> bytes:
        """The serialized ``LowState_`` the robot would publish for ``state``, the fields of
        :func:`encode_lowstate`: IMU, slots 0..15 ``q`` / ``dq`` / ``tau_est``, ``tick``
        [ms], ``power_v`` [V] / ``power_a`` [A] (0 without a battery reading), CRC.
        :class:`ValueError` for a field not finite in float32, before anything is written."""
        values = {name: getattr(state, name) for name in self._SIZES}
        flat = _float32_fields("LowState", values, self._SIZES)
        if not (np.isfinite(state.stamp) and state.stamp >= 0.0):
            raise ValueError(f"LowState.stamp must be finite and >= 0, got {state.stamp}")
        battery = {"battery_voltage": state.battery_voltage,
                   "battery_current": state.battery_current}  # fmt: skip
        power = _float32_fields(
            "LowState", {k: 0.0 if v is None else v for k, v in battery.items()},
            dict.fromkeys(battery, 1),
        )  # fmt: skip
        imu = self._imu
        imu[0:10] = flat[0:10]
        motors = flat[10:].reshape(3, NUM_JOINTS).T[MODEL_FROM_HARDWARE]
        self._motors[:, 0:2] = motors[:, 0:2]
        self._motors[:, 3] = motors[:, 2]
        if self.sealed:
            imu[10:13] = _rpy(*flat[0:4].tolist())
            buf = self._buffer
            struct.pack_into("<I", buf, self._tick_at, round(state.stamp * 1000.0) & 0xFFFFFFFF)
            struct.pack_into("<2f", buf, self._power_at, *power.tolist())
        return self._seal()


def lowcmd_from_wire(data: bytes, check_crc: bool = True) -> MotorCommand:
    """The :class:`MotorCommand` (model order) of a serialized ``LowCmd_`` (header included),
    CRC checked (:class:`CrcMismatch`) unless ``check_crc`` is false; equal to
    :func:`decode_lowcmd` of the deserialized message (a slot not in servo mode: all zeros).

    A sample in another encoding (not little-endian plain CDR) goes through the SDK's
    deserializer. Any other exception: a sample that does not decode."""
    layout = wire_layout("LowCmd_")
    if not layout.plain(data):
        msg = load_sdk().LowCmd_.deserialize(data)
        if check_crc and not crc_ok(msg):
            raise CrcMismatch("LowCmd_ CRC mismatch", int(msg.crc))
        return decode_lowcmd(msg)
    if check_crc and layout.crc(data) != layout.stored_crc(data):
        raise CrcMismatch("LowCmd_ CRC mismatch", layout.stored_crc(data))
    modes = np.frombuffer(data, dtype=np.uint8)[layout.bytes_at("motor_cmd.mode", NUM_JOINTS)]
    hw = layout.view(data, "motor_cmd.q", NUM_JOINTS, 5).astype(np.float64)  # q dq tau kp kd
    hw[modes != MOTOR_MODE_SERVO] = 0.0
    q, dq, tau, kp, kd = hw[HARDWARE_FROM_MODEL].T.copy()
    return MotorCommand(q=q, dq=dq, kp=kp, kd=kd, tau=tau)


def lowstate_from_wire(data: bytes, check_crc: bool = True) -> LowState:
    """The :class:`LowState` (model order, SI) of a serialized ``LowState_`` (header
    included), CRC checked (:class:`CrcMismatch`) unless ``check_crc`` is false (a sender
    that does not set it); equal to :func:`decode_lowstate` of the deserialized message.

    A sample in another encoding goes through the SDK's deserializer. Any other exception: a
    sample that does not decode."""
    layout = wire_layout("LowState_")
    if not layout.plain(data):
        msg = load_sdk().LowState_.deserialize(data)
        if check_crc and not crc_ok(msg):
            raise CrcMismatch("LowState_ CRC mismatch", int(msg.crc))
        return decode_lowstate(msg)
    if check_crc and layout.crc(data) != layout.stored_crc(data):
        raise CrcMismatch("LowState_ CRC mismatch", layout.stored_crc(data))
    imu = layout.view(data, "imu_state.quaternion", 1, 10)[0].astype(np.float64)
    motors = layout.view(data, "motor_state.q", NUM_JOINTS, 4).astype(np.float64)
    q, dq, _, tau = motors[HARDWARE_FROM_MODEL].T.copy()  # q dq ddq tau_est
    (tick,) = struct.unpack_from("<I", data, layout.at("tick"))
    power_v, power_a = struct.unpack_from("<2f", data, layout.at("power_v"))
    return LowState(
        stamp=tick / 1000.0,
        quat=imu[0:4],
        gyro=imu[4:7],
        accel=imu[7:10],
        q=q,
        dq=dq,
        tau_est=tau,
        battery_voltage=float(power_v) if power_v != 0.0 else None,
        battery_current=float(power_a) if power_a != 0.0 else None,
    )
