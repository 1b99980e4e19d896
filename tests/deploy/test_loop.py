"""The deployment loop on the ``sim`` backend: motor order, the wheel law, watchdogs, torque
limits, and the sim-to-sim check against the training simulator."""

from __future__ import annotations

import dataclasses
import os
import signal

import mujoco
import numpy as np
import pytest

from atros_wbc.baseline.safety import SafeActionController, SafetyFilter
from atros_wbc.control import MotorCommand
from atros_wbc.deploy.commands import CommandFileError, CommandSchedule
from atros_wbc.deploy.interface import DAMPING_KD, LYING_JOINT_POS
from atros_wbc.deploy.loop import DeployLoop, LoopConfig, limit_torque
from atros_wbc.deploy.sim import SimClock, SimRobot, SimRobotConfig
from atros_wbc.deploy.sim2sim import compare, training_rollout
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import action_to_ctrl, torque_limits
from atros_wbc.sim import make_env

POLICIES = C.ASSETS_DIR / "policies"
FORWARD = C.ASSETS_DIR.parent / "experiments" / "commands" / "forward_5m.csv"


def run_loop(controller, config: LoopConfig, robot=None, commands=None, sim=None):
    sim = sim or SimRobot(SimRobotConfig(seed=1))
    robot = robot or sim
    commands = commands or (lambda t: np.array([0.5, 0.0, 0.0]))
    loop = DeployLoop(robot, controller, commands, config, SimClock(sim), {"mass": sim.mass})
    return loop.run(), sim


def test_motor_order_round_trip():
    x = np.random.default_rng(0).normal(size=(5, C.NUM_JOINTS))
    np.testing.assert_array_equal(C.from_hardware_order(C.to_hardware_order(x)), x)
    hw = C.to_hardware_order(np.arange(C.NUM_JOINTS))
    assert [C.ACTUATOR_NAMES[i] for i in hw] == list(C.HARDWARE_MOTOR_NAMES)
    assert C.HARDWARE_MOTOR_NAMES[12:] == ("FR_wheel", "FL_wheel", "RR_wheel", "RL_wheel")


@pytest.mark.parametrize("variant", ["hybrid", "legged"])
def test_deployed_motor_law_equals_the_training_actuators(variant):
    """policy.json's mapping + the per-step motor law (deployment) give the torque MuJoCo's PD
    actuators of the training env give, wheels (velocity law, or the brake) included."""
    runtime = PolicyRuntime(POLICIES / variant)
    env = make_env(1, terrain="flat", wheels_braked=variant == "legged", num_threads=1,
                   randomization={"enabled": False})  # fmt: skip
    model = env.sim.models[0]
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(50):
        data.qpos[7:] = C.DEFAULT_JOINT_POS + rng.uniform(-0.4, 0.4, C.NUM_JOINTS)
        data.qvel[6:] = rng.normal(0.0, 3.0, C.NUM_JOINTS)
        action = rng.uniform(-3.0, 3.0, C.NUM_JOINTS)
        action[runtime.ignored] = 0.0
        data.ctrl[:] = action_to_ctrl(action)
        mujoco.mj_forward(model, data)
        deployed = runtime.motor_command(action).torque(data.qpos[7:], data.qvel[6:])
        np.testing.assert_allclose(deployed, data.actuator_force, atol=1e-9)
    env.close()


def test_limit_torque_cuts_each_joint_to_its_envelope_by_hand():
    """A constructed command, worked out by hand with the torque-speed envelope (hip, thigh,
    wheel: current limit 23.7 N m, flat to 21.8 rad/s, then 85.6 (1 - dq / 30.1) N m of
    motoring; calf 45.43 N m; braking current-limited only). Only the joints whose law leaves
    the envelope move, each by its excess; the others keep their exact values."""
    q = np.array([0.0, 0.8, -1.5, 0.0, 0.0, 0.8, -1.5, 0.0, 0.0, 0.8, -1.5, 0.0] + [0.0] * 4)
    dq = np.zeros(16)
    dq[[2, 4, 5, 7]] = [10.0, 25.0, 25.0, 25.0]
    kp, kd = C.POLICY_KP.copy(), C.POLICY_KD.copy()
    kp[6] = kd[6] = 0.0  # FL calf: feed-forward only
    q_des, dq_des, tau_ff = q.copy(), np.zeros(16), np.zeros(16)
    q_des[0] = 2.0  # FR hip at rest: 25 x 2 = 50 N m > 23.7
    q_des[1] = 0.9  # FR thigh: 2.5 N m, inside
    q_des[2] = -3.5  # FR calf at 10 rad/s: 25 x (-2) - 5 = -55 N m < -45.43
    dq_des[3] = 100.0  # FR wheel (kp 0): 0.5 x 100 = 50 N m > 23.7
    q_des[4] = 1.2  # FL hip at 25 rad/s: 30 - 12.5 = 17.5 N m, above tau_hi(25) = 14.5058
    q_des[5] = -0.8  # FL thigh braking at 25 rad/s: -40 - 12.5 = -52.5 N m < -23.7
    tau_ff[6] = 50.0  # FL calf, feed-forward only: 50 N m > 45.43
    dq_des[7] = 40.0  # FL wheel at 25 rad/s: 7.5 N m of motoring, inside
    wild = MotorCommand(q=q_des, dq=dq_des, kp=kp, kd=kd, tau=tau_ff)
    safe = limit_torque(wild, q, dq)
    tau_hi_25 = 85.61266367 * (1.0 - 25.0 / 30.1)  # VOLTAGE_STALL_TORQUE (1 - dq / dq_0)
    expected_q = q_des.copy()
    expected_q[0] = 23.7 / 25.0
    expected_q[2] = -1.5 + (-45.43 + 5.0) / 25.0
    expected_q[4] = (tau_hi_25 + 12.5) / 25.0
    expected_q[5] = 0.8 + (-23.7 + 12.5) / 25.0
    expected_dq = dq_des.copy()
    expected_dq[3] = 23.7 / 0.5
    expected_tau = tau_ff.copy()
    expected_tau[6] = 45.43
    np.testing.assert_allclose(safe.q, expected_q, rtol=0, atol=1e-6)
    np.testing.assert_allclose(safe.dq, expected_dq, rtol=0, atol=1e-9)
    np.testing.assert_allclose(safe.tau, expected_tau, rtol=0, atol=1e-9)
    moved = {"q": [0, 2, 4, 5], "dq": [3], "tau": [6]}  # kp > 0; kp = 0 < kd; no gain
    for name, before in (("q", q_des), ("dq", dq_des), ("tau", tau_ff)):
        keep = ~np.isin(np.arange(16), moved[name])
        np.testing.assert_array_equal(getattr(safe, name)[keep], before[keep], err_msg=name)
    # the law of the result at the measured state is what the drivers would have clipped to
    law = safe.kp * (safe.q - q) + safe.kd * (safe.dq - dq) + safe.tau
    np.testing.assert_allclose(law, wild.torque(q, dq), rtol=0, atol=1e-9)
    assert law[4] == pytest.approx(14.5058, abs=1e-4)  # the envelope, not the 23.7 N m limit
    # a command inside the envelope comes back as the same object
    inside = MotorCommand(q=q + 0.01, kp=C.POLICY_KP.copy(), kd=C.POLICY_KD.copy())
    assert limit_torque(inside, q, dq) is inside


class RandomActions:
    """An adversarial controller: uniformly random actions at the action clip."""

    control_dt = C.CONTROL_DT

    def __init__(self, seed: int) -> None:
        self.runtime = PolicyRuntime(POLICIES / "hybrid")
        self.rng = np.random.default_rng(seed)

    def reset(self, state) -> None:
        pass

    def act(self, state, command):
        return self.runtime.motor_command(self.rng.uniform(-10.0, 10.0, C.NUM_JOINTS))


def motor_law_at(written: dict, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The unsaturated law ``kp (q* - q) + kd (dq* - dq) + tau`` of written commands [N m]."""
    w = written
    return w["kp"] * (w["q"] - q) + w["kd"] * (w["dq"] - dq) + w["tau"]


def test_the_simulated_drivers_never_clip_a_guarded_command_over_10000_steps():
    """Uniformly random actions at the clip (far beyond the limits) for 19 s at 500 Hz, the
    physics at 500 Hz too, without sensor noise or latency, so that each tick's measured state
    is the state the drivers act on during the next physics step. MuJoCo's actuators (their
    force range set from the envelope at the joint speeds) then apply exactly the guarded law:
    the guard left the drivers nothing to clip, on every joint and tick."""
    sim = SimRobot(SimRobotConfig(seed=1, noise=False, latency_s=0.0, physics_dt=0.002))
    config = LoopConfig(standup_s=0.5, settle_s=0.2, duration_s=19.3, max_tilt_deg=180.0)
    result, _ = run_loop(RandomActions(seed=0), config, sim=sim)
    assert result.reason == "completed"
    m, w = result.measured, result.written
    law = motor_law_at(w, m["q"], m["dq"])
    assert law.shape[0] >= 10_000 and result.policy_steps > 900
    applied = result.log.tau[1:]  # torque of the physics step after each write
    np.testing.assert_allclose(applied, law[:-1], rtol=0, atol=1e-9)
    # the guard had work to do: the laws sit on the envelope's bounds on many ticks, some of
    # them on its voltage-limited part (below the current limit, at speed)
    lo, hi = torque_limits(m["dq"], C.TORQUE_LIMIT)
    at_bound = np.isclose(law, hi, atol=1e-9) | np.isclose(law, lo, atol=1e-9)
    assert at_bound[w["kp"] > 0].mean() > 0.3
    assert np.any(at_bound & (np.abs(law) < C.TORQUE_LIMIT - 1.0))


def test_sim_backend_drives_5m_and_matches_the_training_simulator():
    schedule = CommandSchedule.from_csv(FORWARD)
    policy = SafeActionController(PolicyRuntime(POLICIES / "hybrid"), SafetyFilter())
    reports = []
    act = policy.act

    def act_and_keep_report(state, command):
        out = act(state, command)
        reports.append(policy.last_report)
        return out

    policy.act = act_and_keep_report
    result, sim = run_loop(policy, LoopConfig(duration_s=schedule.duration), commands=schedule)
    assert result.reason == "completed", result.detail
    log = result.log
    assert log.meta["base_motion_source"] == "ground_truth"
    start = log.time >= result.policy_start
    travelled = log.base_pos[start][-1, 0] - log.base_pos[start][0, 0]
    assert travelled > 5.0
    # every written command is inside the drivers' envelope at the measured state
    law = motor_law_at(result.written, result.measured["q"], result.measured["dq"])
    lo, hi = torque_limits(result.measured["dq"], C.TORQUE_LIMIT)
    assert np.all((law >= lo - 1e-9) & (law <= hi + 1e-9))
    # the filter trims the calves' targets near their extension stop (the barrier) and
    # nothing else on a straight drive, by a fraction of an action unit (docs/deploy.md)
    trimmed = [r for r in reports if r.intervened]
    assert len(trimmed) == result.interventions
    assert {a.split(":")[0] for r in trimmed for a in r.active} <= {"barrier"}
    assert all("calf" in a for r in trimmed for a in r.active)
    assert max((r.magnitude for r in trimmed), default=0.0) < 0.5
    t_train, p_train, vx_train = training_rollout(POLICIES / "hybrid", schedule, schedule.duration)
    deployed = (log.base_pos[start], log.base_quat[start], log.base_lin_vel[start])
    report = compare(log.time[start] - result.policy_start, *deployed, t_train, p_train, vx_train)
    # documented tolerance (docs/deploy.md): 0.1 m/s RMS forward speed, 5 % of the distance
    assert report.vx_rmse < 0.1
    assert report.distance_error < 0.05 * report.distance_train
    # it ends damped
    assert np.all(result.written["kp"][-1] == 0.0)
    np.testing.assert_array_equal(result.written["kd"][-1], DAMPING_KD)


class LosesState:
    """Wraps a robot; from ``at`` s on, ``read`` returns the last sample forever (link lost)."""

    def __init__(self, sim: SimRobot, at: float) -> None:
        self.sim, self.at, self.frozen = sim, at, None

    def read(self):
        if self.sim.time >= self.at:
            self.frozen = self.frozen or self.sim.read()
            return self.frozen
        return self.sim.read()

    def write(self, command) -> None:
        self.sim.write(command)

    def close(self) -> None:
        pass


def assert_damped_from(result, t: float) -> None:
    after = np.asarray(result.tick_times) >= t
    assert np.all(result.written["kp"][after] == 0.0)
    assert np.all(result.written["kd"][after] == DAMPING_KD)
    assert np.all(result.written["tau"][after] == 0.0)


def test_watchdog_damps_within_60_ms_of_losing_state():
    sim = SimRobot(SimRobotConfig(seed=2))
    policy = PolicyRuntime(POLICIES / "hybrid")
    lost_at = 3.7  # s: in the policy phase
    result, _ = run_loop(
        policy, LoopConfig(duration_s=5.0), robot=LosesState(sim, lost_at), sim=sim
    )
    assert result.reason == "stale_state"
    assert 0.0 < result.damping_time - lost_at <= 0.060
    assert_damped_from(result, result.damping_time)


class FailsAt:
    """The hybrid policy, failing at policy step ``step`` in the way ``kind`` names."""

    def __init__(self, kind: str, step: int) -> None:
        self.inner = SafeActionController(PolicyRuntime(POLICIES / "hybrid"), SafetyFilter())
        self.kind, self.step, self.count = kind, step, 0
        self.control_dt = self.inner.control_dt
        self.last_report = None

    def reset(self, state) -> None:
        self.inner.reset(state)

    def act(self, state, command):
        self.count += 1
        cmd = self.inner.act(state, command)
        self.last_report = self.inner.last_report
        if self.count == self.step:
            if self.kind == "nan":
                cmd.q[2] = np.nan
            elif self.kind == "solver":
                self.last_report = dataclasses.replace(self.last_report, solver_failed=True)
            elif self.kind == "ctrl-c":
                raise KeyboardInterrupt
            elif self.kind == "raise":
                raise RuntimeError("onnxruntime failed")
            elif self.kind == "sigterm":
                os.kill(os.getpid(), signal.SIGTERM)
        return cmd


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("nan", "non_finite"),
        ("solver", "safety_failure"),
        ("ctrl-c", "interrupted"),
        ("raise", "exception"),
        ("sigterm", "terminated"),
    ],
)
def test_faults_end_in_damping(kind, reason):
    result, _ = run_loop(FailsAt(kind, step=20), LoopConfig(standup_s=1.0, duration_s=3.0))
    assert result.reason == reason
    assert result.fault_time == pytest.approx(1.0 + 1.0 + 19 * C.CONTROL_DT, abs=0.003)
    assert result.damping_time - result.fault_time <= 0.003
    assert_damped_from(result, result.damping_time)
    assert np.all(np.isfinite(result.written["q"]))  # the NaN command never reached a motor


class FailingRobot:
    """Wraps a robot; from ``at`` s on, ``write`` raises (a failed DDS write) ``times`` times,
    or ``read`` returns None (no state)."""

    def __init__(self, sim: SimRobot, at: float, kind: str, times: int = 3) -> None:
        self.sim, self.at, self.kind, self.left = sim, at, kind, times

    def read(self):
        if self.kind == "read-none" and self.sim.time >= self.at:
            return None
        return self.sim.read()

    def write(self, command) -> None:
        if self.kind == "write" and self.sim.time >= self.at and self.left > 0:
            self.left -= 1
            raise OSError("DDS write failed")
        self.sim.write(command)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("kind", ["write", "read-none"])
def test_robot_faults_end_in_damping_within_60_ms_and_keep_the_log(kind):
    sim = SimRobot(SimRobotConfig(seed=3))
    at = 2.5  # s: in the policy phase
    policy = PolicyRuntime(POLICIES / "hybrid")
    result, _ = run_loop(
        policy,
        LoopConfig(standup_s=1.0, duration_s=3.0),
        robot=FailingRobot(sim, at, kind),
        sim=sim,
    )
    assert result.reason in ("exception", "stale_state")
    assert at <= result.fault_time <= at + 0.060
    assert 0.0 <= result.damping_time - result.fault_time <= 0.060
    assert_damped_from(result, result.damping_time)
    assert result.log is not None and len(result.log) > 0


def test_tilt_watchdog():
    sim = SimRobot(SimRobotConfig(seed=4))

    def topple(t):  # a hard sideways command the policy cannot follow, plus a shove
        if t > 1.0:
            sim.data.xfrc_applied[1, 0:3] = (0.0, 400.0, 0.0)
        return np.array([0.0, 0.0, 0.0])

    result, _ = run_loop(PolicyRuntime(POLICIES / "hybrid"),
                         LoopConfig(standup_s=1.0, duration_s=4.0, max_tilt_deg=40.0),
                         commands=topple, sim=sim)  # fmt: skip
    assert result.reason == "tilt", result.reason
    assert_damped_from(result, result.damping_time)


def test_command_file_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,vx,vy,yaw\n0,0,0,0\n")
    with pytest.raises(CommandFileError, match="header must be time,vx,vy,yaw_rate"):
        CommandSchedule.from_csv(bad)
    bad.write_text("time,vx,vy,yaw_rate\n0,0,0,0\n1,fast,0,0\n")
    with pytest.raises(CommandFileError, match=r"bad.csv:3: not a number"):
        CommandSchedule.from_csv(bad)
    with pytest.raises(CommandFileError, match="not found"):
        CommandSchedule.from_csv(tmp_path / "missing.csv")
    schedule = CommandSchedule.from_csv(FORWARD)
    np.testing.assert_allclose(schedule(0.5), [0.5, 0.0, 0.0])
    np.testing.assert_allclose(schedule(100.0), [0.0, 0.0, 0.0])


def test_keyboard_keys_step_and_clamp_the_command():
    from atros_wbc.deploy.commands import KEYBOARD_LIMITS, KeyboardCommands

    keys = KeyboardCommands(read_stdin=False)
    for key in "wwwad" + "q" * 3:
        keys.press(key)
    np.testing.assert_allclose(keys(0.0), [0.3, 0.0, 0.6])
    for _ in range(40):
        keys.press("s")
    np.testing.assert_allclose(keys(0.0)[0], -KEYBOARD_LIMITS[0])
    keys.press(" ")
    np.testing.assert_array_equal(keys(0.0), 0.0)
    keys.limit_to(np.array([[-0.3, 1.0], [-0.8, 0.8], [-1.5, 1.5]]))  # a policy's ranges
    for _ in range(20):
        keys.press("w")
    np.testing.assert_allclose(keys(0.0)[0], 0.3)


def test_deploy_cli_writes_a_log_the_energy_report_reads(tmp_path, capsys):
    import importlib.util

    from atros_wbc.trajectory import TrajectoryLog

    path = C.ASSETS_DIR.parent / "experiments" / "deploy.py"
    spec = importlib.util.spec_from_file_location("deploy_cli", path)
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    assert cli.main(["--commands", str(FORWARD), "--duration", "2", "--out", str(tmp_path)]) == 0
    log = TrajectoryLog.from_csv(tmp_path / "trajectory.csv")
    assert log.meta["controller"] == "policy+safety" and log.meta["mass"] > 19.0
    assert log.time[-1] > 5.0  # stand-up 2 s, settle 1 s, policy 2 s, damping
    summary = (tmp_path / "summary.csv").read_text()
    assert "cot_elec" in summary and "period_p99_ms" in summary
    assert "run ended: completed" in capsys.readouterr().out
    bad = cli.main(["--commands", str(tmp_path / "nope.csv"), "--out", str(tmp_path)])
    assert bad == 2 and "command file not found" in capsys.readouterr().err


def tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Base tilt [deg] of quaternions ``(N, 4)`` (w, x, y, z): the angle of the base z axis
    from the world's."""
    up = 1.0 - 2.0 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(up, -1.0, 1.0)))


def test_a_completed_run_ramps_to_zero_stands_still_and_lies_down():
    """A command file that ends at 0.5 m/s: the loop ramps the command to zero at 1 m/s^2
    (0.5 s), the robot comes to a stop on its wheels, lies down with the standing gains and
    only then is damped, level throughout (damping at speed used to sag it to 0.27 m and tilt
    it 17-19 deg)."""
    policy = SafeActionController(PolicyRuntime(POLICIES / "hybrid"), SafetyFilter())
    config = LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=3.0)
    result, sim = run_loop(policy, config)
    assert result.reason == "completed", result.detail
    log, t = result.log, result.log.time
    assert result.stop_time == pytest.approx(1.5 + 3.0, abs=0.003)
    # the command ramps linearly from 0.5 m/s to 0 over 0.5 s, then stays 0
    ramp = (t >= result.stop_time) & (t < result.stop_time + 0.5)
    expected = 0.5 * (1.0 - (t[ramp] - result.stop_time) / 0.5)
    np.testing.assert_allclose(log.command[ramp, 0], expected, atol=0.5 * C.CONTROL_DT / 0.5)
    assert np.all(log.command[t >= result.stop_time + 0.5 + C.CONTROL_DT] == 0.0)
    # still on its wheels (every rim under 0.05 m/s for 0.3 s) before lying down
    assert result.still_time is not None and result.liedown_time == result.still_time
    assert result.still_time - result.stop_time < 2.0  # measured: 0.9 s
    at_liedown = np.searchsorted(t, result.liedown_time)
    assert np.linalg.norm(log.base_lin_vel[at_liedown, :2]) < 0.05
    assert log.base_pos[at_liedown, 2] > 0.38  # standing (0.43 m while driving)
    # lie-down: 2 s to the lying pose, then damping; level and slow all along
    assert result.damping_time - result.liedown_time == pytest.approx(2.0, abs=0.003)
    ending = t >= result.stop_time
    assert tilt_deg(log.base_quat[ending]).max() < 8.0  # measured: 5.2 deg
    assert np.abs(log.base_lin_vel[ending, 2]).max() < 0.3  # m/s, no drop (measured 0.21)
    lying = np.searchsorted(t, result.damping_time)
    assert log.base_pos[lying, 2] < 0.2  # on its belly (0.17 m), before any damping
    np.testing.assert_allclose(result.measured["q"][lying, C.LEG_IDS],
                               LYING_JOINT_POS[C.LEG_IDS], atol=0.15)  # fmt: skip
    phases = list(dict.fromkeys(result.phase))
    assert phases == ["standup", "policy", "stop", "liedown", "damping"]
    assert_damped_from(result, result.damping_time)


def test_a_fault_in_the_ending_still_damps_at_once():
    """A fault during the stop (the link lost) damps on the watchdog's tick, not after the
    lie-down."""
    sim = SimRobot(SimRobotConfig(seed=5))
    policy = PolicyRuntime(POLICIES / "hybrid")
    config = LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=1.0)
    lost_at = 2.7  # s: 0.2 s into the stop
    result, _ = run_loop(policy, config, robot=LosesState(sim, lost_at), sim=sim)
    assert result.reason == "stale_state" and result.stop_time == pytest.approx(2.5, abs=0.003)
    assert result.liedown_time is None
    assert 0.0 < result.damping_time - lost_at <= 0.060
    assert_damped_from(result, result.damping_time)


def test_the_torque_guard_keeps_a_profiles_wheel_cap():
    """With the unitree-mujoco profile's limits (wheels 15 N m, unitree_mujoco's ctrlrange),
    every written command's law at the measured state stays inside them, for random actions
    that ask far more; the legs keep the motors' own limits."""
    from atros_wbc.deploy.profiles import PROFILES, UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT

    profile = PROFILES["unitree-mujoco"]
    sim = SimRobot(SimRobotConfig(seed=1, noise=False, latency_s=0.0, physics_dt=0.002))
    config = LoopConfig(
        standup_s=0.5,
        settle_s=0.2,
        duration_s=2.0,
        max_tilt_deg=180.0,
        liedown_s=0.0,
        still_timeout_s=0.0,
        torque_limit=profile.torque_limit,
    )
    result, _ = run_loop(RandomActions(seed=2), config, sim=sim)
    assert result.reason == "completed"
    m, w = result.measured, result.written
    law = motor_law_at(w, m["q"], m["dq"])
    wheels = np.abs(law[:, C.WHEEL_IDS])
    assert wheels.max() <= UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT + 1e-9
    assert np.mean(np.isclose(wheels, 15.0, atol=1e-9)) > 0.1  # the cap did work (16 %)
    legs = np.abs(law[:, C.LEG_IDS])
    assert np.all(legs <= C.TORQUE_LIMIT[C.LEG_IDS] + 1e-9)
    assert legs.max() > 15.0 + 5.0  # the legs are not capped at the wheels' number
    with pytest.raises(ValueError, match="torque_limit"):
        LoopConfig(torque_limit=tuple(C.TORQUE_LIMIT * 1.01))  # never above the motors'


def test_watchdog_measures_age_on_the_receive_clock():
    """States stamped with their arrival (``received``, the DDS backend) are fresh while they
    keep arriving, whatever their ``stamp`` (0 from unitree_mujoco); the watchdog trips once the
    newest arrival is more than 50 ms old, measured from that arrival, not from the loop's
    ticks."""
    from atros_wbc.deploy.interface import LowState
    from atros_wbc.deploy.loop import Watchdog

    def state(received):
        return LowState(stamp=0.0, quat=np.array([1.0, 0, 0, 0]), gyro=np.zeros(3),
                        accel=np.zeros(3), q=np.zeros(16), dq=np.zeros(16),
                        tau_est=np.zeros(16), received=received)  # fmt: skip

    origin = 1000.0  # the clock time of loop time 0
    dog = Watchdog(0.05, 50.0, origin=origin)
    for k in range(100):  # 200 Hz arrivals, the loop at 500 Hz: never stale
        now = k * 0.002
        assert dog.check(state(origin + 0.005 * int(now / 0.005)), now) is None
    last = origin + 0.005 * int(0.198 / 0.005)  # arrived at loop time 0.195 s
    assert dog.check(state(last), 0.245) is None  # 50.0 ms old: not yet
    fault = dog.check(state(last), 0.2452)
    assert fault is not None and fault[0] == "stale_state" and "50.2 ms" in fault[1]
    # without arrival stamps a constant stamp is stale 50 ms after it was first seen
    dog = Watchdog(0.05, 50.0)
    assert dog.check(dataclasses.replace(state(None), stamp=3.0), 0.0) is None
    assert dog.check(dataclasses.replace(state(None), stamp=3.0), 0.0502)[0] == "stale_state"
