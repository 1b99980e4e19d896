"""Open a deployment backend by name: the robot interface, the loop's clock, and clean-up.

* ``sim``: :class:`~atros_wbc.deploy.sim.SimRobot` in lockstep with the loop (deterministic,
  faster than real time), or paced by the wall clock (``realtime=True``).
* ``sim-dds``: the sim-to-sim bridge (:mod:`atros_wbc.deploy.bridge`) in a separate process on
  the loopback interface, reached through :class:`~atros_wbc.deploy.unitree.Go2WRobot`: the
  hardware code path, end to end, with real DDS traffic. With the ``unitree-mujoco`` profile
  the bridge runs in its conformance mode (it behaves on the wire as Unitree's simulator).
* ``go2w``: whatever speaks the robot's SDK2 topics on a network interface: the robot (DDS
  domain 0), or Unitree's simulator (profile ``unitree-mujoco``,
  :mod:`atros_wbc.deploy.profiles`). Opening it waits up to ``connect_timeout_s`` (3 s) for a
  first state and says in one line what arrived when none did (nothing, or states that all
  failed the CRC check); then, where the profile asks, it releases the robot's built-in
  motion service (:func:`~atros_wbc.deploy.unitree.release_motion_service`, a few seconds at
  most) and refuses to go on when that did not succeed.

Every failure before the loop raises :class:`BackendError` (a :class:`RuntimeError`, one line),
:class:`ValueError` for arguments, or :class:`~atros_wbc.deploy.unitree.HardwareUnavailable`
(an :class:`ImportError`) without the SDK; ``experiments/deploy.py`` prints it and exits 2.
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
from atros_wbc.deploy.profiles import RobotProfile, get_profile
from atros_wbc.deploy.sim import SimClock, SimRobot, SimRobotConfig

BACKENDS: tuple[str, ...] = ("sim", "sim-dds", "go2w")
BRIDGE_START_TIMEOUT_S = 30.0
"""How long ``sim-dds`` waits for the bridge process's first state [s] (wall clock)."""
CONNECT_TIMEOUT_S = 3.0
"""How long ``go2w`` waits for the first ``rt/lowstate`` [s] (wall clock) before it reports a
missing robot."""
RELEASE_TIMEOUT_S = 3.0
"""How long ``go2w`` tries to release the motion service [s] by default."""


class BackendError(RuntimeError):
    """A backend could not be opened; the message is one line saying why."""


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
        """Close the robot link (its last :meth:`Go2WRobot.link_report
        <atros_wbc.deploy.unitree.Go2WRobot.link_report>` and state rate go to
        ``meta["link"]``, ``meta["state_rate_hz"]``), then clean up."""
        report = getattr(self.robot, "link_report", None)
        if callable(report):
            self.meta["link"] = report()
            self.meta["state_rate_hz"] = self.robot.state_rate()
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
    profile: RobotProfile | str = "go2w",
    release_motion_service: bool | None = None,
    check_crc: bool | None = None,
    release_timeout_s: float = RELEASE_TIMEOUT_S,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    say: Callable[[str], None] = lambda line: None,
) -> Backend:
    """Open backend ``name`` (one of :data:`BACKENDS`) for robot ``profile`` (a
    :class:`~atros_wbc.deploy.profiles.RobotProfile` or its name); ``check_crc`` and
    ``release_motion_service`` override the profile's choices (``None``: keep them). ``say``
    receives the progress lines a user should see (the motion service's result)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; valid: {', '.join(BACKENDS)}")
    if isinstance(profile, str):
        profile = get_profile(profile)
    profile = profile.with_overrides(check_crc, release_motion_service)
    if name == "sim":
        sim = SimRobot(SimRobotConfig(scenario=scenario, seed=seed))
        meta = {"backend": "sim", "scenario": scenario, "physics_hz": 1.0 / sim.config.physics_dt}
        if realtime:
            return Backend(name, WallPacedSim(sim), WallClock(), sim.mass, meta, sim=sim)
        return Backend(name, sim, SimClock(sim), sim.mass, meta, sim=sim)

    mass = SimRobot.robot_mass()
    if name == "sim-dds":
        return _open_sim_dds(scenario, seed, interface, domain, profile, mass)
    return _open_go2w(interface, domain, profile, release_timeout_s, connect_timeout_s, say, mass)


def _open_sim_dds(
    scenario: str,
    seed: int,
    interface: str | None,
    domain: int | None,
    profile: RobotProfile,
    mass: float,
) -> Backend:
    """The ``sim-dds`` backend: a bridge process (in its conformance mode for the
    ``unitree-mujoco`` profile) and a :class:`Go2WRobot` on it."""
    from atros_wbc.deploy.bridge import MODE_FOR_PROFILE
    from atros_wbc.deploy.unitree import Go2WRobot

    SimRobotConfig(scenario=scenario, seed=seed)  # the bridge's settings, checked first
    interface = interface or "lo"
    domain = (os.getpid() % 200) + 20 if domain is None else domain
    mode = MODE_FOR_PROFILE[profile.name]
    bridge = subprocess.Popen(
        [sys.executable, "-m", "atros_wbc.deploy.bridge", "--scenario", scenario,
         "--interface", interface, "--domain", str(domain), "--seed", str(seed), "--mode", mode],
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    meta = {
        "backend": "sim-dds",
        "scenario": scenario,
        "interface": interface,
        "domain": domain,
        "bridge_mode": mode,
        "profile": profile.name,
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
        robot = Go2WRobot(interface=interface, domain=domain, check_crc=profile.check_crc)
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
        report = robot.link_report()
        robot.close()
        stop_bridge()
        exited = "" if code is None else f" (the bridge exited with code {code})"
        raise BackendError(
            f"the sim-dds bridge published no robot state on {interface!r}, domain {domain}, "
            f"within {BRIDGE_START_TIMEOUT_S:g} s{exited}: {report}"
        )
    if mode == "unitree-mujoco":  # its robot starts in the air: stand up once it has landed
        try:
            _wait_at_rest(robot, BRIDGE_START_TIMEOUT_S)
        except BaseException:
            robot.close()
            stop_bridge()
            raise
    return Backend("sim-dds", robot, WallClock(), mass, meta, cleanup=stop_bridge)


AT_REST_SPEED = 0.1
"""Joint speed [rad/s] under which every joint counts as at rest (:func:`_wait_at_rest`)."""


def _wait_at_rest(robot: Any, timeout_s: float, hold_s: float = 0.3) -> None:
    """Wait until every joint of ``robot`` has stayed under :data:`AT_REST_SPEED` for
    ``hold_s`` [s] (the conformance bridge's robot, dropped with its motors off, lands and
    folds within about 0.5 s); :class:`BackendError` after ``timeout_s`` [s]."""
    deadline = time.perf_counter() + timeout_s
    since: float | None = None
    while time.perf_counter() < deadline:
        state = robot.read()
        now = time.perf_counter()
        if state is not None and float(abs(state.dq).max()) < AT_REST_SPEED:
            since = now if since is None else since
            if now - since >= hold_s:
                return
        else:
            since = None
        time.sleep(0.01)
    raise BackendError(f"the sim-dds bridge's robot did not come to rest within {timeout_s:g} s")


def _open_go2w(
    interface: str | None,
    domain: int | None,
    profile: RobotProfile,
    release_timeout_s: float,
    connect_timeout_s: float,
    say: Callable[[str], None],
    mass: float,
) -> Backend:
    """The ``go2w`` backend (module docstring): connect, wait for a state, release the motion
    service where the profile asks."""
    from atros_wbc.deploy.unitree import ChannelError, Go2WRobot, release_motion_service

    interface = interface or profile.interface
    if interface is None:
        raise ValueError(
            "the go2w backend needs --interface (the NIC wired to the robot, e.g. eth0)"
        )
    domain = profile.domain if domain is None else domain
    where = f"on {interface!r}, domain {domain}"
    try:
        robot = Go2WRobot(interface=interface, domain=domain, check_crc=profile.check_crc)
    except ChannelError as exc:
        raise BackendError(str(exc)) from exc
    except ImportError:
        raise
    except Exception as exc:  # cyclonedds' own errors: one line, not a traceback
        raise BackendError(
            f"DDS endpoints {where} could not be created: {type(exc).__name__}: {exc}"
        ) from exc
    try:
        if robot.wait_for_state(connect_timeout_s) is None:
            raise BackendError(_no_state_message(robot, where, connect_timeout_s))
        meta: dict[str, Any] = {
            "backend": "go2w",
            "interface": interface,
            "domain": domain,
            "profile": profile.name,
            "check_crc": profile.check_crc,
        }
        if profile.release_motion_service:
            result = release_motion_service(timeout_s=release_timeout_s)
            meta["motion_service"] = result.message()
            if not result.released:
                raise BackendError(
                    f"{result.message()}; not starting (a motion service still running would "
                    f"fight our commands): retry, or pass --release-motion off where none runs "
                    f"(a simulator)"
                )
            say(result.message())
        else:
            meta["motion_service"] = "not released (--release-motion off or the profile)"
    except BaseException:
        robot.close()
        raise
    return Backend("go2w", robot, WallClock(), mass, meta)


def _no_state_message(robot: Any, where: str, timeout_s: float) -> str:
    """One line for a ``go2w`` backend that got no usable state within ``timeout_s``."""
    report = robot.link_report()
    if robot.crc_errors and not robot.received:
        hint = (
            "; for such a sender (Unitree's simulator) pass --crc off or --robot unitree-mujoco"
            if robot.zero_crc == robot.crc_errors
            else "; the sender's CRC differs from the robot's (another message layout?)"
        )
        return f"{report} ({where}, {timeout_s:g} s){hint}"
    if report.startswith("no rt/lowstate"):
        return (
            f"no robot state {where} within {timeout_s:g} s: {report} (is the robot on and "
            f"wired to this interface, or the simulator running on this domain?)"
        )
    return f"no usable robot state {where} within {timeout_s:g} s: {report}"
