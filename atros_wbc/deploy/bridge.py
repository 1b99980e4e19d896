"""The sim-to-sim DDS bridge: the MuJoCo Go2W speaking the robot's SDK2 topics in real time.

:class:`SimDDSBridge` stands where the robot's motor board stands: it subscribes
``rt/lowcmd`` (CRC-checked like the robot does; a bad command is counted and dropped, a good
one replaces the motor law of the :class:`~atros_wbc.deploy.sim.SimRobot`), steps the physics
against the wall clock, and publishes the state on ``rt/lowstate`` at ``state_rate_hz``. Both
go through the wire codec of :mod:`atros_wbc.deploy.unitree` (the messages' bytes, no IDL
objects: ~0.1 ms a message where cyclonedds-python's objects cost ~1-1.5 ms): each state is
written into one preallocated sample, each command decoded once on arrival by a keep-last-1
reader, so one Python thread streams the robot's 500 Hz in real time beside the deployment
loop on a 2-core machine (``tests/deploy/test_dds.py``, docs/benchmarks.md). A
controller built on :class:`~atros_wbc.deploy.unitree.Go2WRobot` therefore runs unchanged
against the sim or the robot; only the network interface and the domain differ.

Run it as its own process (the usual way; its DDS participant is then separate)::

    python -m atros_wbc.deploy.bridge --scenario flat --interface lo --domain 1 --duration 30

In one process with a ``Go2WRobot`` both must use the same domain and interface (the SDK has
one participant per process; :func:`~atros_wbc.deploy.unitree.initialize_channels` enforces
it).
"""

from __future__ import annotations

import argparse
import atexit
import collections
import json
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.sim import START_POSES, SimRobot, SimRobotConfig
from atros_wbc.deploy.unitree import (
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    CrcMismatch,
    LowStateEncoder,
    close_channel,
    initialize_channels,
    load_sdk,
    lowcmd_from_wire,
    open_endpoints,
)
from atros_wbc.robot.constants import LOWLEVEL_DT
from atros_wbc.robot.views import base_xy
from atros_wbc.sim.scenarios import SCENARIO_NAMES

DEFAULT_DOMAIN = 1  # not the robot's 0: a bridge on a shared network is not mistaken for it
MAX_CATCH_UP_S = 0.01  # s: at most this much physics per loop iteration when behind (then
# publish: a bridge that falls behind keeps streaming states, older ones, instead of going
# silent for a 50 ms catch-up step that trips the stale-state watchdog of the loop)
COMMAND_PERIOD_S = LOWLEVEL_DT  # s: the loop wakes at least this often to apply a new command
ARRIVALS_KEPT = 32768
"""How many of the latest good ``rt/lowcmd`` arrival stamps the bridge keeps for its arrival
period percentiles (65 s at 500 Hz; a bounded buffer, so an open-ended run stays small)."""


@dataclass
class BridgeStats:
    """Counters of a bridge run (wall-clock quantities in s)."""

    commands_received: int = 0  # good rt/lowcmd messages
    crc_errors: int = 0  # rt/lowcmd messages dropped for a wrong CRC
    decode_errors: int = 0  # rt/lowcmd messages that passed the CRC but did not decode
    states_published: int = 0  # rt/lowstate messages
    sim_time: float = 0.0  # s, simulation time reached
    wall_time: float = 0.0  # s, wall time running
    max_lag_s: float = 0.0  # s, worst lag of simulation behind real time (before catching up)
    distance_m: float = 0.0  # m, ground truth: horizontal distance of the base from its start
    physics_wall_s: float = 0.0  # s, wall time spent stepping the physics (and motor law)
    publish_wall_s: float = 0.0  # s, wall time spent encoding and writing rt/lowstate
    # ms, intervals between the arrivals of good rt/lowcmd messages at the bridge's DDS handler
    # (the last ARRIVALS_KEPT arrivals; NaN before two): the command stream as the robot's motor
    # board would see it, where the sender's tick period is what the loop meant to send
    command_arrival_p50_ms: float = float("nan")
    command_arrival_p99_ms: float = float("nan")
    command_arrival_max_ms: float = float("nan")


class SimDDSBridge:
    """A :class:`SimRobot` behind the robot's DDS topics, stepped in real time.

    ``state_rate_hz`` [Hz] is the ``rt/lowstate`` rate (the robot's is 500 Hz); the physics is
    stepped in whole ``physics_dt`` steps so that simulation time tracks the wall clock
    (``time.perf_counter``). When the machine is too slow the simulation falls behind; it then
    catches up by up to ``MAX_CATCH_UP_S`` of physics per iteration, and ``stats.max_lag_s``
    records the worst lag. All :class:`SimRobot` calls happen on the bridge's thread; the DDS
    handler only hands over the newest command.
    """

    def __init__(
        self,
        robot: SimRobot,
        interface: str = "lo",
        domain: int = DEFAULT_DOMAIN,
        state_rate_hz: float = 1.0 / LOWLEVEL_DT,
    ) -> None:
        if not state_rate_hz > 0.0:
            raise ValueError(f"state_rate_hz must be > 0, got {state_rate_hz}")
        initialize_channels(domain, interface)
        sdk = load_sdk()
        self.robot = robot
        self.interface = interface
        self.domain = domain
        self.state_period = 1.0 / state_rate_hz  # s
        self.stats = BridgeStats()
        self._lock = threading.Lock()
        self._pending: MotorCommand | None = None
        self._arrivals: collections.deque[float] = collections.deque(maxlen=ARRIVALS_KEPT)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._encoder = LowStateEncoder()  # the preallocated rt/lowstate sample (bridge thread)
        self._publisher, self._subscriber = open_endpoints(
            (LOWSTATE_TOPIC, sdk.LowState_), (LOWCMD_TOPIC, sdk.LowCmd_), self._on_lowcmd
        )
        atexit.register(self.stop)  # an unstopped bridge's DDS entities go before finalization

    # --- running ------------------------------------------------------------------------------
    def start(self) -> None:
        """Run in a background thread until :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError("bridge already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="sim_dds_bridge", daemon=True)
        self._thread.start()

    def request_stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop the background thread (if any) and close the DDS endpoints."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if not self._closed:
            self._closed = True
            close_channel(self._subscriber)
            close_channel(self._publisher)
            atexit.unregister(self.stop)

    def run(self, duration_s: float | None = None) -> BridgeStats:
        """Run in this thread for ``duration_s`` [s] of wall time (``None``: until
        :meth:`stop` from another thread or a signal handler); returns the counters."""
        self._loop(duration_s)
        return self.snapshot()

    def snapshot(self) -> BridgeStats:
        """A copy of the counters, with the command arrival percentiles of the arrivals so far."""
        with self._lock:
            stats = BridgeStats(**asdict(self.stats))
            arrivals = np.array(self._arrivals)
        p50, p99, worst = arrival_percentiles_ms(arrivals)
        stats.command_arrival_p50_ms, stats.command_arrival_p99_ms = p50, p99
        stats.command_arrival_max_ms = worst
        return stats

    # --- internals ----------------------------------------------------------------------------
    def _loop(self, duration_s: float | None = None) -> None:
        robot, dt = self.robot, self.robot.config.physics_dt
        t0 = time.perf_counter()
        sim0 = robot.time
        start_xy = base_xy(robot.data.qpos).copy()
        steps = 0  # physics steps since t0
        next_publish = t0
        physics_wall = publish_wall = 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            elapsed = now - t0
            if duration_s is not None and elapsed >= duration_s:
                break
            with self._lock:
                command, self._pending = self._pending, None
            if command is not None:
                robot.write(command)
            due = int(elapsed / dt) - steps  # physics steps owed to the wall clock
            lag = due * dt
            if due > 0:
                n = min(due, max(1, round(MAX_CATCH_UP_S / dt)))
                robot.step(n * dt)
                steps += n
            stepped = time.perf_counter()
            physics_wall += stepped - now
            if now >= next_publish:
                self._publisher.write(self._encoder.encode(robot.read()))
                publish_wall += time.perf_counter() - stepped
                with self._lock:
                    self.stats.states_published += 1
                next_publish += self.state_period
                if next_publish < now - self.state_period:  # far behind: resync, no burst
                    next_publish = now + self.state_period
            with self._lock:
                self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
                self.stats.sim_time = robot.time - sim0
                self.stats.distance_m = float(np.linalg.norm(base_xy(robot.data.qpos) - start_xy))
                self.stats.wall_time = time.perf_counter() - t0
                self.stats.physics_wall_s = physics_wall
                self.stats.publish_wall_s = publish_wall
            next_step = t0 + (steps + max(1, round(COMMAND_PERIOD_S / dt))) * dt
            wait = min(next_step, next_publish) - time.perf_counter()
            if wait > 0.0:
                time.sleep(wait)

    def _on_lowcmd(self, data: bytes) -> None:
        """A ``rt/lowcmd`` sample's bytes (DDS thread): CRC-checked and decoded once; the
        newest good command waits for the bridge thread."""
        arrival = time.perf_counter()
        if self._closed:
            return
        try:
            command = lowcmd_from_wire(data)
        except CrcMismatch:
            with self._lock:
                self.stats.crc_errors += 1
            return
        except Exception:  # never let a malformed sample kill the DDS listener thread
            with self._lock:
                self.stats.decode_errors += 1
            return
        with self._lock:
            self._pending = command
            self.stats.commands_received += 1
            self._arrivals.append(arrival)


def arrival_percentiles_ms(stamps_s: np.ndarray) -> tuple[float, float, float]:
    """Median, 99th percentile and maximum [ms] of the intervals between successive arrival
    stamps ``stamps_s`` [s]; NaN for each with fewer than two stamps."""
    intervals = np.diff(np.asarray(stamps_s, dtype=float)) * 1e3
    if intervals.size == 0:
        return float("nan"), float("nan"), float("nan")
    return (
        float(np.percentile(intervals, 50)),
        float(np.percentile(intervals, 99)),
        float(intervals.max()),
    )


def main(argv: list[str] | None = None) -> int:
    """Command line: run a bridge until ``--duration`` or SIGINT / SIGTERM; print the counters
    as one JSON line on stdout at exit."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="flat", choices=SCENARIO_NAMES)
    parser.add_argument("--start", default="lying", choices=START_POSES)
    parser.add_argument("--interface", default="lo", help="network interface (default lo)")
    parser.add_argument("--domain", type=int, default=DEFAULT_DOMAIN, help="DDS domain id")
    parser.add_argument(
        "--state-rate", type=float, default=1.0 / LOWLEVEL_DT, help="rt/lowstate rate [Hz]"
    )
    parser.add_argument("--duration", type=float, default=None, help="wall seconds (default: ∞)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    robot = SimRobot(SimRobotConfig(scenario=args.scenario, start=args.start, seed=args.seed))
    bridge = SimDDSBridge(robot, args.interface, args.domain, args.state_rate)

    def _stop(signum: int, frame: object) -> None:
        bridge.request_stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(
        f"bridge: scenario {args.scenario}, domain {args.domain}, interface {args.interface}, "
        f"rt/lowstate at {args.state_rate:g} Hz",
        file=sys.stderr,
        flush=True,
    )
    stats = bridge.run(args.duration)
    bridge.stop()
    print(json.dumps(asdict(stats)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
