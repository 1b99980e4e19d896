"""Open a deployment backend by name: the robot interface, the loop's clock, and clean-up.

* ``sim``: :class:`~atros_wbc.deploy.sim.SimRobot` in lockstep with the loop (deterministic,
  faster than real time), or paced by the wall clock (``realtime=True``).
* ``sim-dds``: the sim-to-sim bridge (:mod:`atros_wbc.deploy.bridge`) in a separate process on
  the loopback interface, reached through :class:`~atros_wbc.deploy.unitree.Go2WRobot`: the
  hardware code path, end to end, with real DDS traffic.
* ``go2w``: the robot over the Unitree SDK2 (DDS domain 0 on the robot's network interface),
  after releasing the robot's built-in motion service.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from atros_wbc.deploy.interface import LowState, RobotInterface
from atros_wbc.deploy.loop import Clock, WallClock
from atros_wbc.deploy.sim import SimClock, SimRobot, SimRobotConfig

BACKENDS: tuple[str, ...] = ("sim", "sim-dds", "go2w")
BRIDGE_START_TIMEOUT_S = 30.0
"""How long ``sim-dds`` waits for the bridge process's first state [s] (wall clock)."""


@dataclass
class Backend:
    """An opened backend. Call :meth:`close` (after the loop left the motors damped)."""

    name: str
    robot: RobotInterface
    clock: Clock
    mass: float  # kg, for the cost of transport
    meta: dict[str, Any] = field(default_factory=dict)
    cleanup: Callable[[], None] = lambda: None
    sim: SimRobot | None = None  # the in-process simulation (``sim`` only)

    def close(self) -> None:
        try:
            self.robot.close()
        finally:
            self.cleanup()


class WallPacedSim:
    """A :class:`SimRobot` whose physics follows the wall clock: each ``read`` first steps it up
    to the time elapsed since construction (the robot keeps moving while the loop computes)."""

    def __init__(self, sim: SimRobot) -> None:
        self.sim = sim
        self._t0 = time.perf_counter()

    def read(self) -> LowState:
        self.sim.step(time.perf_counter() - self._t0 - self.sim.time)
        return self.sim.read()

    def write(self, command) -> None:
        self.sim.write(command)

    def close(self) -> None:
        self.sim.close()


def open_backend(
    name: str,
    *,
    scenario: str = "flat",
    seed: int = 0,
    realtime: bool = False,
    interface: str | None = None,
    domain: int | None = None,
    release_motion_service: bool = True,
) -> Backend:
    """Open backend ``name`` (one of :data:`BACKENDS`)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; valid: {', '.join(BACKENDS)}")
    if name == "sim":
        sim = SimRobot(SimRobotConfig(scenario=scenario, seed=seed))
        meta = {"backend": "sim", "scenario": scenario, "physics_hz": 1.0 / sim.config.physics_dt}
        if realtime:
            return Backend(name, WallPacedSim(sim), WallClock(), sim.mass, meta, sim=sim)
        return Backend(name, sim, SimClock(sim), sim.mass, meta, sim=sim)

    from atros_wbc.deploy.unitree import Go2WRobot

    mass = SimRobot.robot_mass()
    if name == "sim-dds":
        SimRobotConfig(scenario=scenario, seed=seed)  # the bridge's settings, checked first
        interface = interface or "lo"
        domain = (os.getpid() % 200) + 20 if domain is None else domain
        bridge = subprocess.Popen(
            [sys.executable, "-m", "atros_wbc.deploy.bridge", "--scenario", scenario,
             "--interface", interface, "--domain", str(domain), "--seed", str(seed)],
            stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        meta = {
            "backend": "sim-dds",
            "scenario": scenario,
            "interface": interface,
            "domain": domain,
        }

        def stop_bridge() -> None:
            """Stop the bridge; its counters (incl. the ground-truth distance) go to
            ``meta["bridge"]``."""
            bridge.terminate()
            try:
                out, _ = bridge.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                bridge.kill()
                out, _ = bridge.communicate()
            lines = [line for line in (out or "").splitlines() if line.startswith("{")]
            if lines:
                meta["bridge"] = json.loads(lines[-1])

        try:
            robot = Go2WRobot(interface=interface, domain=domain)
        except BaseException:
            stop_bridge()
            raise
        # the bridge process starts its simulation (imports, model, DDS) before it publishes:
        # wait for that here, so the loop's first-state watchdog times the robot, not the start
        deadline = time.perf_counter() + BRIDGE_START_TIMEOUT_S
        while robot.wait_for_state(0.05) is None:
            code = bridge.poll()
            if code is None and time.perf_counter() < deadline:
                continue
            robot.close()
            stop_bridge()
            exited = "" if code is None else f" (the bridge exited with code {code})"
            raise RuntimeError(
                f"the sim-dds bridge published no robot state on {interface!r}, domain {domain}, "
                f"within {BRIDGE_START_TIMEOUT_S:g} s{exited}"
            )
        return Backend(name, robot, WallClock(), mass, meta, cleanup=stop_bridge)

    if interface is None:
        raise ValueError(
            "the go2w backend needs --interface (the NIC wired to the robot, e.g. eth0)"
        )
    if release_motion_service:
        from atros_wbc.deploy.unitree import release_motion_service as release

        Go2WRobot.initialize_channels(interface=interface, domain=0 if domain is None else domain)
        release()
    robot = Go2WRobot(interface=interface, domain=0 if domain is None else domain)
    meta = {"backend": "go2w", "interface": interface}
    return Backend(name, robot, WallClock(), mass, meta)
