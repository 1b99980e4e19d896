"""Deployment loop timing: command-stream period and jitter in real time.

Two paths, each running the shipped hybrid policy with its safety filter on flat ground:
``sim`` (the physics stepped inside the loop's process, paced by the wall clock) and
``sim-dds`` (the sim-to-sim bridge in its own process, every state and command over DDS on the
loopback interface: the hardware code path). Reported: the period's median and 99th percentile,
the 99th percentile of its deviation from nominal (jitter), the share of periods more than one
period late, and the loop's own compute per tick (p50, p99) in lockstep simulation; and the
message CRC (:func:`atros_wbc.deploy.unitree.message_crc`) against the SDK's, side by side.
"""

from __future__ import annotations

import time

import numpy as np

from atros_wbc.deploy.backends import open_backend
from atros_wbc.deploy.loop import DeployLoop, LoopConfig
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


def benchmark_deploy(duration_s: float = 10.0, backends: tuple[str, ...] = ("sim", "sim-dds")):
    """Run the loop ``duration_s`` s of policy control per backend; returns the figures."""
    config = LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=duration_s)
    out: dict[str, float | str] = {"rate_hz": config.rate_hz, "policy_s": duration_s}

    def command(t: float) -> np.ndarray:
        return np.array([min(0.5 * t, 1.0), 0.0, 0.0])

    # the loop's own work per tick (lockstep: no waiting), physics excluded
    backend = open_backend("sim")
    sim = backend.sim
    compute: list[float] = []
    step = sim.step

    def timed_step(duration: float) -> None:
        step(duration)
        compute.append(time.perf_counter())

    sim.step = timed_step  # type: ignore[method-assign]
    ticks: list[float] = []
    read = sim.read

    def timed_read():
        ticks.append(time.perf_counter())
        return read()

    sim.read = timed_read  # type: ignore[method-assign]
    DeployLoop(sim, _controller(), command, config, backend.clock).run()
    n = min(len(ticks), len(compute) - 1)
    work = (np.array(compute[1 : n + 1]) - np.array(ticks[:n])) * 1e3
    out["loop_compute_p50_ms"] = float(np.percentile(work, 50))
    out["loop_compute_p99_ms"] = float(np.percentile(work, 99))
    backend.close()

    for name in backends:
        backend = open_backend(name, realtime=True)
        try:
            result = DeployLoop(backend.robot, _controller(), command, config, backend.clock).run()
        finally:
            backend.close()
        out[f"{name}_reason"] = result.reason
        out.update({f"{name}_{k}": v for k, v in result.timing(config.period).items()})
        if result.log is not None:
            policy = result.log.time >= result.policy_start
            pos = result.log.base_pos[policy]
            out[f"{name}_distance_m"] = float(np.linalg.norm(pos[-1, :2] - pos[0, :2]))
    if "sim-dds" in backends:
        out.update(benchmark_crc())
    return out
