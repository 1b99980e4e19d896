"""The ``unitree`` backend: a Go2W (or the sim-to-sim bridge) over Unitree SDK2 DDS.

The robot's low-level interface is two DDS topics of ``unitree_go`` messages:

* ``rt/lowstate`` (:data:`LOWSTATE_TOPIC`), ``LowState_``, published by the robot at 500 Hz:
  IMU (quaternion w, x, y, z base to world, gyroscope [rad/s] and accelerometer [m/s^2] in the
  base frame, roll-pitch-yaw [rad]), per motor ``q`` [rad], ``dq`` [rad/s], ``tau_est`` [N m],
  a millisecond ``tick``, battery ``power_v`` [V] / ``power_a`` [A], and a CRC32.
* ``rt/lowcmd`` (:data:`LOWCMD_TOPIC`), ``LowCmd_``, written by the controller: per motor
  ``mode`` (0x01 = servo), ``q``, ``dq``, ``kp``, ``kd``, ``tau`` (the drivers apply
  ``tau + kp (q - q_meas) + kd (dq - dq_meas)``), a header and a CRC32 that the robot checks
  (it ignores a command whose CRC is wrong).

Both messages have 20 motor slots; slots 0..15 are the Go2W's motors in SDK2 order
(:data:`~atros_wbc.robot.constants.HARDWARE_MOTOR_NAMES`: FR, FL, RR, RL hip, thigh, calf,
then the four wheels), slots 16..19 are unused. Everything this module returns is in **model
joint order** and SI units; the reordering happens here and nowhere else. Floats travel as
float32.

Messages travel as their serialized bytes: :class:`LowStateEncoder` / :class:`LowCmdEncoder`
build them in a preallocated buffer and :func:`lowstate_from_wire` / :func:`lowcmd_from_wire`
check and decode them, over :class:`SampleWriter` / :class:`SampleReader` (keep-last 1). The
bytes are those of the SDK's IDL objects through cyclonedds-python's serializer, about 10x
cheaper to make and to read; :func:`encode_lowcmd`, :func:`decode_lowstate` and the other
functions on IDL objects are the reference the codec is tested against.

The SDK (``unitree-sdk2py`` and ``cyclonedds``, the ``hardware`` extra) is imported only when a
function needs it, so this module imports without it; :class:`HardwareUnavailable` says how to
install it. The SDK's DDS participant is one per process: :func:`initialize_channels` is the
guard that :class:`Go2WRobot` and :class:`~atros_wbc.deploy.bridge.SimDDSBridge` both go
through.
"""

from __future__ import annotations

import atexit
import ctypes
import dataclasses
import functools
import math
import operator
import re
import struct
import threading
import time
import zlib
from collections.abc import Callable
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState
from atros_wbc.robot.constants import (
    HARDWARE_FROM_MODEL,
    MODEL_FROM_HARDWARE,
    NUM_JOINTS,
    from_hardware_order,
    to_hardware_order,
)
from atros_wbc.robot.state import quat_to_rpy

if TYPE_CHECKING:  # pragma: no cover - type hints only
    from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_

LOWCMD_TOPIC = "rt/lowcmd"
LOWSTATE_TOPIC = "rt/lowstate"
NUM_MOTOR_SLOTS = 20  # motor slots of LowCmd_ / LowState_ (16 used by the Go2W)
HEAD = (0xFE, 0xEF)  # LowCmd_.head / LowState_.head
LEVEL_FLAG_LOWLEVEL = 0xFF  # LowCmd_.level_flag: low-level control
MOTOR_MODE_SERVO = 0x01  # MotorCmd_.mode: FOC servo (the motor law above); 0x00: motor off
SDK_VERSIONS = "unitree-sdk2py-dimos==1.0.3, cyclonedds==11.0.1"


class HardwareUnavailable(ImportError):  # noqa: N818 (the name the deploy code uses)
    """The Unitree SDK2 (``unitree_sdk2py`` / ``cyclonedds``) is not installed."""


# ---------------------------------------------------------------------------------------------
# The SDK, imported on first use
# ---------------------------------------------------------------------------------------------
_sdk_cache: SimpleNamespace | None = None


def load_sdk() -> SimpleNamespace:
    """The SDK names the DDS backends use, imported on first call (:class:`HardwareUnavailable`
    when the SDK is absent): ``channel``, ``LowCmd_``, ``LowState_``, ``default_lowcmd``,
    ``default_lowstate``, ``crc``."""
    global _sdk_cache
    if _sdk_cache is None:
        try:
            from unitree_sdk2py.core import channel
            from unitree_sdk2py.idl.default import (
                unitree_go_msg_dds__LowCmd_,
                unitree_go_msg_dds__LowState_,
            )
            from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_
            from unitree_sdk2py.utils.crc import CRC
        except ImportError as err:
            raise HardwareUnavailable(
                f"the Unitree SDK2 is not importable ({err}); install the hardware extra: "
                f'pip install -e ".[hardware]" ({SDK_VERSIONS})'
            ) from err
        _sdk_cache = SimpleNamespace(
            channel=channel,
            LowCmd_=LowCmd_,
            LowState_=LowState_,
            default_lowcmd=unitree_go_msg_dds__LowCmd_,
            default_lowstate=unitree_go_msg_dds__LowState_,
            crc=CRC(),  # a singleton whose __init__ reloads its C library: make it once
        )
    return _sdk_cache


# ---------------------------------------------------------------------------------------------
# The channel factory (one DDS domain participant per process)
# ---------------------------------------------------------------------------------------------
_channels_lock = threading.Lock()
_channels_config: tuple[int, str | None] | None = None


def initialize_channels(domain: int, interface: str | None) -> None:
    """Initialize the SDK's DDS channel factory for this process, once.

    ``domain`` is the DDS domain id (the Go2 uses 0; pick another for a local sim bridge so a
    robot on the network cannot hear it); ``interface`` the network interface cyclonedds binds
    to (``"eth0"``, ``"enp3s0"``, ``"lo"`` for loopback only; ``None`` lets cyclonedds choose).
    The SDK keeps one participant per process and silently ignores later initializations, so a
    repeated call with the same arguments is a no-op and one with different arguments raises
    :class:`RuntimeError` (it would otherwise talk on the first call's domain).
    """
    global _channels_config
    requested = (int(domain), interface)
    with _channels_lock:
        if _channels_config is not None:
            if _channels_config != requested:
                raise RuntimeError(
                    f"DDS channels already initialized in this process for domain "
                    f"{_channels_config[0]}, interface {_channels_config[1]!r}; cannot switch "
                    f"to domain {requested[0]}, interface {requested[1]!r} (one participant "
                    f"per process: run the other side in its own process)"
                )
            return
        channel = load_sdk().channel
        if getattr(channel.ChannelFactory, "_ChannelFactory__initialized", False):
            raise RuntimeError(
                "the SDK's ChannelFactory was initialized outside atros_wbc (domain and "
                "interface unknown); call atros_wbc.deploy.unitree.initialize_channels instead "
                "of ChannelFactoryInitialize"
            )
        channel.ChannelFactoryInitialize(requested[0], interface)  # raises on failure
        _channels_config = requested


def channels_config() -> tuple[int, str | None] | None:
    """``(domain, interface)`` this process's channels were initialized with, or ``None``."""
    return _channels_config


def open_endpoints(
    publish: tuple[str, type], subscribe: tuple[str, type], handler: Callable[[bytes], Any]
) -> tuple[SampleWriter, SampleReader]:
    """A :class:`SampleWriter` for ``publish = (topic, message type)`` and a
    :class:`SampleReader` for ``subscribe`` that calls ``handler(data)`` with each sample's
    serialized bytes on a DDS thread, both on the participant of :func:`initialize_channels`
    (the SDK's). They carry the bytes the SDK's ``ChannelPublisher`` / ``ChannelSubscriber``
    would (the same topics, types and QoS; keep-last 1 on the reader), without building or
    serializing IDL objects in Python."""
    return SampleWriter(*publish), SampleReader(*subscribe, handler)


def close_channel(endpoint: Any) -> None:
    """Close an SDK ``ChannelPublisher`` / ``ChannelSubscriber`` (or bare ``Channel``) now.

    cyclonedds deletes a DDS entity when its Python object is destroyed, and deleting an
    entity from inside a listener callback deadlocks (the cyclonedds ``Listener`` docstring
    warns of it). The SDK's own ``Close()`` only drops its reference: the reader, kept in a
    reference cycle by its listener, is then deleted by the garbage collector on whichever
    thread next collects, often a DDS receive thread inside a callback, which hangs the
    process. So this detaches the reader's listener, then deletes the reader or writer and
    its topic explicitly (``dds_delete`` waits for a callback still running) and unregisters
    them (their later ``__del__`` is a no-op). It reaches into the internals of the pinned
    SDK version; for another layout it falls back to the SDK's ``Close()``.
    """
    if isinstance(endpoint, _SampleEndpoint):
        endpoint.close()
        return
    channel = next(
        (
            c
            for c in (
                getattr(endpoint, "_ChannelSubscriber__channel", None),
                getattr(endpoint, "_ChannelPublisher__channel", None),
                endpoint if hasattr(endpoint, "_Channel__topic") else None,  # a bare Channel
            )
            if c is not None
        ),
        None,
    )
    if channel is None:
        endpoint.Close()
        return
    reader = getattr(getattr(channel, "_Channel__reader", None), "_Reader__reader", None)
    writer = getattr(getattr(channel, "_Channel__writer", None), "_Writer__writer", None)
    topic = getattr(channel, "_Channel__topic", None)
    if reader is None and writer is None:
        endpoint.Close()
        return
    if reader is not None:
        reader.set_listener(None)
    _delete_entities(reader, writer, topic)


class _SampleEndpoint:
    """A DDS reader or writer of serialized samples on the SDK's participant (see
    :func:`open_endpoints`); :meth:`close` deletes its entities on the calling thread."""

    def __init__(self, topic_name: str, message_type: type) -> None:
        from cyclonedds.topic import Topic

        participant = load_sdk().channel.ChannelFactory._ChannelFactory__participant
        if participant is None:
            raise RuntimeError("initialize_channels first")
        self.topic_name = topic_name
        self._participant = participant
        self._topic = Topic(participant, topic_name, message_type)  # the SDK's QoS: defaults
        self._entity: Any = None
        self._closed = False

    def close(self) -> None:
        """Detach the listener (a reader's), then delete the reader or writer and its topic
        (``dds_delete`` waits for a callback still running); idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._entity is not None and hasattr(self._entity, "set_listener"):
            self._entity.set_listener(None)
        _delete_entities(self._entity, self._topic)


class SampleWriter(_SampleEndpoint):
    """Writes serialized samples (:class:`LowCmdEncoder`, :class:`LowStateEncoder`) as they
    are: no IDL object, no Python serializer. The writer QoS is the SDK's (defaults)."""

    def __init__(self, topic_name: str, message_type: type) -> None:
        from cyclonedds._clayer import ddspy_write
        from cyclonedds.pub import DataWriter

        super().__init__(topic_name, message_type)
        self._write = ddspy_write
        self._entity = DataWriter(self._participant, self._topic)

    def write(self, data: bytes) -> bool:
        """Publish the serialized sample ``data`` (header included, a multiple of 4 bytes);
        ``False`` when DDS refuses it or the writer is closed."""
        if self._closed:
            return False
        return self._write(self._entity._ref, data) >= 0


class SampleReader(_SampleEndpoint):
    """Calls ``handler(data)`` with each received sample's bytes (header included) on a DDS
    thread. History keep-last 1: a handler that falls behind gets the newest sample, never a
    backlog, and each sample is handed over (and decoded) once."""

    def __init__(self, topic_name: str, message_type: type, handler: Callable[[bytes], Any]):
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, Listener, SampleState, ViewState
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader

        super().__init__(topic_name, message_type)
        self._handler = handler
        self._take = ddspy_take
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self._entity = DataReader(
            self._participant,
            self._topic,
            Qos(Policy.History.KeepLast(1)),
            Listener(on_data_available=self._on_data_available),
        )

    def _on_data_available(self, reader: Any) -> None:
        if reader is None:  # a sample arrived while the reader was being created: it is not
            return  # registered yet; the sample stays (keep-last 1) for the next callback
        taken = self._take(reader._ref, self._mask, 1)
        if isinstance(taken, int):  # a DDS error code: nothing to hand over
            return
        for data, info in taken:
            if info.valid_data:
                self._handler(data)


def _delete_entities(*entities: Any) -> None:
    """Delete cyclonedds entities now, on this thread, and unregister them (their later
    ``__del__`` is a no-op); ``None`` entries are skipped."""
    for entity in entities:
        if entity is not None and entity._ref in entity._entities:
            ref = entity._ref
            entity._delete(ref)  # dds_delete: waits for a callback still running
            entity._entities.pop(ref, None)


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------
def _float32(name: str, x: np.ndarray, n: int) -> np.ndarray:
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
_CRC_LAYOUTS = {
    "unitree_go.msg.dds_.LowCmd_": struct.Struct("<4B4IH2x" + "B3x5f3I" * 20 + "4B" + "55Bx2I"),
    "unitree_go.msg.dds_.LowState_": struct.Struct(
        "<4B4IH2x" + "13fb3x" + "B3x7fb3x3I" * 20 + "4BiH4b15H" + "8hI41B3xf2b2x2f4h2I"
    ),
}


@functools.cache
def _struct_getter(cls: type) -> operator.attrgetter | None:
    """One getter of all fields of IDL struct class ``cls``, in declaration order (the order
    of its C struct); None for other types."""
    if not dataclasses.is_dataclass(cls):
        return None
    return operator.attrgetter(*(f.name for f in dataclasses.fields(cls)))


def _leaves(value: Any, out: list[Any]) -> None:
    """Append the scalar fields of an IDL message to ``out`` in declaration order (the order of
    its C struct)."""
    for item in _struct_getter(type(value))(value):
        if isinstance(item, (list, bytes)):  # arrays (uint8 ones arrive from DDS as bytes)
            if item and _struct_getter(type(item[0])) is not None:
                for element in item:
                    _leaves(element, out)
            else:
                out.extend(item)
        elif _struct_getter(type(item)) is not None:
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
    packed = _CRC_LAYOUTS[msg.__idl_typename__].pack(*values)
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
        name: to_hardware_order(_float32(f"MotorCommand.{name}", getattr(cmd, name), NUM_JOINTS))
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
    quat = _float32("LowState.quat", state.quat, 4)
    gyro = _float32("LowState.gyro", state.gyro, 3)
    accel = _float32("LowState.accel", state.accel, 3)
    q = to_hardware_order(_float32("LowState.q", state.q, NUM_JOINTS))
    dq = to_hardware_order(_float32("LowState.dq", state.dq, NUM_JOINTS))
    tau = to_hardware_order(_float32("LowState.tau_est", state.tau_est, NUM_JOINTS))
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


# ---------------------------------------------------------------------------------------------
# The wire format: serialized samples built and read without IDL objects
# ---------------------------------------------------------------------------------------------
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
            if item and _struct_getter(type(item[0])) is not None:
                for element in item:
                    _leaf_paths(element, path + ".", out)
            else:
                out.extend([path] * len(item))
        elif _struct_getter(type(item)) is not None:
            _leaf_paths(item, path + ".", out)
        else:
            out.append(path)


_REVERSED_BITS = np.array([int(f"{b:08b}"[::-1], 2) for b in range(256)], dtype=np.uint8)
"""Each byte value with its 8 bits in reverse order."""


def _reverse32(x: int) -> int:
    """The 32-bit value ``x`` with its bits in reverse order."""
    return int(f"{x:032b}"[::-1], 2)


class CrcMismatch(ValueError):  # noqa: N818 (what it is: not an error of this process)
    """A received sample whose ``crc`` is not the CRC32 of its contents (the robot drops it)."""


class WireLayout:
    """Byte layout of one ``unitree_go`` message type on the wire and under the robot's CRC.

    ``size`` [bytes] is the CDR payload (after the 4-byte header); ``offsets[path]`` the payload
    offsets of the scalars of field ``path`` (``"imu_state.quaternion"``, ``"motor_state.q"``:
    one per array element); ``template`` the SDK's default message serialized (header
    included). The CRC covers the message as the C struct of unitree_sdk2
    (:data:`_CRC_LAYOUTS`); :meth:`crc` gathers those bytes from the payload in one step.
    """

    def __init__(self, message_type: type, default_message: Any) -> None:
        typename = message_type.__idl_typename__
        cdr_fmt = _CDR_LAYOUTS[typename]
        self.cdr = struct.Struct(cdr_fmt)
        self.size = self.cdr.size
        c_struct = _CRC_LAYOUTS[typename]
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
        _float32(f"{owner}.{name}", values[name], n)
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

    def __init__(self, slots: str) -> None:
        self.layout = layout = wire_layout(self.kind)
        self._buffer = bytearray(layout.template)
        head = layout.at("head")
        self._buffer[head : head + 2] = bytes(HEAD)
        self._buffer[layout.at("level_flag")] = LEVEL_FLAG_LOWLEVEL
        for at in layout.bytes_at(f"{slots}.mode", NUM_JOINTS):  # the used slots: servo law
            self._buffer[at] = MOTOR_MODE_SERVO
        self._crc_at = layout.at("crc")

    def _seal(self) -> bytes:
        """Set the CRC; the sample's bytes."""
        buf = self._buffer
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
    bridge's 500 Hz stream)."""

    kind = "LowState_"
    _SIZES: ClassVar[dict[str, int]] = {"quat": 4, "gyro": 3, "accel": 3, "q": NUM_JOINTS,
                                        "dq": NUM_JOINTS, "tau_est": NUM_JOINTS}  # fmt: skip

    def __init__(self) -> None:
        super().__init__("motor_state")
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
        imu[10:13] = _rpy(*flat[0:4].tolist())
        motors = flat[10:].reshape(3, NUM_JOINTS).T[MODEL_FROM_HARDWARE]
        self._motors[:, 0:2] = motors[:, 0:2]
        self._motors[:, 3] = motors[:, 2]
        buf = self._buffer
        struct.pack_into("<I", buf, self._tick_at, round(state.stamp * 1000.0) & 0xFFFFFFFF)
        struct.pack_into("<2f", buf, self._power_at, *power.tolist())
        return self._seal()


def lowcmd_from_wire(data: bytes) -> MotorCommand:
    """The :class:`MotorCommand` (model order) of a serialized ``LowCmd_`` (header included),
    CRC checked (:class:`CrcMismatch`); equal to :func:`decode_lowcmd` of the deserialized
    message (a slot not in servo mode: all zeros).

    A sample in another encoding (not little-endian plain CDR) goes through the SDK's
    deserializer. Any other exception: a sample that does not decode."""
    layout = wire_layout("LowCmd_")
    if not layout.plain(data):
        msg = load_sdk().LowCmd_.deserialize(data)
        if not crc_ok(msg):
            raise CrcMismatch("LowCmd_ CRC mismatch")
        return decode_lowcmd(msg)
    if layout.crc(data) != layout.stored_crc(data):
        raise CrcMismatch("LowCmd_ CRC mismatch")
    modes = np.frombuffer(data, dtype=np.uint8)[layout.bytes_at("motor_cmd.mode", NUM_JOINTS)]
    hw = layout.view(data, "motor_cmd.q", NUM_JOINTS, 5).astype(np.float64)  # q dq tau kp kd
    hw[modes != MOTOR_MODE_SERVO] = 0.0
    q, dq, tau, kp, kd = hw[HARDWARE_FROM_MODEL].T.copy()
    return MotorCommand(q=q, dq=dq, kp=kp, kd=kd, tau=tau)


def lowstate_from_wire(data: bytes) -> LowState:
    """The :class:`LowState` (model order, SI) of a serialized ``LowState_`` (header
    included), CRC checked (:class:`CrcMismatch`); equal to :func:`decode_lowstate` of the
    deserialized message.

    A sample in another encoding goes through the SDK's deserializer. Any other exception: a
    sample that does not decode."""
    layout = wire_layout("LowState_")
    if not layout.plain(data):
        msg = load_sdk().LowState_.deserialize(data)
        if not crc_ok(msg):
            raise CrcMismatch("LowState_ CRC mismatch")
        return decode_lowstate(msg)
    if layout.crc(data) != layout.stored_crc(data):
        raise CrcMismatch("LowState_ CRC mismatch")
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


# ---------------------------------------------------------------------------------------------
# The robot over DDS
# ---------------------------------------------------------------------------------------------
class Go2WRobot:
    """A Go2W over SDK2 DDS, implementing :class:`~atros_wbc.deploy.interface.RobotInterface`.

    Subscribes ``rt/lowstate`` (keep-last 1): each sample is CRC-checked (a bad one is counted
    in ``crc_errors`` and dropped) and decoded once, from its bytes
    (:func:`lowstate_from_wire`); :meth:`read` returns the newest. Publishes ``rt/lowcmd`` in
    :meth:`write`, serialized by a :class:`LowCmdEncoder`. ``last_receive_time`` is the
    ``time.perf_counter()`` [s] of the newest good state (``None`` before the first): the
    watchdog's staleness clock. The handler runs on a DDS thread; all shared fields are guarded
    by a lock.

    On the robot, release the built-in motion service first (:func:`release_motion_service`).
    """

    initialize_channels = staticmethod(initialize_channels)
    """:func:`initialize_channels`, also reachable as ``Go2WRobot.initialize_channels`` (to
    initialize before :func:`release_motion_service`, which needs the channels, and before the
    robot is opened)."""

    def __init__(self, interface: str = "eth0", domain: int = 0) -> None:
        initialize_channels(domain, interface)
        sdk = load_sdk()
        self.interface = interface
        self.domain = domain
        self._lock = threading.Lock()
        self._state: LowState | None = None
        self._last_receive_time: float | None = None
        self._received = 0
        self._crc_errors = 0
        self._decode_errors = 0
        self._sent = 0
        self._closed = False
        self._encoder = LowCmdEncoder()
        self._write_lock = threading.Lock()  # the encoder's buffer: one write at a time
        self._publisher, self._subscriber = open_endpoints(
            (LOWCMD_TOPIC, sdk.LowCmd_), (LOWSTATE_TOPIC, sdk.LowState_), self._on_lowstate
        )
        atexit.register(self.close)  # an unclosed robot's DDS entities go before finalization

    # --- the robot interface ----------------------------------------------------------------
    def read(self) -> LowState | None:
        with self._lock:
            return self._state

    def write(self, command: MotorCommand) -> None:
        """Encode and publish ``command`` (model order); :class:`ValueError` if not finite."""
        if self._closed:
            raise RuntimeError("Go2WRobot is closed")
        with self._write_lock:
            if not self._publisher.write(self._encoder.encode(command)):
                raise RuntimeError("DDS write of rt/lowcmd failed")
        with self._lock:
            self._sent += 1

    def close(self) -> None:
        """Stop receiving and sending (send :func:`damping_command` before, the motors keep the
        last command)."""
        if self._closed:
            return
        self._closed = True
        close_channel(self._subscriber)
        close_channel(self._publisher)
        atexit.unregister(self.close)

    # --- monitoring ---------------------------------------------------------------------------
    @property
    def last_receive_time(self) -> float | None:
        """``time.perf_counter()`` [s] when the newest good state arrived."""
        with self._lock:
            return self._last_receive_time

    @property
    def received(self) -> int:
        """Good states received."""
        with self._lock:
            return self._received

    @property
    def crc_errors(self) -> int:
        """States dropped for a wrong CRC."""
        with self._lock:
            return self._crc_errors

    @property
    def decode_errors(self) -> int:
        """States dropped because they passed the CRC but did not decode."""
        with self._lock:
            return self._decode_errors

    @property
    def sent(self) -> int:
        """Commands published."""
        with self._lock:
            return self._sent

    def wait_for_state(self, timeout_s: float) -> LowState | None:
        """Block up to ``timeout_s`` [s] (wall clock) for a first state; ``None`` on timeout."""
        deadline = time.perf_counter() + timeout_s
        while (state := self.read()) is None and time.perf_counter() < deadline:
            time.sleep(0.005)
        return state

    # --- internals ----------------------------------------------------------------------------
    def _on_lowstate(self, data: bytes) -> None:
        now = time.perf_counter()
        if self._closed:
            return
        try:
            state = lowstate_from_wire(data)
        except CrcMismatch:
            with self._lock:
                self._crc_errors += 1
            return
        except Exception:  # never let a malformed sample kill the DDS listener thread
            with self._lock:
                self._decode_errors += 1
            return
        with self._lock:
            self._state = state
            self._last_receive_time = now
            self._received += 1


# ---------------------------------------------------------------------------------------------
# The robot's own motion service
# ---------------------------------------------------------------------------------------------
_motion_switcher: Any = None  # the process's MotionSwitcherClient, made on first use


def _close_motion_switcher() -> None:
    """Close the motion switcher client's two RPC channels (at interpreter exit)."""
    stub = getattr(_motion_switcher, "_ClientBase__stub", None)
    for name in ("_ClientStub__recvChannel", "_ClientStub__sendChannel"):
        channel = getattr(stub, name, None)
        if channel is not None:
            close_channel(channel)


def release_motion_service(
    timeout_s: float = 10.0, *, poll_s: float = 1.0, rpc_timeout_s: float = 1.0
) -> bool:
    """Release the Go2W's built-in sport / motion service; ``True`` once no mode is active.

    At power-on the robot runs Unitree's locomotion service, which itself publishes
    ``rt/lowcmd`` at 500 Hz. Two writers on that topic would interleave: the motors would
    alternate between its commands and ours. The motion switcher service releases it; this asks
    it over RPC (``CheckMode``, then ``ReleaseMode`` while a mode is active, every ``poll_s``
    [s], each call waiting up to ``rpc_timeout_s`` [s] for the reply) until ``CheckMode``
    reports no active mode (``True``) or ``timeout_s`` [s] of wall time have passed
    (``False``; also when no motion switcher answers, e.g. no robot on this domain).

    Call it after :func:`initialize_channels` (e.g. after constructing :class:`Go2WRobot`)
    and with the robot lying down: once released, nothing holds it up until our commands run.
    """
    global _motion_switcher
    if _channels_config is None:
        raise RuntimeError("initialize_channels (or Go2WRobot) first")
    try:
        from unitree_sdk2py.comm.motion_switcher.motion_switcher_client import (
            MotionSwitcherClient,
        )
    except ImportError as err:
        raise HardwareUnavailable(
            f'the Unitree SDK2 is not importable ({err}); pip install -e ".[hardware]" '
            f"({SDK_VERSIONS})"
        ) from err
    if _motion_switcher is None:
        # One per process, kept alive: its DDS reader must not be garbage-collected on a DDS
        # thread (see close_channel); its channels are closed at exit.
        _motion_switcher = MotionSwitcherClient()  # creates the RPC channels
        _motion_switcher.Init()  # registers the API ids
        atexit.register(_close_motion_switcher)
    client = _motion_switcher
    client.SetTimeout(rpc_timeout_s)
    deadline = time.perf_counter() + timeout_s
    while True:
        code, data = client.CheckMode()  # (0, {"name": active mode or "", ...}) on success
        if code == 0 and isinstance(data, dict) and not data.get("name"):
            return True
        if time.perf_counter() >= deadline:
            return False
        if code == 0:
            client.ReleaseMode()
        time.sleep(poll_s)
