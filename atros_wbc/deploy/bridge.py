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

**Conformance mode** (``--mode unitree-mujoco``): the bridge behaves on the wire as Unitree's
own simulator (``unitree_mujoco``'s ``simulate_python`` with the ``go2w`` scene) does, so that
the deployment's handling of that simulator is tested without its code: ``rt/lowstate`` at
200 Hz from a 5 ms physics step, with ``crc = 0``, ``tick = 0`` and no header, level flag,
motor modes or ``rpy`` (:class:`~atros_wbc.deploy.unitree.LowStateEncoder` unsealed); every
``rt/lowcmd`` applied whatever its CRC; the motor law evaluated once per received command and
its torque held, clipped at that simulator's limits (the wheels at 15 N m:
:data:`~atros_wbc.deploy.profiles.UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT`); the robot starting in
the air with straight legs and the motors off, so that it falls to the ground
(:class:`~atros_wbc.deploy.sim.SimRobotConfig` ``motor_law="per_command"``,
``start="dropped"``). The physics is still the project's model (``assets/go2w/go2w.xml``), not
Unitree's ``go2w.xml``.

Run it as its own process (the usual way; its DDS participant is then separate)::

    python -m atros_wbc.deploy.bridge --scenario flat --interface lo --domain 1 --duration 30
    python -m atros_wbc.deploy.bridge --mode unitree-mujoco --domain 7 --record truth.csv

``--record`` writes the ground truth at every published state (wall and simulation time, base
position and world velocity, orientation) as CSV when the bridge stops (its first columns those
of :mod:`~atros_wbc.deploy.wiretap`'s ``sport.csv``, so ``wiretap report --truth`` reads it).

In one process with a ``Go2WRobot`` both must use the same domain and interface (the SDK has
one participant per process; :func:`~atros_wbc.deploy.unitree.initialize_channels` enforces
it).
"""

from __future__ import annotations

import argparse
import atexit
import collections
import csv
import json
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.profiles import PROFILES, UNITREE_MUJOCO_STATE_RATE_HZ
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
from atros_wbc.robot.views import base_lin_vel, base_pos, base_quat, base_xy
from atros_wbc.sim.scenarios import SCENARIO_NAMES

DEFAULT_DOMAIN = 1  # not the robot's 0: a bridge on a shared network is not mistaken for it
MAX_CATCH_UP_S = 0.01  # s: at most this much physics per loop iteration when behind (then
# publish: a bridge that falls behind keeps streaming states, older ones, instead of going
# silent for a 50 ms catch-up step that trips the stale-state watchdog of the loop)
COMMAND_PERIOD_S = LOWLEVEL_DT  # s: the loop wakes at least this often to apply a new command
ARRIVALS_KEPT = 32768
"""How many of the latest good ``rt/lowcmd`` arrival stamps the bridge keeps for its arrival
period percentiles (65 s at 500 Hz; a bounded buffer, so an open-ended run stays small)."""
MODES: tuple[str, ...] = ("robot", "unitree-mujoco")
"""``robot``: the Go2W's wire (CRC, tick, 500 Hz, the drivers' law at 1 kHz, lying start);
``unitree-mujoco``: Unitree's simulator's (module docstring)."""
MODE_FOR_PROFILE: dict[str, str] = {"go2w": "robot", "unitree-mujoco": "unitree-mujoco"}
"""The bridge mode that plays each robot profile (:mod:`atros_wbc.deploy.profiles`)."""
UNITREE_MUJOCO_PHYSICS_DT = 0.005
"""unitree_mujoco's ``SIMULATE_DT`` [s]: its physics step and its state period."""
RECORD_COLUMNS = ("t_s", "x", "y", "z", "vx", "vy", "vz", "sim_s", "qw", "qx", "qy", "qz")
"""``--record``'s CSV columns: ``time.perf_counter()`` [s] when the state was published, base
position [m] and linear velocity [m/s] in the world frame, simulation time [s], base
orientation (w, x, y, z). The first seven are those of the wire tap's ``sport.csv``
(:func:`atros_wbc.deploy.wiretap.read_sport` reads both)."""


def robot_config(
    mode: str, scenario: str = "flat", start: str | None = None, seed: int = 0
) -> SimRobotConfig:
    """The simulated robot of bridge ``mode`` (:data:`MODES`); ``start`` overrides the mode's
    start pose (``lying`` for ``robot``, ``dropped`` for ``unitree-mujoco``)."""
    if mode not in MODES:
        raise ValueError(f"unknown bridge mode {mode!r}; valid: {', '.join(MODES)}")
    if mode == "robot":
        return SimRobotConfig(scenario=scenario, start=start or "lying", seed=seed)
    return SimRobotConfig(
        scenario=scenario,
        start=start or "dropped",
        seed=seed,
        physics_dt=UNITREE_MUJOCO_PHYSICS_DT,
        motor_law="per_command",
        motors_off_at_start=True,
        noise=False,  # unitree_mujoco's sensors are MuJoCo's, without noise
        latency_s=0.0,
        torque_limit=PROFILES["unitree-mujoco"].torque_limit,
    )


@dataclass
class BridgeStats:
    """Counters of a bridge run (wall-clock quantities in s)."""

    commands_received: int = 0  # good rt/lowcmd messages (unitree-mujoco: every decoded one)
    crc_errors: int = 0  # rt/lowcmd messages with a wrong CRC (dropped; unitree-mujoco: applied)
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
    handler only hands over the newest command. ``mode`` (:data:`MODES`): ``unitree-mujoco``
    publishes unsealed states (no CRC, no tick) and applies commands whatever their CRC (module
    docstring); the robot's own configuration is the caller's (:func:`robot_config`).
    ``record``: keep the ground truth of every published state (:meth:`write_record`).
    """

    def __init__(
        self,
        robot: SimRobot,
        interface: str = "lo",
        domain: int = DEFAULT_DOMAIN,
        state_rate_hz: float = 1.0 / LOWLEVEL_DT,
        mode: str = "robot",
        record: bool = False,
    ) -> None:
        if not state_rate_hz > 0.0:
            raise ValueError(f"state_rate_hz must be > 0, got {state_rate_hz}")
        if mode not in MODES:
            raise ValueError(f"unknown bridge mode {mode!r}; valid: {', '.join(MODES)}")
        initialize_channels(domain, interface)
        sdk = load_sdk()
        self.robot = robot
        self.interface = interface
        self.domain = domain
        self.state_period = 1.0 / state_rate_hz  # s
        self.mode = mode
        self._check_crc = mode == "robot"  # unitree-mujoco: commands applied whatever the CRC
        self.stats = BridgeStats()
        self.record: list[tuple[float, ...]] | None = [] if record else None
        self._lock = threading.Lock()
        self._pending: MotorCommand | None = None
        self._arrivals: collections.deque[float] = collections.deque(maxlen=ARRIVALS_KEPT)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        # the preallocated rt/lowstate sample (bridge thread); unsealed as unitree_mujoco's
        self._encoder = LowStateEncoder(sealed=mode == "robot")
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
                if self.record is not None:
                    self._record_truth(now)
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

    def _record_truth(self, wall: float) -> None:
        """Append the ground truth now (bridge thread) to :attr:`record`."""
        d = self.robot.data
        self.record.append((wall, *base_pos(d.qpos), *base_lin_vel(d.qvel), float(d.time),
                            *base_quat(d.qpos)))  # fmt: skip

    def write_record(self, path: str) -> None:
        """Write :attr:`record` as CSV (:data:`RECORD_COLUMNS`) to ``path``."""
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(RECORD_COLUMNS)
            writer.writerows(self.record or [])

    def _on_lowcmd(self, data: bytes) -> None:
        """A ``rt/lowcmd`` sample's bytes (DDS thread): CRC-checked and decoded once; the
        newest good command waits for the bridge thread (``unitree-mujoco`` mode: a command
        with a bad CRC is counted and applied all the same, as that simulator does)."""
        arrival = time.perf_counter()
        if self._closed:
            return
        try:
            command = lowcmd_from_wire(data)
        except CrcMismatch:
            with self._lock:
                self.stats.crc_errors += 1
            if self._check_crc:
                return
            command = lowcmd_from_wire(data, check_crc=False)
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
    parser.add_argument(
        "--mode",
        default="robot",
        choices=MODES,
        help="robot: the Go2W's wire; unitree-mujoco: Unitree's simulator's",
    )
    parser.add_argument("--scenario", default="flat", choices=SCENARIO_NAMES)
    parser.add_argument(
        "--start",
        default=None,
        choices=START_POSES,
        help="start pose (default: lying; unitree-mujoco: dropped)",
    )
    parser.add_argument("--interface", default="lo", help="network interface (default lo)")
    parser.add_argument("--domain", type=int, default=DEFAULT_DOMAIN, help="DDS domain id")
    parser.add_argument(
        "--state-rate",
        type=float,
        default=None,
        help="rt/lowstate rate [Hz] (default 500; unitree-mujoco 200)",
    )
    parser.add_argument("--duration", type=float, default=None, help="wall seconds (default: ∞)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--record", default=None, help="write the ground truth here (CSV)")
    args = parser.parse_args(argv)

    rate = args.state_rate
    if rate is None:
        rate = 1.0 / LOWLEVEL_DT if args.mode == "robot" else UNITREE_MUJOCO_STATE_RATE_HZ
    robot = SimRobot(robot_config(args.mode, args.scenario, args.start, args.seed))
    bridge = SimDDSBridge(
        robot, args.interface, args.domain, rate, args.mode, record=args.record is not None
    )

    def _stop(signum: int, frame: object) -> None:
        bridge.request_stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(
        f"bridge ({args.mode}): scenario {args.scenario}, domain {args.domain}, interface "
        f"{args.interface}, rt/lowstate at {rate:g} Hz, physics {robot.config.physics_dt * 1e3:g} "
        f"ms",
        file=sys.stderr,
        flush=True,
    )
    stats = bridge.run(args.duration)
    bridge.stop()
    if args.record is not None:
        bridge.write_record(args.record)
    print(json.dumps(asdict(stats)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
