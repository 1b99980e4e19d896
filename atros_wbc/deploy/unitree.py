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
import operator
import struct
import threading
import time
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState
from atros_wbc.robot.constants import NUM_JOINTS, from_hardware_order, to_hardware_order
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
    publish: tuple[str, type], subscribe: tuple[str, type], handler: Any
) -> tuple[Any, Any]:
    """An initialized SDK ``ChannelPublisher`` for ``publish = (topic, message type)`` and a
    ``ChannelSubscriber`` for ``subscribe`` that calls ``handler(msg)`` on a DDS thread."""
    channel = load_sdk().channel
    publisher = channel.ChannelPublisher(*publish)
    publisher.Init()
    subscriber = channel.ChannelSubscriber(*subscribe)
    subscriber.Init(handler, 0)
    return publisher, subscriber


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
    for entity in (reader, writer, topic):
        if entity is not None and entity._ref in entity._entities:
            ref = entity._ref
            entity._delete(ref)  # dds_delete: waits for a callback still running
            entity._entities.pop(ref, None)  # makes the object's __del__ a no-op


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
# The robot over DDS
# ---------------------------------------------------------------------------------------------
class Go2WRobot:
    """A Go2W over SDK2 DDS, implementing :class:`~atros_wbc.deploy.interface.RobotInterface`.

    Subscribes ``rt/lowstate``: each message is CRC-checked (a bad one is counted in
    ``crc_errors`` and dropped) and decoded; :meth:`read` returns the newest. Publishes
    ``rt/lowcmd`` in :meth:`write`. ``last_receive_time`` is the ``time.perf_counter()`` [s]
    of the newest good state (``None`` before the first): the watchdog's staleness clock. The
    handler runs on a DDS thread; all shared fields are guarded by a lock.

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
        msg = encode_lowcmd(command)
        if not self._publisher.Write(msg):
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
    def _on_lowstate(self, msg: Any) -> None:
        now = time.perf_counter()
        if self._closed:
            return
        if not crc_ok(msg):
            with self._lock:
                self._crc_errors += 1
            return
        try:
            state = decode_lowstate(msg)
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
