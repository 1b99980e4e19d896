"""Deployment loop timing: the loop's own compute per tick, the command stream's period and jitter
in real time, and the command stream as it arrives at the robot's side.

* ``loop_compute_*``: lockstep simulation (:class:`~atros_wbc.deploy.sim.SimClock`, no waiting).
  Every read of the state and every physics step (:meth:`SimRobot.step
  <atros_wbc.deploy.sim.SimRobot.step>`: the motor law and ``mj_step`` at 1 kHz) is stamped;
  one tick's compute is the wall time from its state read to the next tick's state read less
  the physics stepped in between (:func:`tick_work_ms`), so each sample is that tick's own work
  (watchdogs, policy + safety filter on every 10th tick, torque guard, write, log, the read
  itself) and the physics is reported beside it (``loop_physics_*``). The read that
  ``DeployLoop._wait_first_state`` makes before the first tick is not a tick and is left out;
  the loop itself is run unchanged.
* ``sim`` and ``sim-dds`` (real time, :class:`~atros_wbc.deploy.loop.WallClock`): the shipped
  hybrid policy with its safety filter on flat ground, the physics stepped inside the loop's
  process (``sim``) or in the sim-to-sim bridge's own process with every state and command over
  DDS on the loopback interface (``sim-dds``: the hardware code path). ``{backend}_period_*``
  is the sender's tick period (the loop's own clock); for ``sim-dds`` the bridge also stamps
  each command's arrival at its DDS handler (``sim-dds_arrival_period_*``), what the robot's
  motor board would see. Each as median and 99th percentile [ms], plus the 99th percentile of
  the period's deviation from nominal (jitter) and the share of periods more than one period
  late.
* The message CRC (:func:`atros_wbc.deploy.unitree.message_crc`) against the SDK's, side by
  side (with ``sim-dds``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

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
    policy = (result.phase[:-1] == "policy") & (index % loop.ticks_per_policy == 0)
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
    if "sim-dds" in backends:
        out.update(benchmark_crc())
    return out
