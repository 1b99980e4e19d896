"""Watch the robot's DDS topics from a third process: what travelled on the wire, and when.

:class:`WireTap` subscribes ``rt/lowstate`` and ``rt/lowcmd`` (and, with ``sport=True``,
Unitree's simulator's ground truth on ``rt/sportmodestate``) on its own DDS participant and
stamps every sample's arrival with the host's clock (``time.perf_counter()`` [s], the clock of
the deployment loop's :class:`~atros_wbc.deploy.loop.WallClock` and of
``LowState.received``; on Linux one monotonic clock for every process). From those stamps
:meth:`WireTap.summary` gives the state and command rates and periods as they arrived, and
the **damping latency on the wire**: from the last ``rt/lowstate`` that arrived (the robot or
simulator died, or its link did) to the first ``rt/lowcmd`` that damps the motors (every
``kp`` 0, every ``kd`` that of :data:`~atros_wbc.deploy.interface.DAMPING_KD`, no
feed-forward), the figure the deployment's stale-state watchdog must keep within 60 ms.

Run it beside a deployment (docs/deploy.md), then read the run's figures from both::

    python -m atros_wbc.deploy.wiretap --interface lo --domain 7 --sport --out runs/wire
    python -m atros_wbc.deploy.wiretap report --run runs/deploy/umj --wire runs/wire

It prints one JSON line with the summary when it stops (``--duration``, SIGINT or SIGTERM) and,
with ``--out``, writes ``wire.csv`` (every sample: arrival time, topic, whether a command
damps) and ``sport.csv`` (``rt/sportmodestate`` position [m] and velocity [m/s], world frame,
every ``--sport-every``-th sample). ``report`` (:func:`run_report`) aligns those with the
run's ``trajectory.csv`` (its ``clock_origin_s``) and prints the tracking, stand-up, ending and
latency figures.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from atros_wbc.deploy.interface import DAMPING_KD
from atros_wbc.deploy.unitree import (
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    SampleReader,
    close_channel,
    initialize_channels,
    load_sdk,
    wire_layout,
)
from atros_wbc.robot.constants import NUM_JOINTS, to_hardware_order

SPORT_TOPIC = "rt/sportmodestate"
"""Unitree's high-level state topic; unitree_mujoco publishes its ground truth there (the IMU
site's world position and linear velocity)."""


def _percentiles_ms(stamps: np.ndarray) -> dict[str, float]:
    """Median, 99th percentile and maximum [ms] of the intervals between ``stamps`` [s]."""
    gaps = np.diff(stamps) * 1e3
    if gaps.size == 0:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {
        "p50_ms": float(np.percentile(gaps, 50)),
        "p99_ms": float(np.percentile(gaps, 99)),
        "max_ms": float(gaps.max()),
    }


class WireTap:
    """Arrival stamps of the robot's topics on ``interface``, ``domain`` (module docstring).

    One per process (it holds the process's DDS participant,
    :func:`~atros_wbc.deploy.unitree.initialize_channels`); handlers run on DDS threads and
    only append under a lock. ``sport_every``: keep every n-th ``rt/sportmodestate`` sample
    (deserialized by the SDK, about 0.3 ms each)."""

    def __init__(
        self, interface: str, domain: int, sport: bool = False, sport_every: int = 4
    ) -> None:
        initialize_channels(domain, interface)
        sdk = load_sdk()
        self._lock = threading.Lock()
        self.state_times: list[float] = []
        self.command_times: list[float] = []
        self.command_damps: list[bool] = []
        self.command_kp: list[float] = []  # N m/rad, slot 0's (FR_hip): which phase sent it
        self.sport: list[tuple[float, ...]] = []  # (t, x, y, z, vx, vy, vz)
        self._sport_every = max(1, int(sport_every))
        self._sport_seen = 0
        self._cmd_layout = wire_layout("LowCmd_")
        self._damping_kd = to_hardware_order(DAMPING_KD).astype(np.float32)
        self._readers = [
            SampleReader(LOWSTATE_TOPIC, sdk.LowState_, self._on_state),
            SampleReader(LOWCMD_TOPIC, sdk.LowCmd_, self._on_command),
        ]
        if sport:
            from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

            self._sport_type = SportModeState_
            self._readers.append(SampleReader(SPORT_TOPIC, SportModeState_, self._on_sport))

    # --- handlers (DDS threads) ---------------------------------------------------------------
    def _on_state(self, data: bytes) -> None:
        now = time.perf_counter()
        with self._lock:
            self.state_times.append(now)

    def _on_command(self, data: bytes) -> None:
        now = time.perf_counter()
        damps, kp = False, float("nan")
        if self._cmd_layout.plain(data):  # q dq tau kp kd of each used slot, SDK2 order
            slots = self._cmd_layout.view(data, "motor_cmd.q", NUM_JOINTS, 5)
            kp = float(slots[0, 3])
            damps = bool(
                np.all(slots[:, 3] == 0.0)
                and np.all(slots[:, 2] == 0.0)
                and np.array_equal(slots[:, 4], self._damping_kd)
            )
        with self._lock:
            self.command_times.append(now)
            self.command_damps.append(damps)
            self.command_kp.append(kp)

    def _on_sport(self, data: bytes) -> None:
        now = time.perf_counter()
        self._sport_seen += 1
        if (self._sport_seen - 1) % self._sport_every:
            return
        try:
            msg = self._sport_type.deserialize(data)
        except Exception:  # a sample that does not decode is skipped, never raised here
            return
        with self._lock:
            self.sport.append((now, *map(float, msg.position), *map(float, msg.velocity)))

    # --- results ------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop listening (idempotent)."""
        for reader in self._readers:
            close_channel(reader)

    def summary(self) -> dict[str, Any]:
        """Counts, rates [Hz] and arrival periods [ms] of states and commands, and the damping
        latency on the wire [ms] (``NaN`` when the states did not stop before the commands did,
        or no damping command followed the last state)."""
        with self._lock:
            states = np.array(self.state_times)
            commands = np.array(self.command_times)
            damps = np.array(self.command_damps, dtype=bool)
        out: dict[str, Any] = {"states": int(states.size), "commands": int(commands.size)}
        for name, stamps in (("state", states), ("command", commands)):
            span = stamps[-1] - stamps[0] if stamps.size > 1 else 0.0
            out[f"{name}_rate_hz"] = (stamps.size - 1) / span if span > 0 else float("nan")
            out.update({f"{name}_period_{k}": v for k, v in _percentiles_ms(stamps).items()})
        out["damping_latency_ms"] = float("nan")
        out["commands_after_last_state"] = 0
        if states.size and commands.size:
            last = states[-1]
            after = commands > last
            out["commands_after_last_state"] = int(after.sum())
            first_damping = np.flatnonzero(after & damps)
            if first_damping.size:
                out["damping_latency_ms"] = float((commands[first_damping[0]] - last) * 1e3)
            before = np.flatnonzero(~after)
            out["damping_before_last_state"] = bool(before.size and damps[before[-1]])
        out["last_state_s"] = float(states[-1]) if states.size else float("nan")
        out["sport_samples"] = len(self.sport)
        return out

    def write(self, folder: Path) -> None:
        """``wire.csv`` and ``sport.csv`` into ``folder`` (module docstring)."""
        folder.mkdir(parents=True, exist_ok=True)
        with self._lock:
            events = [(t, "rt/lowstate", "") for t in self.state_times]
            events += [
                (t, "rt/lowcmd", int(d))
                for t, d in zip(self.command_times, self.command_damps, strict=True)
            ]
            sport = list(self.sport)
        events.sort()
        with open(folder / "wire.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(("t_s", "topic", "damping"))
            writer.writerows((f"{t:.6f}", topic, d) for t, topic, d in events)
        with open(folder / "sport.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(("t_s", "x", "y", "z", "vx", "vy", "vz"))
            writer.writerows(sport)


def read_sport(path: Path) -> np.ndarray:
    """A ground-truth CSV, ``sport.csv`` or the bridge's ``--record``, as an array ``(N, 7)``:
    t [s, perf_counter], position (3) [m], velocity (3) [m/s], world frame."""
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, usecols=range(7))


def run_report(
    run: Path,
    wire: Path | None = None,
    window: tuple[float, float] = (3.0, 8.0),
    truth: Path | None = None,
) -> dict[str, Any]:
    """Figures of a deployment run (``run``: its ``trajectory.csv``, on the loop's clock) from
    the wire as a :class:`WireTap` saw it (``wire``: its ``wire.csv``; ``None``: no wire
    figures) and the simulator's ground truth (``truth``: a CSV, the tap's ``sport.csv`` or the
    bridge's ``--record``; by default ``wire/sport.csv``, or without a wire the log's own
    ground truth, which a ``sim`` run has), aligned through the log's ``clock_origin_s``:

    * ``tracking_pct``: mean ground-truth forward speed (world x) over ``window`` [s of policy
      time] as a percentage of the mean commanded ``vx`` there;
    * ``height_*_m``: the truth's height [m] (unitree_mujoco: the IMU site, 0.04 m above the
      base; the bridge: the base) when the loop started, when the policy started, over the
      window, and at the end (a stand-up lifts unitree_mujoco's from 0.21 to 0.44 m);
    * ``tilt_max_ending_deg``: the largest base tilt [deg] from the stop to the end (the log's
      IMU quaternion); ``speed_at_liedown_mps``: ground-truth speed when the lie-down began;
    * ``command_arrival_*``: the command stream's arrival periods [ms] over the policy phase;
    * ``damping_latency_ms``: last state to the first damping command, when the states
      stopped during the run (the simulator killed), else NaN.
    """
    from atros_wbc.trajectory import TrajectoryLog

    log = TrajectoryLog.from_csv(run / "trajectory.csv")
    origin, start = float(log.meta["clock_origin_s"]), float(log.meta["policy_start_s"])
    events = log.meta.get("events_s", {})
    if truth is None and wire is not None:
        truth = wire / "sport.csv"
    if truth is not None:
        sport = read_sport(truth)
    elif log.meta.get("base_motion_source") == "ground_truth":
        sport = np.column_stack([log.time + origin, log.base_pos, log.base_lin_vel])
    else:
        raise ValueError(f"{run}: the log has no ground truth; give the wire tap's or a --truth")
    t = sport[:, 0] - origin - start  # policy time of each ground-truth sample
    lo, hi = window
    hold = (t >= lo) & (t < hi)
    policy_t = log.time - start
    commanded = log.command[(policy_t >= lo) & (policy_t < hi), 0]
    out: dict[str, Any] = {
        "window_s": [lo, hi],
        "command_vx_mps": float(commanded.mean()) if commanded.size else float("nan"),
        "speed_vx_mps": float(sport[hold, 4].mean()) if hold.any() else float("nan"),
    }
    out["tracking_pct"] = 100.0 * out["speed_vx_mps"] / out["command_vx_mps"]

    def z_at(policy_time: float) -> float:
        return float(sport[min(np.searchsorted(t, policy_time), len(t) - 1), 3])

    out["height_loop_start_m"] = z_at(-start)
    out["height_policy_start_m"] = z_at(0.0)
    out["height_window_m"] = float(sport[hold, 3].mean()) if hold.any() else float("nan")
    if events.get("stop") is not None:
        q = log.base_quat[log.time >= events["stop"]]
        up = np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)
        out["tilt_max_ending_deg"] = float(np.degrees(np.arccos(up)).max())
    if events.get("liedown") is not None:
        k = min(np.searchsorted(t, events["liedown"] - start), len(t) - 1)
        out["speed_at_liedown_mps"] = float(np.linalg.norm(sport[k, 4:6]))
        out["height_end_m"] = float(sport[-1, 3])
    if wire is None:
        return out
    wire_rows = np.genfromtxt(wire / "wire.csv", delimiter=",", names=True, dtype=None,
                              encoding=None)  # fmt: skip
    stamps = np.atleast_1d(wire_rows["t_s"]) - origin
    is_cmd = np.atleast_1d(wire_rows["topic"]) == "rt/lowcmd"
    damps = np.atleast_1d(wire_rows["damping"]).astype(str) == "1"
    end = events.get("stop") or events.get("fault") or log.time[-1]
    policy = is_cmd & (stamps >= start) & (stamps < end)
    out.update({f"command_arrival_{k}": v for k, v in _percentiles_ms(stamps[policy]).items()})
    states = stamps[~is_cmd]
    out["damping_latency_ms"] = float("nan")
    if states.size and events.get("fault") is not None:
        after = is_cmd & damps & (stamps > states[-1])
        if after.any():
            out["damping_latency_ms"] = float((stamps[after][0] - states[-1]) * 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring): ``listen`` (the default) or ``report``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["report"]:
        parser = argparse.ArgumentParser(description="figures of a run from its wire")
        parser.add_argument("report")
        parser.add_argument("--run", type=Path, required=True, help="the deploy run's --out")
        parser.add_argument("--wire", type=Path, default=None, help="the wiretap's --out")
        parser.add_argument("--truth", type=Path, default=None,
                            help="ground truth CSV (default: WIRE/sport.csv)")  # fmt: skip
        parser.add_argument("--window", type=float, nargs=2, default=(3.0, 8.0),
                            help="policy time [s] over which to average the tracking")  # fmt: skip
        args = parser.parse_args(argv)
        report = run_report(args.run, args.wire, tuple(args.window), args.truth)
        print(json.dumps(report, indent=1))
        return 0
    if argv[:1] == ["listen"]:
        argv = argv[1:]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--interface", default="lo", help="network interface (default lo)")
    parser.add_argument("--domain", type=int, required=True, help="DDS domain id")
    parser.add_argument("--duration", type=float, default=None, help="wall seconds (default: ∞)")
    parser.add_argument("--sport", action="store_true", help=f"also record {SPORT_TOPIC}")
    parser.add_argument("--sport-every", type=int, default=4, help="keep every n-th sample")
    parser.add_argument("--out", type=Path, default=None, help="write wire.csv, sport.csv here")
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    tap = WireTap(args.interface, args.domain, args.sport, args.sport_every)
    print(f"wiretap: {LOWSTATE_TOPIC}, {LOWCMD_TOPIC}{', ' + SPORT_TOPIC if args.sport else ''} "
          f"on {args.interface!r}, domain {args.domain}", file=sys.stderr, flush=True)  # fmt: skip
    stop.wait(args.duration)
    tap.close()
    if args.out is not None:
        tap.write(args.out)
    print(json.dumps(tap.summary()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
