"""The Go2W over SDK2 DDS: :class:`Go2WRobot`, the robot interface of the ``go2w`` and
``sim-dds`` backends."""

from __future__ import annotations

import atexit
import threading
import time

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState
from atros_wbc.deploy.unitree.channels import (
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    close_channel,
    initialize_channels,
    open_endpoints,
)
from atros_wbc.deploy.unitree.sdk import load_sdk
from atros_wbc.deploy.unitree.wire import CrcMismatch, LowCmdEncoder, lowstate_from_wire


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
