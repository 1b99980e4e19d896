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
from atros_wbc.deploy.interface import DAMPING_KD
from atros_wbc.deploy.loop import DeployLoop, LoopConfig, limit_torque
from atros_wbc.deploy.sim import SimClock, SimRobot, SimRobotConfig
from atros_wbc.deploy.sim2sim import compare, training_rollout
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.robot import constants as C
from atros_wbc.robot.actuation import action_to_ctrl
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


def test_limit_torque_moves_targets_by_exactly_the_excess():
    rng = np.random.default_rng(0)
    q, dq = rng.normal(size=16), rng.normal(size=16)
    inside = MotorCommand(q=q + 0.01, kp=C.POLICY_KP.copy(), kd=C.POLICY_KD.copy())
    assert limit_torque(inside, q, dq) is inside
    gains = {"kp": C.POLICY_KP.copy(), "kd": C.POLICY_KD.copy()}
    wild = MotorCommand(
        q=q + 5.0, dq=np.where(C.WHEEL_MASK, 200.0, 0.0), tau=np.full(16, 3.0), **gains
    )
    raw = wild.kp * (wild.q - q) + wild.kd * (wild.dq - dq) + wild.tau
    assert np.any(np.abs(raw) > C.TORQUE_LIMIT)
    safe = limit_torque(wild, q, dq)
    law = safe.kp * (safe.q - q) + safe.kd * (safe.dq - dq) + safe.tau
    np.testing.assert_allclose(law, np.clip(raw, -C.TORQUE_LIMIT, C.TORQUE_LIMIT), atol=1e-9)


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


def motor_law(result) -> np.ndarray:
    w, m = result.written, result.measured
    ok = np.all(np.isfinite(m["q"]), axis=1)
    return (w["kp"] * (w["q"] - m["q"]) + w["kd"] * (w["dq"] - m["dq"]) + w["tau"])[ok]


def test_commanded_torques_never_exceed_the_limits_over_10000_steps():
    config = LoopConfig(standup_s=0.5, settle_s=0.2, duration_s=19.3, max_tilt_deg=180.0)
    result, _ = run_loop(RandomActions(seed=0), config)
    assert result.reason == "completed"
    tau = motor_law(result)
    assert tau.shape[0] >= 10_000
    assert np.all(np.abs(tau) <= C.TORQUE_LIMIT + 1e-9)
    # the guard had work to do: the random targets ask for far more than the limits
    assert result.policy_steps > 900
    raw_kp = result.written["kp"]
    assert np.any(np.isclose(np.abs(tau), C.TORQUE_LIMIT) & (raw_kp > 0))


def test_sim_backend_drives_5m_and_matches_the_training_simulator():
    schedule = CommandSchedule.from_csv(FORWARD)
    policy = SafeActionController(PolicyRuntime(POLICIES / "hybrid"), SafetyFilter())
    result, sim = run_loop(policy, LoopConfig(duration_s=schedule.duration), commands=schedule)
    assert result.reason == "completed", result.detail
    log = result.log
    assert log.meta["base_motion_source"] == "ground_truth"
    start = log.time >= result.policy_start
    travelled = log.base_pos[start][-1, 0] - log.base_pos[start][0, 0]
    assert travelled > 5.0
    assert np.all(np.abs(sim.applied_torque) <= C.TORQUE_LIMIT)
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
