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

    Subscribes ``rt/lowstate`` (keep-last 1): each sample is CRC-checked (``check_crc``; a bad
    one is counted in ``crc_errors``, and in ``zero_crc`` when its ``crc`` field is 0, and
    dropped) and decoded once, from its bytes (:func:`lowstate_from_wire`); :meth:`read`
    returns the newest. Publishes ``rt/lowcmd`` in :meth:`write`, serialized by a
    :class:`LowCmdEncoder` (CRC always set: the robot checks it).

    Freshness is measured on the host's clock: each accepted state carries its arrival time,
    ``LowState.received`` (``time.perf_counter()`` [s]), which the loop's stale-state watchdog
    reads. The robot's ``tick`` is used where it advances: once two states have arrived with
    different ticks, a state whose tick equals the previous state's is a repeat (a sender whose
    control loop stalled while its DDS writer runs on): it is counted in ``received`` and
    ``tick_repeats`` but is not fresh (:meth:`read` keeps the earlier state and its arrival
    time); a sender that never advances its tick (Unitree's simulator sends 0) is timed by
    arrival alone. The handler runs on a DDS thread; all shared fields are guarded by a
    lock.

    On the robot, release the built-in motion service first (:func:`release_motion_service`).
    """

    initialize_channels = staticmethod(initialize_channels)
    """:func:`initialize_channels`, also reachable as ``Go2WRobot.initialize_channels`` (to
    initialize before :func:`release_motion_service`, which needs the channels, and before the
    robot is opened)."""

    def __init__(self, interface: str = "eth0", domain: int = 0, check_crc: bool = True) -> None:
        initialize_channels(domain, interface)
        sdk = load_sdk()
        self.interface = interface
        self.domain = domain
        self.check_crc = check_crc
        self._lock = threading.Lock()
        self._state: LowState | None = None
        self._last_receive_time: float | None = None
        self._received = 0
        self._crc_errors = 0
        self._zero_crc = 0
        self._decode_errors = 0
        self._tick_repeats = 0
        self._last_tick: float | None = None
        self._tick_advances = False
        self._first_receive_time: float | None = None
        self._last_arrival: float | None = None  # of any good state, repeats included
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
        """``time.perf_counter()`` [s] when the newest fresh state (not a repeated tick)
        arrived."""
        with self._lock:
            return self._last_receive_time

    @property
    def received(self) -> int:
        """Good states received (a correct CRC where checked, decoded; repeats included)."""
        with self._lock:
            return self._received

    @property
    def crc_errors(self) -> int:
        """States dropped for a wrong CRC."""
        with self._lock:
            return self._crc_errors

    @property
    def zero_crc(self) -> int:
        """States dropped for a wrong CRC whose ``crc`` field was 0 (a sender that does not set
        it)."""
        with self._lock:
            return self._zero_crc

    @property
    def tick_repeats(self) -> int:
        """Good states whose tick repeated the previous one's once the tick advanced: received,
        not fresh."""
        with self._lock:
            return self._tick_repeats

    @property
    def tick_advances(self) -> bool:
        """Whether the sender's tick has been seen to advance (then a repeat is not fresh)."""
        with self._lock:
            return self._tick_advances

    def state_rate(self) -> float | None:
        """Good states received per second [Hz] since the first one (``None`` before two)."""
        with self._lock:
            n, first, last = self._received, self._first_receive_time, self._last_arrival
        if n < 2 or first is None or last is None or last <= first:
            return None
        return (n - 1) / (last - first)

    def link_report(self) -> str:
        """One line saying what ``rt/lowstate`` brought so far: the states received, or why
        none was good (nothing arrived, bad CRCs and whether their ``crc`` field was 0, samples
        that did not decode); repeated ticks and dropped samples are counted."""
        with self._lock:
            good, bad, zero = self._received, self._crc_errors, self._zero_crc
            broken, repeats = self._decode_errors, self._tick_repeats
        arrived = good + bad + broken
        if arrived == 0:
            return "no rt/lowstate sample arrived"
        if good == 0 and bad == arrived:
            why = (
                "their crc field is 0, as from a sender that does not set it"
                if zero == bad
                else f"{zero} with crc 0, {bad - zero} with a crc that does not match"
            )
            return f"{bad} states arrived, all with a bad CRC: {why}"
        parts = [f"{good} states received"]
        if repeats:
            parts.append(f"{repeats} of them repeating the previous tick (not fresh)")
        for count, what in ((bad, "bad CRC"), (broken, "not decodable")):
            if count:
                parts.append(f"{count} dropped ({what})")
        return ", ".join(parts)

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
        """A ``rt/lowstate`` sample's bytes (DDS thread): checked, decoded, stamped with its
        arrival on the host's clock, and kept unless its tick repeats (class docstring)."""
        now = time.perf_counter()
        if self._closed:
            return
        try:
            state = lowstate_from_wire(data, check_crc=self.check_crc)
        except CrcMismatch as err:
            with self._lock:
                self._crc_errors += 1
                self._zero_crc += int(err.stored == 0)
            return
        except Exception:  # never let a malformed sample kill the DDS listener thread
            with self._lock:
                self._decode_errors += 1
            return
        state.received = now  # a fresh object: stamped in place (cheaper than a copy)
        with self._lock:
            self._received += 1
            self._last_arrival = now
            if self._first_receive_time is None:
                self._first_receive_time = now
            tick, last = state.stamp, self._last_tick
            self._last_tick = tick
            if last is not None and tick != last:
                self._tick_advances = True
            elif last is not None and self._tick_advances:  # the same tick again: a repeat
                self._tick_repeats += 1
                return
            self._state = state
            self._last_receive_time = now
