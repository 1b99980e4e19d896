"""The deployment control loop: stand up, run the policy behind its safety layer, stream motor
commands, and fall back to damping on any fault.

Timeline (loop time ``t`` from the first tick; command stream at ``rate_hz``, 500 Hz default):

1. ``standup_s``: joint targets interpolate (half cosine) from the measured pose to the default
   pose with the standing gains (``STAND_KP``/``STAND_KD``), wheels braked by damping;
2. ``settle_s``: hold the default pose;
3. policy phase (``duration_s``): every ``control_dt`` (50 Hz) the controller maps the state and
   the velocity command to a :class:`~atros_wbc.control.MotorCommand`; every tick the latest one
   is torque-guarded (:func:`limit_torque`) at the measured state and written;
4. the controlled ending, as on a robot: **stop** (the policy goes on while its velocity
   command ramps from its last value to zero at ``stop_decel`` [m/s^2, rad/s^2 for the yaw
   rate], then holds zero until the wheels are still: every wheel's rim speed under
   ``still_speed`` for ``still_for_s``, or ``still_timeout_s`` after the ramp), then **lie
   down** (``liedown_s``: targets interpolate, half cosine, from the measured pose to the
   lying pose :data:`~atros_wbc.deploy.interface.LYING_JOINT_POS` with the standing gains,
   wheels damped);
5. ``damping_s`` of damping (:func:`~atros_wbc.deploy.interface.damping_command`), then return.
   The motors are left damped.

Watchdogs (checked every tick, in every phase; any one ends in 5 at once, skipping 4, with the
fault named in the result): stale state (no new state for ``stale_after_s``, 50 ms = 2.5
policy periods, so the damping command goes out within 52 ms of the last state; a state's age
is measured on the host's receive clock, ``LowState.received``, where the backend sets it, as
the DDS backend does, else by whether the state's ``stamp`` advances), non-finite state or
command, a safety-solver failure, tilt past ``max_tilt_deg``, and Ctrl-C. (Three 500 Hz
periods, 6 ms, was tripped by ordinary scheduling gaps of a Python process on a busy 2-core
machine: 7.6 ms measured over DDS.) Every command written passes the torque guard
(:func:`limit_torque`) with the drivers' current limits ``LoopConfig.torque_limit``. The run
is logged in the shared trajectory schema at the command rate
(:class:`~atros_wbc.recorder.TrajectoryRecorder`).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from atros_wbc.control import Controller, MotorCommand
from atros_wbc.deploy.interface import (
    LYING_JOINT_POS,
    LowState,
    RobotInterface,
    damping_command,
)
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot.actuation import motor_law, torque_limits
from atros_wbc.robot.constants import (
    DEFAULT_JOINT_POS,
    LEG_MASK,
    LOWLEVEL_DT,
    NUM_JOINTS,
    STAND_KD,
    STAND_KP,
    TORQUE_LIMIT,
    WHEEL_IDS,
    WHEEL_RADIUS,
)
from atros_wbc.robot.state import quat_rotate
from atros_wbc.trajectory import TrajectoryLog

FAULTS: tuple[str, ...] = (
    "stale_state",
    "non_finite",
    "safety_failure",
    "tilt",
    "interrupted",
    "terminated",
    "exception",
)
"""Reasons a run ends in damping before its time ("completed" otherwise): ``terminated`` is
SIGTERM, ``exception`` any error raised inside the loop (controller, robot read or write)."""
PHASES: tuple[str, ...] = ("standup", "policy", "stop", "liedown", "damping")
"""The phase of each tick (``DeployResult.phase``): stand-up and settling, the policy, the
controlled ending's stop and lie-down, damping."""


class TerminatedError(Exception):
    """SIGTERM, raised in the loop's thread so that the run ends in damping."""


def _on_sigterm(signum, frame) -> None:
    raise TerminatedError("SIGTERM")


@dataclass(frozen=True)
class LoopConfig:
    """Rates, phase lengths [s] and watchdog limits of :class:`DeployLoop`."""

    rate_hz: float = 1.0 / LOWLEVEL_DT  # command stream (the robot's low-level rate, 500 Hz)
    standup_s: float = 2.0
    settle_s: float = 1.0
    duration_s: float = 10.0  # policy phase
    damping_s: float = 0.5
    stale_after_s: float = 0.05  # s without a new state sample: stale (2.5 policy periods)
    max_tilt_deg: float = 50.0
    first_state_timeout_s: float = 2.0  # how long to wait for the robot's first state
    # the controlled ending (module docstring, 4)
    stop_decel: float = 1.0  # m/s^2 (vx, vy) and rad/s^2 (yaw rate): the command's ramp to 0
    still_speed: float = 0.05  # m/s: every wheel's rim speed |dq| r under this is still
    still_for_s: float = 0.3  # s the wheels must stay still before lying down
    still_timeout_s: float = 3.0  # s after the ramp: lie down even if not still by then
    liedown_s: float = 2.0  # s from the standing pose to the lying pose (0: damp standing)
    torque_limit: tuple[float, ...] = tuple(TORQUE_LIMIT.tolist())
    """The drivers' current limits [N m], model order, that the torque guard keeps every written
    command inside (a robot profile's, :mod:`atros_wbc.deploy.profiles`; never above the
    motors' :data:`~atros_wbc.robot.constants.TORQUE_LIMIT`)."""

    def __post_init__(self) -> None:
        if not 50.0 <= self.rate_hz <= 2000.0:
            raise ValueError(f"rate_hz must be in [50, 2000] Hz, got {self.rate_hz}")
        for name in ("standup_s", "settle_s", "duration_s", "damping_s", "still_for_s",
                     "still_timeout_s", "liedown_s"):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ValueError(f"LoopConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("stop_decel", "still_speed"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"LoopConfig.{name} must be > 0, got {getattr(self, name)}")
        limit = np.asarray(self.torque_limit, dtype=float)
        if limit.shape != (NUM_JOINTS,) or not np.all((limit > 0.0) & (limit <= TORQUE_LIMIT)):
            raise ValueError(
                f"LoopConfig.torque_limit must be {NUM_JOINTS} values in (0, TORQUE_LIMIT] N m, "
                f"got {self.torque_limit}"
            )
        if not self.period < self.stale_after_s <= 0.055:
            raise ValueError(
                f"stale_after_s must be in (one command period, 0.055 s] so that the motors are "
                f"damped within 60 ms of the last state, got {self.stale_after_s}"
            )

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def tau_limit(self) -> np.ndarray:
        """:attr:`torque_limit` as a ``(16,)`` array [N m]."""
        return np.array(self.torque_limit, dtype=float)


class Clock(Protocol):
    """The loop's time source: :class:`WallClock` on a robot, ``SimClock`` in lockstep."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Real time (``time.perf_counter``): sleeps to just before the deadline, then spins."""

    def __init__(self, spin_s: float = 0.0004) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < t:
            pass


def limit_torque(
    command: MotorCommand, q: np.ndarray, dq: np.ndarray, tau_limit: np.ndarray = TORQUE_LIMIT
) -> MotorCommand:
    """The command whose motor law at the measured ``q`` [rad], ``dq`` [rad/s] (model order)
    stays inside the drivers' torque-speed envelope ``[tau_lo(dq), tau_hi(dq)]``
    (:func:`~atros_wbc.robot.actuation.torque_limits`, current limit ``tau_limit`` [N m]).

    Where ``kp (q* - q) + kd (dq* - dq) + tau_ff`` leaves the envelope, the position target
    moves (joints with kp > 0), else the velocity target (kd > 0), else the feed-forward, by
    exactly the excess, so that the law there equals the torque the drivers would clip it to;
    commands inside the envelope are returned unchanged (the same object).
    """
    tau = motor_law(q, dq, command.q, command.dq, command.kp, command.kd, command.tau)
    lo, hi = torque_limits(np.asarray(dq, dtype=float), tau_limit)
    excess = np.clip(tau, lo, hi) - tau
    if not np.any(excess):
        return command
    kp, kd = np.asarray(command.kp, float), np.asarray(command.kd, float)
    by_q, by_dq = kp > 0.0, (kp <= 0.0) & (kd > 0.0)
    by_tau = ~(by_q | by_dq)
    return MotorCommand(
        q=command.q + np.where(by_q, excess / np.where(by_q, kp, 1.0), 0.0),
        dq=command.dq + np.where(by_dq, excess / np.where(by_dq, kd, 1.0), 0.0),
        kp=kp.copy(),
        kd=kd.copy(),
        tau=command.tau + np.where(by_tau, excess, 0.0),
    )


class Watchdog:
    """Stale, non-finite and tilted states. ``check`` returns ``(fault, detail)`` or ``None``.

    A state's freshness: where the backend stamps its arrival (``LowState.received``, the
    host's clock), its age is ``now`` less that arrival, with ``origin`` [s] the clock time of
    loop time 0; otherwise a state is new when its ``stamp`` changed since the last check, and
    its age counts from that check. ``now`` [s] is loop time."""

    def __init__(self, stale_after_s: float, max_tilt_deg: float, origin: float = 0.0) -> None:
        self.stale_after_s = stale_after_s
        self.min_up = float(np.cos(np.radians(max_tilt_deg)))
        self.max_tilt_deg = max_tilt_deg
        self.origin = origin
        self.last_stamp: float | None = None
        self.last_fresh: float | None = None

    def check(self, state: LowState | None, now: float) -> tuple[str, str] | None:
        if self.last_fresh is None:
            self.last_fresh = now
        if state is not None and state.received is not None:
            self.last_fresh = state.received - self.origin
        elif state is not None and state.stamp != self.last_stamp:
            self.last_stamp, self.last_fresh = state.stamp, now
        age = now - self.last_fresh
        if age > self.stale_after_s:
            return "stale_state", f"no new robot state for {age * 1e3:.1f} ms"
        if state is None:
            return None
        if not state.is_finite():
            return "non_finite", "non-finite value in the robot state"
        w, x, y, z = state.quat
        up = 1.0 - 2.0 * (x * x + y * y)  # world z seen in the base frame, z component
        if up < self.min_up:
            tilt = np.degrees(np.arccos(np.clip(up, -1.0, 1.0)))
            return "tilt", f"base tilted {tilt:.0f} deg (limit {self.max_tilt_deg:.0f})"
        return None


@dataclass
class DeployResult:
    """What a run did. Times are loop times [s] from the first tick."""

    reason: str  # "completed" or one of FAULTS
    detail: str
    log: TrajectoryLog | None  # the state at every tick (None if no state ever arrived)
    tick_times: np.ndarray  # (K,) s, when each tick started (clock time minus the first)
    written: dict[str, np.ndarray] = field(default_factory=dict)  # q, dq, kp, kd, tau (K, 16)
    measured: dict[str, np.ndarray] = field(default_factory=dict)  # q, dq at each write (K, 16)
    phase: np.ndarray = field(default_factory=lambda: np.array([], dtype="<U8"))  # (K,)
    fault_time: float | None = None
    damping_time: float | None = None  # first damping write after the fault / the run
    policy_start: float | None = None
    interventions: int = 0  # policy steps where the safety filter changed the action
    policy_steps: int = 0
    stop_time: float | None = None  # the controlled ending's stop began (None: not reached)
    still_time: float | None = None  # the wheels were judged still (None: not, or timed out)
    liedown_time: float | None = None  # the lie-down began

    def policy_log(self) -> TrajectoryLog | None:
        """The log of the policy phase alone, from :attr:`policy_start` to the controlled
        ending's stop or the first damping write (the stand-up, the settling and the ending
        that follows every run left out: the energy and the cost of transport of the commanded
        run, not of the shutdown). ``None`` when the policy never ran."""
        if self.log is None or self.policy_start is None:
            return None
        ends = [t for t in (self.stop_time, self.damping_time) if t is not None]
        end = self.log.time[-1] if not ends else min(ends)
        ran = (self.log.time >= self.policy_start) & (self.log.time < end)
        if ran.sum() < 2:
            return None
        return self.log.slice_mask(ran)

    @property
    def periods(self) -> np.ndarray:
        """Tick-to-tick periods [s]."""
        return np.diff(self.tick_times)

    def timing(self, nominal_s: float) -> dict[str, float]:
        """Command-period percentiles [ms], jitter (deviation from ``nominal_s``) percentiles
        [ms] and the share of periods more than one period late."""
        ms = self.periods * 1e3
        jitter = np.abs(ms - nominal_s * 1e3)
        return {
            "period_p50_ms": float(np.percentile(ms, 50)),
            "period_p99_ms": float(np.percentile(ms, 99)),
            "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)),
            "late_share": float(np.mean(ms > 2 * nominal_s * 1e3)),
        }


class DeployLoop:
    """Runs ``controller`` on ``robot``; see the module docstring for the timeline."""

    def __init__(
        self,
        robot: RobotInterface,
        controller: Controller,
        commands: Callable[[float], np.ndarray],
        config: LoopConfig | None = None,
        clock: Clock | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.robot, self.controller, self.commands = robot, controller, commands
        self.config = config or LoopConfig()
        self.clock = clock or WallClock()
        self.meta = dict(meta or {})
        per_policy = self.controller.control_dt * self.config.rate_hz
        self.ticks_per_policy = round(per_policy)
        if abs(per_policy - self.ticks_per_policy) > 1e-6 or self.ticks_per_policy < 1:
            raise ValueError(
                f"the controller period {self.controller.control_dt} s is not a whole number of "
                f"command periods at {self.config.rate_hz} Hz"
            )

    # -----------------------------------------------------------------------------------------
    def run(self) -> DeployResult:
        cfg, clock = self.config, self.clock
        period = cfg.period
        standup_end = cfg.standup_s
        policy_start = standup_end + cfg.settle_s
        policy_end = policy_start + cfg.duration_s
        tau_limit = cfg.tau_limit
        rec = _Recorder()
        damping = damping_command()
        t0 = clock.now()
        if self._wait_first_state(t0) is None:
            self.robot.write(damping)
            report = getattr(self.robot, "link_report", None)
            why = f": {report()}" if callable(report) else ""
            return DeployResult(
                "stale_state",
                f"no robot state within {cfg.first_state_timeout_s} s{why}",
                None,
                np.zeros(0),
            )
        t0 = clock.now()
        watchdog = Watchdog(cfg.stale_after_s, cfg.max_tilt_deg, origin=t0)
        self.meta["clock_origin_s"] = t0  # loop time 0 on the backend's clock
        start_q: np.ndarray | None = None
        current: MotorCommand = damping
        reason, detail = "completed", ""
        fault_time = damping_time = None
        interventions = policy_steps = 0
        stage = "standup"  # standup, policy, stop, liedown (damping: ending_at is set)
        stop_time = still_time = liedown_time = None
        ramp_from, ramp_s = np.zeros(3), 0.0  # the stop's ramp: command [m/s, rad/s], length
        still_since: float | None = None
        liedown_q: np.ndarray | None = None
        k = 0
        ending_at: float | None = None  # loop time when damping ends
        main_thread = threading.current_thread() is threading.main_thread()
        previous_sigterm = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
        while True:
            t_nominal = k * period
            try:
                clock.sleep_until(t0 + t_nominal)
                now = clock.now() - t0
                if ending_at is not None and now >= ending_at:
                    break
                state = self.robot.read()
                phase = "damping"
                if ending_at is None:
                    fault = watchdog.check(state, now)
                    if fault is not None:
                        (reason, detail), fault_time = fault, now
                        ending_at = now + cfg.damping_s
                if ending_at is None:
                    assert state is not None
                    if start_q is None:
                        start_q = np.array(state.q, dtype=float)
                    if stage == "standup" and now >= policy_start:
                        stage = "policy"
                    if stage == "policy" and now >= policy_end:
                        stage, stop_time = "stop", now
                        ramp_from = np.array(rec.command, dtype=float)
                        ramp_s = float(np.max(np.abs(ramp_from))) / cfg.stop_decel
                    if stage == "stop" and now >= stop_time + ramp_s:
                        if not _wheels_still(state, cfg.still_speed):
                            still_since = None
                        elif still_since is None:
                            still_since = now
                        if still_since is not None and now - still_since >= cfg.still_for_s:
                            stage, still_time = "liedown", now
                        elif now - (stop_time + ramp_s) >= cfg.still_timeout_s:
                            stage = "liedown"
                        if stage == "liedown":
                            liedown_time, liedown_q = now, np.array(state.q, dtype=float)
                    if stage == "liedown" and now >= liedown_time + cfg.liedown_s:
                        ending_at = now + cfg.damping_s  # lying: damp (reason "completed")
                if ending_at is None:
                    phase = stage
                    if stage == "standup":
                        current = _pose_command(start_q, DEFAULT_JOINT_POS,
                                                min(now / max(standup_end, 1e-9), 1.0))  # fmt: skip
                    elif stage == "liedown":
                        progress = min((now - liedown_time) / max(cfg.liedown_s, 1e-9), 1.0)
                        current = _pose_command(liedown_q, LYING_JOINT_POS, progress)
                    elif k % self.ticks_per_policy == 0 or policy_steps == 0:  # policy, stop
                        robot_state = state.robot_state()
                        if policy_steps == 0:
                            self.controller.reset(robot_state)
                        if stage == "policy":
                            rec.command = self.commands(now - policy_start)  # held until next
                        else:  # stop: the last command ramped to zero
                            left = 1.0 - (now - stop_time) / ramp_s if ramp_s > 0 else 0.0
                            rec.command = ramp_from * max(left, 0.0)
                        current = self.controller.act(robot_state, rec.command)
                        policy_steps += 1
                        report = getattr(self.controller, "last_report", None)
                        if report is not None:
                            interventions += int(report.intervened)
                            if report.solver_failed:
                                reason, detail = "safety_failure", "the safety QP failed"
                            elif report.fallback is not None:
                                reason, detail = "non_finite", f"safety: {report.fallback}"
                        if reason == "completed" and not current.is_finite():
                            reason, detail = "non_finite", "non-finite motor command"
                        if reason != "completed":
                            fault_time, ending_at = now, now + cfg.damping_s
                            phase, current = "damping", damping
                    out = current if phase != "damping" else damping
                else:
                    out = damping
                if state is not None and state.is_finite():  # the drivers' limits, at 500 Hz
                    out = limit_torque(out, np.asarray(state.q), np.asarray(state.dq), tau_limit)
                self.robot.write(out)
                if phase == "damping" and damping_time is None:
                    damping_time = now
                rec.add(now, state, out, phase, self._velocity_estimate())
            except (KeyboardInterrupt, Exception) as exc:  # every fault path ends in damping
                if ending_at is None:
                    if isinstance(exc, KeyboardInterrupt):
                        reason, detail = "interrupted", "Ctrl-C"
                    elif isinstance(exc, TerminatedError):
                        reason, detail = "terminated", "SIGTERM"
                    else:
                        reason, detail = "exception", f"{type(exc).__name__}: {exc}"
                    fault_time = clock.now() - t0
                    ending_at = fault_time + cfg.damping_s
                if self._write_damping(damping) and damping_time is None:
                    damping_time = clock.now() - t0
            k += 1
        self._write_damping(damping)
        if main_thread:
            signal.signal(signal.SIGTERM, previous_sigterm)
        meta = {
            **self.meta,
            "reason": reason,
            "rate_hz": cfg.rate_hz,
            "policy_start_s": policy_start,
            # loop times [s] of the run's events (None: not reached), for reading a log later
            "events_s": {
                "fault": fault_time,
                "stop": stop_time,
                "still": still_time,
                "liedown": liedown_time,
                "damping": damping_time,
            },
        }
        return DeployResult(
            reason=reason,
            detail=detail,
            log=rec.log(meta),
            tick_times=np.array(rec.times),
            written=rec.written(),
            measured=rec.measured(),
            phase=np.array(rec.phases),
            fault_time=fault_time,
            damping_time=damping_time,
            policy_start=policy_start,
            interventions=interventions,
            policy_steps=policy_steps,
            stop_time=stop_time,
            still_time=still_time,
            liedown_time=liedown_time,
        )

    def _write_damping(self, damping: MotorCommand) -> bool:
        """Write the damping command; a robot whose write raises is tried again on the next
        tick (never a reason to leave the loop). Returns whether the write went through."""
        try:
            self.robot.write(damping)
        except Exception:
            return False
        return True

    # -----------------------------------------------------------------------------------------
    def _wait_first_state(self, t0: float) -> LowState | None:
        deadline = t0 + self.config.first_state_timeout_s
        while True:
            state = self.robot.read()
            if state is not None:
                return state
            now = self.clock.now()
            if now >= deadline:
                return None
            self.clock.sleep_until(now + self.config.period)

    def _velocity_estimate(self) -> np.ndarray | None:
        """The PRPN estimator's body velocity [m/s, base frame] if the controller has one."""
        ctrl = getattr(self.controller, "policy", self.controller)
        v = getattr(ctrl, "velocity_estimate", None)
        return None if v is None else np.asarray(v, dtype=float)


def _pose_command(start_q: np.ndarray, target_q: np.ndarray, progress: float) -> MotorCommand:
    """Leg targets at ``progress`` in [0, 1] of a half-cosine from ``start_q`` to ``target_q``
    [rad] with the standing gains; the wheels damped at zero speed (stand-up, lie-down)."""
    alpha = 0.5 - 0.5 * np.cos(np.pi * progress)
    q = np.where(LEG_MASK, (1.0 - alpha) * start_q + alpha * target_q, 0.0)
    return MotorCommand(q=q, kp=STAND_KP.copy(), kd=STAND_KD.copy())


def _wheels_still(state: LowState, still_speed: float) -> bool:
    """Every wheel's rim speed ``|dq| r`` [m/s] under ``still_speed``."""
    rim = np.abs(np.asarray(state.dq)[WHEEL_IDS]) * WHEEL_RADIUS
    return bool(np.all(rim < still_speed))


class _Recorder:
    """Per-tick samples of the run; the states go to a :class:`TrajectoryRecorder`."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.phases: list[str] = []
        self.states = TrajectoryRecorder()
        self.out: list[MotorCommand] = []
        self.meas: list[tuple[np.ndarray, np.ndarray]] = []
        self.command = np.zeros(3)
        self.est_pos = np.zeros(3)
        self.last_t: float | None = None
        self.ground_truth = True

    def add(self, t: float, state: LowState | None, out: MotorCommand, phase: str, v_est) -> None:
        self.times.append(t)
        self.phases.append(phase)
        self.out.append(out)
        if state is None or not state.is_finite():
            self.meas.append((np.full(16, np.nan), np.full(16, np.nan)))
            return
        self.meas.append((np.asarray(state.q), np.asarray(state.dq)))
        if state.base_pos is not None and state.base_lin_vel is not None:
            pos, vel = np.asarray(state.base_pos), np.asarray(state.base_lin_vel)
        else:  # hardware: the estimator's velocity rotated to world and integrated
            self.ground_truth = False
            vel = np.zeros(3) if v_est is None else quat_rotate(state.quat, v_est)
            if self.last_t is not None:
                self.est_pos = self.est_pos + vel * (t - self.last_t)
            pos = self.est_pos.copy()
        self.last_t = t
        contact = np.ones(4, bool) if state.wheel_contact is None else state.wheel_contact
        self.states.add(
            t, pos, state.quat, vel, state.gyro, state.q, state.dq, state.tau_est, self.command,
            contact, state.battery_voltage, state.battery_current,
        )  # fmt: skip

    def written(self) -> dict[str, np.ndarray]:
        return {
            k: np.array([getattr(c, k) for c in self.out]) for k in ("q", "dq", "kp", "kd", "tau")
        }

    def measured(self) -> dict[str, np.ndarray]:
        return {"q": np.array([m[0] for m in self.meas]), "dq": np.array([m[1] for m in self.meas])}

    def log(self, meta: dict[str, Any]) -> TrajectoryLog | None:
        """The states as a log (quaternions renormalized: float32 on the wire, noise in the
        simulation); ``None`` if no state ever arrived."""
        if not len(self.states):
            return None
        source = "ground_truth" if self.ground_truth else "estimator"
        return self.states.log({**meta, "base_motion_source": source}, unit_quat=True)
