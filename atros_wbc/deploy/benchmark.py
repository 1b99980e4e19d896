"""Deployment loop timing: the loop's own compute per tick, the command stream's period and jitter
in real time, and the command stream as it arrives at the robot's side.

* ``loop_compute_*``: lockstep simulation (:class:`~atros_wbc.deploy.sim.SimClock`, no waiting).
  Every read of the state and every physics step (:meth:`SimRobot.step
  <atros_wbc.deploy.sim.SimRobot.step>`: the motor law and ``mj_step`` at 1 kHz) is stamped;
  one tick's compute is the wall time from its state read to the next tick's state read less
  the physics stepped in between (:func:`tick_work_ms`), so each sample is that tick's own work
  (watchdogs, policy + safety filter on every 10th tick, torque guard, write, log, the read
  itself) and the physics is reported beside it (``loop_physics_*``). The read that
  ``DeployLoop._wait_first_state`` makes before the first tick is not a tick and is left out,
  and so are the ticks of the controlled ending (stop and lie-down: the policy's and the
  stand-up's work again); the loop itself is run unchanged.
* ``sim`` and ``sim-dds`` (real time, :class:`~atros_wbc.deploy.loop.WallClock`): the shipped
  hybrid policy with its safety filter on flat ground, the physics stepped inside the loop's
  process (``sim``) or in the sim-to-sim bridge's own process with every state and command over
  DDS on the loopback interface (``sim-dds``: the hardware code path). ``{backend}_period_*``
  is the sender's tick period (the loop's own clock); for ``sim-dds`` the bridge also stamps
  each command's arrival at its DDS handler (``sim-dds_arrival_period_*``), what the robot's
  motor board would see. Each as median and 99th percentile [ms], plus the 99th percentile of
  the period's deviation from nominal (jitter) and the share of periods more than one period
  late.
  The bridge's own counters beside the loop give ``sim-dds_bridge_*`` (:func:`bridge_figures`:
  states published per second, real-time factor, publish and physics cost).
* With ``sim-dds``: the bridge alone (:func:`benchmark_bridge`, no deployment loop, a
  :class:`~atros_wbc.deploy.unitree.Go2WRobot` here only receiving) at the robot's 500 Hz
  (``bridge_alone_*``) and asked for 2 kHz (``bridge_2khz_*``: its headroom); the wire codec
  against the SDK's objects and serializer (:func:`benchmark_wire`); the message CRC
  (:func:`atros_wbc.deploy.unitree.message_crc`) against the SDK's, side by side.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from atros_wbc.control import Controller
from atros_wbc.deploy.backends import open_backend
from atros_wbc.deploy.loop import DeployLoop, LoopConfig
from atros_wbc.deploy.sim import SimRobot
from atros_wbc.robot.constants import ASSETS_DIR


def _controller():
    from atros_wbc.baseline.safety import SafeActionController
    from atros_wbc.policy.runtime import PolicyRuntime

    return SafeActionController(PolicyRuntime(ASSETS_DIR / "policies" / "hybrid"))


def benchmark_crc(repeats: int = 2000) -> dict[str, float]:
    """Per-message CRC time [ms] of the SDK's ``CRC().Crc`` and of ``message_crc`` on the same
    ``LowCmd_`` / ``LowState_``, interleaved in rounds (a noisy machine slows both alike)."""
    from atros_wbc.deploy import unitree as U
    from atros_wbc.deploy.interface import damping_command

    sdk = U.load_sdk()
    out: dict[str, float] = {}
    messages = {"lowcmd": U.encode_lowcmd(damping_command()), "lowstate": sdk.default_lowstate()}
    for name, msg in messages.items():
        best = {"sdk": np.inf, "ours": np.inf}
        for _ in range(5):
            for key, crc in (("sdk", sdk.crc.Crc), ("ours", U.message_crc)):
                t0 = time.perf_counter()
                for _ in range(repeats // 5):
                    crc(msg)
                best[key] = min(best[key], (time.perf_counter() - t0) / (repeats // 5) * 1e3)
        out[f"crc_{name}_sdk_ms"] = best["sdk"]
        out[f"crc_{name}_ms"] = best["ours"]
        out[f"crc_{name}_speedup"] = best["sdk"] / best["ours"]
    return out


def benchmark_wire(repeats: int = 1000) -> dict[str, float]:
    """Per-message time [ms] of building and of reading a serialized ``LowState_`` /
    ``LowCmd_``: the SDK's way (an IDL object: ``encode_*`` then cyclonedds-python's
    ``serialize``; ``deserialize`` then ``crc_ok`` and ``decode_*``, keys ``wire_*_sdk_ms``)
    and the wire codec's (:class:`~atros_wbc.deploy.unitree.LowStateEncoder` /
    ``LowCmdEncoder``, ``lowstate_from_wire`` / ``lowcmd_from_wire``, keys ``wire_*_ms``), the
    same bytes; interleaved in rounds, best of 5, plus the speed-ups."""
    from atros_wbc.deploy import unitree as U
    from atros_wbc.deploy.interface import damping_command

    sdk = U.load_sdk()
    state = SimRobot().read()  # lying at t = 0, sensor noise: every field nonzero
    command = damping_command()
    state_encoder, command_encoder = U.LowStateEncoder(), U.LowCmdEncoder()
    state_bytes, command_bytes = state_encoder.encode(state), command_encoder.encode(command)

    def sdk_read_state() -> None:
        msg = sdk.LowState_.deserialize(state_bytes)
        U.crc_ok(msg)
        U.decode_lowstate(msg)

    def sdk_read_command() -> None:
        msg = sdk.LowCmd_.deserialize(command_bytes)
        U.crc_ok(msg)
        U.decode_lowcmd(msg)

    cases = {
        "lowstate_encode": (
            lambda: U.encode_lowstate(state).serialize(),
            lambda: state_encoder.encode(state),
        ),
        "lowstate_decode": (sdk_read_state, lambda: U.lowstate_from_wire(state_bytes)),
        "lowcmd_encode": (
            lambda: U.encode_lowcmd(command).serialize(),
            lambda: command_encoder.encode(command),
        ),
        "lowcmd_decode": (sdk_read_command, lambda: U.lowcmd_from_wire(command_bytes)),
    }
    out: dict[str, float] = {}
    n = max(1, repeats // 5)
    for name, (sdk_way, wire_way) in cases.items():
        best = {"sdk": np.inf, "wire": np.inf}
        for _ in range(5):
            for key, fn in (("sdk", sdk_way), ("wire", wire_way)):
                t0 = time.perf_counter()
                for _ in range(n):
                    fn()
                best[key] = min(best[key], (time.perf_counter() - t0) / n * 1e3)
        out[f"wire_{name}_sdk_ms"] = best["sdk"]
        out[f"wire_{name}_ms"] = best["wire"]
        out[f"wire_{name}_speedup"] = best["sdk"] / best["wire"]
    return out


def bridge_figures(bridge: dict[str, Any]) -> dict[str, float]:
    """The sim-to-sim bridge's figures from its counters (a
    :class:`~atros_wbc.deploy.bridge.BridgeStats` as a dict): ``states_per_s`` (``rt/lowstate``
    published per wall second), ``realtime_factor`` (simulated over wall time: 1 is real time,
    below 1 the physics fell behind), ``publish_ms`` (wall time per state: read, encode,
    write) and ``physics_ms`` (wall time per 1 kHz physics step, motor law included)."""
    wall = max(float(bridge["wall_time"]), 1e-9)
    states = max(int(bridge["states_published"]), 1)
    steps = max(float(bridge["sim_time"]) / 0.001, 1.0)
    return {
        "states_per_s": float(bridge["states_published"]) / wall,
        "realtime_factor": float(bridge["sim_time"]) / wall,
        "publish_ms": float(bridge["publish_wall_s"]) / states * 1e3,
        "physics_ms": float(bridge["physics_wall_s"]) / steps * 1e3,
    }


def benchmark_bridge(duration_s: float = 3.0, state_rate_hz: float = 500.0) -> dict[str, float]:
    """The sim-to-sim bridge alone: its process (``python -m atros_wbc.deploy.bridge``, flat,
    lying, ``--state-rate state_rate_hz``) runs ``duration_s`` [s] with no deployment loop
    while a :class:`~atros_wbc.deploy.unitree.Go2WRobot` in this process only receives.
    Returns :func:`bridge_figures` plus ``received_per_s`` (good states arriving here per
    second, over the run's first 80 % from the first state). On this process's DDS channels
    when they are initialized (they are one per process), else on ``lo`` and the domain
    ``open_backend("sim-dds")`` picks."""
    from atros_wbc.deploy.unitree import Go2WRobot, channels_config

    domain, interface = channels_config() or ((os.getpid() % 200) + 20, "lo")
    robot = Go2WRobot(interface=interface or "lo", domain=domain)
    bridge = subprocess.Popen(
        [sys.executable, "-m", "atros_wbc.deploy.bridge", "--interface", interface or "lo",
         "--domain", str(domain), "--duration", f"{duration_s:g}",
         "--state-rate", f"{state_rate_hz:g}"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        if robot.wait_for_state(30.0) is None:
            raise RuntimeError("the bridge published no state within 30 s")
        n0, t0 = robot.received, time.perf_counter()
        time.sleep(0.8 * duration_s)  # inside the bridge's run (it started at its first state)
        received = (robot.received - n0) / (time.perf_counter() - t0)
        out, _ = bridge.communicate(timeout=duration_s + 30.0)
    finally:
        robot.close()
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate()
    stats = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    return {**bridge_figures(stats), "received_per_s": received}


class LockstepStamps:
    """Wall-clock stamps [s, ``time.perf_counter``] of a :class:`SimRobot`'s reads (the start of
    each) and physics steps (start, end), recorded by wrapping the instance's ``read`` and
    ``step``; the deployment loop calls both unchanged."""

    def __init__(self, sim: SimRobot) -> None:
        self.reads: list[float] = []
        self.steps: list[tuple[float, float]] = []
        read, step = sim.read, sim.step

        def timed_read():
            self.reads.append(time.perf_counter())
            return read()

        def timed_step(duration: float) -> None:
            start = time.perf_counter()
            step(duration)
            self.steps.append((start, time.perf_counter()))

        sim.read = timed_read  # type: ignore[method-assign]
        sim.step = timed_step  # type: ignore[method-assign]


def tick_work_ms(
    reads_s: Sequence[float], steps_s: Sequence[tuple[float, float]], ticks: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-tick compute and physics [ms] of a lockstep run from its stamps [s].

    ``reads_s``: the start of every state read, in order; the loop's ``ticks`` ticks read once
    each, so they are the last ``ticks`` reads (earlier ones, the wait for the first state, are
    not ticks). ``steps_s``: (start, end) of every physics step. Tick ``i`` spans from its read
    to tick ``i + 1``'s read; its physics is the steps that start inside that span, its compute
    the span less that physics. Returns ``(compute, physics)``, ``ticks - 1`` each (the last
    tick has no next read to close its span).
    """
    if ticks < 2:
        return np.zeros(0), np.zeros(0)
    reads = np.asarray(reads_s, dtype=float)
    if reads.size < ticks:
        raise ValueError(f"{reads.size} reads for {ticks} ticks: every tick reads once")
    reads = reads[-ticks:]
    steps = np.asarray(steps_s, dtype=float).reshape(-1, 2)
    done = np.concatenate([[0.0], np.cumsum(steps[:, 1] - steps[:, 0])])
    first = np.searchsorted(steps[:, 0], reads)  # first step starting at or after each read
    physics = done[first[1:]] - done[first[:-1]]
    compute = np.diff(reads) - physics
    return compute * 1e3, physics * 1e3


def lockstep_compute(
    duration_s: float, config: LoopConfig | None = None, controller: Controller | None = None
) -> dict[str, float]:
    """The loop's own compute per tick [ms] in lockstep simulation, physics stamped separately
    (:func:`tick_work_ms`): all ticks, and the ticks that run the controller (every 10th in
    the policy phase at 500 Hz / 50 Hz), each as median and 99th percentile; the physics per
    tick (two 1 kHz steps of :class:`SimRobot`) likewise; and the sample counts.
    ``duration_s`` [s] of policy control after 1 s of stand-up and 0.5 s of settling unless
    ``config`` says otherwise; ``controller``: the shipped hybrid policy behind its safety
    filter by default."""
    config = config or LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=duration_s)
    backend = open_backend("sim")
    try:
        sim = backend.sim
        assert sim is not None
        stamps = LockstepStamps(sim)
        loop = DeployLoop(sim, controller or _controller(), _command, config, backend.clock)
        result = loop.run()
    finally:
        backend.close()
    ticks = len(result.tick_times)
    compute, physics = tick_work_ms(stamps.reads, stamps.steps, ticks)
    index = np.arange(ticks - 1)
    phase = result.phase[:-1]
    policy = (phase == "policy") & (index % loop.ticks_per_policy == 0)
    # the controlled ending's ticks (stop: the policy again; lie-down: the stand-up's work)
    # are left out, so that the figures are those of the phases the run was asked for
    kept = ~np.isin(phase, ("stop", "liedown"))
    compute, physics, policy = compute[kept], physics[kept], policy[kept]
    out: dict[str, float] = {"loop_ticks": float(compute.size)}
    for name, samples in (
        ("loop_compute", compute),
        ("loop_compute_policy_tick", compute[policy]),
        ("loop_physics", physics),
    ):
        out[f"{name}_p50_ms"] = float(np.percentile(samples, 50))
        out[f"{name}_p99_ms"] = float(np.percentile(samples, 99))
    out["loop_policy_ticks"] = float(policy.sum())
    return out


def _command(t: float) -> np.ndarray:
    """The benchmark's velocity command [m/s, m/s, rad/s] at policy time ``t`` [s]: forward,
    ramped to 1 m/s over 2 s."""
    return np.array([min(0.5 * t, 1.0), 0.0, 0.0])


def benchmark_deploy(
    duration_s: float = 10.0, backends: tuple[str, ...] = ("sim", "sim-dds")
) -> dict[str, float | str]:
    """Run the loop ``duration_s`` s of policy control in lockstep (compute per tick) and per
    real-time backend in ``backends``; returns the figures (see the module docstring)."""
    config = LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=duration_s)
    out: dict[str, float | str] = {"rate_hz": config.rate_hz, "policy_s": duration_s}
    out.update(lockstep_compute(duration_s, config))

    for name in backends:
        backend = open_backend(name, realtime=True)
        try:
            result = DeployLoop(backend.robot, _controller(), _command, config, backend.clock).run()
            sent = getattr(backend.robot, "sent", None)
        finally:
            backend.close()
        out[f"{name}_reason"] = result.reason
        out.update({f"{name}_{k}": v for k, v in result.timing(config.period).items()})
        if result.log is not None:  # a run that ended before its policy phase drove 0 m
            pos = result.log.base_pos[result.log.time >= result.policy_start]
            moved = pos[-1, :2] - pos[0, :2] if len(pos) else np.zeros(2)
            out[f"{name}_distance_m"] = float(np.linalg.norm(moved))
        bridge = backend.meta.get("bridge")
        if bridge is not None:  # sim-dds: the command stream as it arrived at the bridge
            out[f"{name}_commands_sent"] = float(len(result.tick_times) if sent is None else sent)
            out[f"{name}_commands_received"] = float(bridge["commands_received"])
            out[f"{name}_arrival_period_p50_ms"] = float(bridge["command_arrival_p50_ms"])
            out[f"{name}_arrival_period_p99_ms"] = float(bridge["command_arrival_p99_ms"])
            out[f"{name}_arrival_period_max_ms"] = float(bridge["command_arrival_max_ms"])
            out.update({f"{name}_bridge_{k}": v for k, v in bridge_figures(bridge).items()})
    if "sim-dds" in backends:
        bridge_s = min(3.0, max(1.0, duration_s))  # s per bridge-alone run
        for key, rate in (("alone", 500.0), ("2khz", 2000.0)):
            figures = benchmark_bridge(bridge_s, rate)
            out.update({f"bridge_{key}_{k}": v for k, v in figures.items()})
        out.update(benchmark_wire())
        out.update(benchmark_crc())
    return out
