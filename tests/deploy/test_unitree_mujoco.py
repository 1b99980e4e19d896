"""Deploying against Unitree's own simulator (unitree_mujoco) and starting up as on a robot.

The conformance tests run the project's DDS bridge in its ``unitree-mujoco`` mode (it behaves
on the wire as that simulator: no CRC, no tick, 200 Hz states from a 5 ms physics step, the
motor law once per received command, the robot falling from zero torque) and
``experiments/deploy.py --backend go2w`` against it, each in its own process, over loopback
DDS; no third-party code is needed. The other tests cover the start-up errors (interface,
missing robot, bad CRCs, the motion service) and the state freshness on the receive clock.

DDS runs on ``lo`` only, in the domain of this test process (as in ``test_dds.py``).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from atros_wbc.deploy.interface import LowState
from atros_wbc.deploy.profiles import (
    PROFILES,
    UNITREE_MUJOCO_STATE_RATE_HZ,
    UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT,
)
from atros_wbc.robot import constants as C

HAVE_SDK = importlib.util.find_spec("unitree_sdk2py") is not None
_skip_without_sdk = pytest.mark.skipif(not HAVE_SDK, reason='needs pip install -e ".[hardware]"')


def needs_sdk(test):
    """A test of the hardware tier: marked ``hardware``, skipped only without the extra."""
    return pytest.mark.hardware(_skip_without_sdk(test))


if HAVE_SDK:
    from atros_wbc.deploy import unitree as U

DOMAIN = 100 + os.getpid() % 100  # this test process's DDS domain (as test_dds.py's)
ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "experiments" / "deploy.py"
POLICIES = C.ASSETS_DIR / "policies"
V_CMD = 0.5  # m/s, the conformance run's forward command


# ---------------------------------------------------------------------------------------------
# Limits: one source, checked against the Go2W numbers
# ---------------------------------------------------------------------------------------------
# shared/reference/go2w_model.md, section 6 (joint ranges [rad], all sources agree) and
# section 7 (torque [N m] / speed [rad/s]: U-URDF; U-MJ = unitree_mujoco's go2w.xml ctrlrange)
REFERENCE_RANGES = {
    "hip": (-1.0472, 1.0472),
    "front_thigh": (-1.5708, 3.4907),
    "rear_thigh": (-0.5236, 4.5379),
    "calf": (-2.7227, -0.83776),
}
URDF_LIMITS = {"hip": (23.7, 30.1), "thigh": (23.7, 30.1), "calf": (35.55, 20.07),
               "wheel": (23.7, 30.1)}  # fmt: skip
GO2_CALF = (45.43, 15.70)  # Go2 URDF / MuJoCo Menagerie, and U-MJ's calf ctrlrange
UNITREE_MUJOCO_CTRLRANGE = {"hip": 23.7, "thigh": 23.7, "calf": 45.43, "wheel": 15.0}


def test_limits_are_the_reference_numbers_and_one_source_feeds_guard_and_safety():
    """The constants are the reference's numbers (the calf from the Go2 sources, the rest the
    Go2W URDF: docs/model.md); the shipped policies' policy.json carry them; each robot
    profile's limits are the constants or unitree_mujoco's ctrlrange; and the deploy's safety
    filter and torque guard read those same profile numbers."""
    from atros_wbc.deploy.loop import LoopConfig
    from atros_wbc.policy.runtime import PolicyRuntime

    chosen = URDF_LIMITS | {"calf": GO2_CALF}  # docs/model.md: the calf from the Go2 sources
    np.testing.assert_array_equal(
        C.TORQUE_LIMIT, C.per_joint(**{k: v[0] for k, v in chosen.items()})
    )
    np.testing.assert_array_equal(
        C.VELOCITY_LIMIT, C.per_joint(**{k: v[1] for k, v in chosen.items()})
    )
    for i, name in enumerate(C.ACTUATOR_NAMES):
        leg, kind = name.split("_")
        if kind == "wheel":
            assert np.all(np.isinf(C.JOINT_RANGE[i]))
            continue
        key = f"{'front' if leg.startswith('F') else 'rear'}_thigh" if kind == "thigh" else kind
        assert tuple(C.JOINT_RANGE[i]) == REFERENCE_RANGES[key], name
    for variant in ("hybrid", "legged"):
        np.testing.assert_array_equal(
            PolicyRuntime(POLICIES / variant).torque_limit, C.TORQUE_LIMIT
        )

    go2w, umj = PROFILES["go2w"], PROFILES["unitree-mujoco"]
    np.testing.assert_array_equal(go2w.tau_limit, C.TORQUE_LIMIT)
    np.testing.assert_array_equal(umj.tau_limit, C.per_joint(**UNITREE_MUJOCO_CTRLRANGE))
    assert UNITREE_MUJOCO_WHEEL_TORQUE_LIMIT == UNITREE_MUJOCO_CTRLRANGE["wheel"]
    np.testing.assert_array_equal(LoopConfig().tau_limit, C.TORQUE_LIMIT)

    spec = importlib.util.spec_from_file_location("deploy_cli", DEPLOY)
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    for profile in (go2w, umj):
        controller = cli.build_controller(POLICIES / "hybrid", True, profile)
        np.testing.assert_array_equal(controller.safety.config.torque_limit, profile.tau_limit)
    from atros_wbc.deploy.bridge import robot_config

    np.testing.assert_array_equal(robot_config("unitree-mujoco").torque_limit, umj.torque_limit)


# ---------------------------------------------------------------------------------------------
# The wire: unsealed states, arrival stamps, repeated ticks, bad CRCs
# ---------------------------------------------------------------------------------------------
def a_state(stamp: float, seed: int = 0) -> LowState:
    rng = np.random.default_rng(seed)
    return LowState(
        stamp=stamp,
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        gyro=rng.normal(size=3),
        accel=np.array([0.0, 0.0, 9.81]),
        q=rng.uniform(-1.0, 1.0, C.NUM_JOINTS),
        dq=rng.normal(size=C.NUM_JOINTS),
        tau_est=rng.normal(size=C.NUM_JOINTS),
        battery_voltage=29.0,
    )


@needs_sdk
def test_unsealed_states_are_unitree_mujocos_and_decode_without_the_crc():
    """The conformance mode's states carry what unitree_mujoco's do (crc, tick, head, level
    flag, motor modes, rpy, battery all 0); the robot's check refuses them naming the zero CRC,
    the unchecked decode gives the same joints and IMU as the sealed sample."""
    state = a_state(12.5)
    sealed, unsealed = (
        U.LowStateEncoder().encode(state),
        U.LowStateEncoder(sealed=False).encode(state),
    )
    layout = U.wire_layout("LowState_")
    raw = U.load_sdk().LowState_.deserialize(unsealed)
    assert raw.crc == 0 and raw.tick == 0 and list(raw.head) == [0, 0] and raw.level_flag == 0
    assert {m.mode for m in raw.motor_state} == {0} and list(raw.imu_state.rpy) == [0.0] * 3
    assert raw.power_v == 0.0 and layout.stored_crc(sealed) != 0
    with pytest.raises(U.CrcMismatch) as err:
        U.lowstate_from_wire(unsealed)
    assert err.value.stored == 0
    a, b = U.lowstate_from_wire(sealed), U.lowstate_from_wire(unsealed, check_crc=False)
    assert a.stamp == 12.5 and b.stamp == 0.0 and b.battery_voltage is None
    for name in ("quat", "gyro", "accel", "q", "dq", "tau_est"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@needs_sdk
def test_go2w_robot_times_states_by_arrival_and_uses_the_tick_only_where_it_advances():
    """States reach ``Go2WRobot``'s DDS handler as bytes: each accepted one is stamped with its
    arrival on the host clock. A tick that advances makes a repeated tick a stale repeat
    (dropped); a sender whose tick stays 0 is timed by arrival alone; with the CRC checked,
    unitree_mujoco's states are all refused and the report says why in one line."""
    sealed, unsealed = U.LowStateEncoder(), U.LowStateEncoder(sealed=False)
    robot = U.Go2WRobot(interface="lo", domain=DOMAIN)
    try:
        t0 = time.perf_counter()
        robot._on_lowstate(sealed.encode(a_state(1.000)))
        first = robot.read()
        assert first is not None and t0 <= first.received <= time.perf_counter()
        robot._on_lowstate(sealed.encode(a_state(1.002)))
        second = robot.read()
        assert robot.tick_advances and second.received > first.received
        robot._on_lowstate(sealed.encode(a_state(1.002, seed=1)))  # the same tick again
        assert robot.tick_repeats == 1 and robot.read() is second  # received, not fresh
        assert robot.received == 3 and robot.last_receive_time == second.received
        for _ in range(5):  # unitree_mujoco's states, CRC checked: all refused
            robot._on_lowstate(unsealed.encode(a_state(3.0)))
        assert robot.crc_errors == robot.zero_crc == 5 and robot.read() is second
        assert robot.link_report() == (
            "3 states received, 1 of them repeating the previous tick (not fresh), 5 dropped "
            "(bad CRC)"
        )
    finally:
        robot.close()
    robot = U.Go2WRobot(interface="lo", domain=DOMAIN)
    try:
        for _ in range(3):
            robot._on_lowstate(unsealed.encode(a_state(3.0)))
        assert robot.link_report() == (
            "3 states arrived, all with a bad CRC: their crc field is 0, as from a sender that "
            "does not set it"
        )
    finally:
        robot.close()
    robot = U.Go2WRobot(interface="lo", domain=DOMAIN, check_crc=False)
    try:
        stamps = []
        for _ in range(4):  # tick 0 forever: every arrival is a new state
            robot._on_lowstate(unsealed.encode(a_state(3.0)))
            stamps.append(robot.read().received)
            time.sleep(0.002)
        assert robot.received == 4 and robot.tick_repeats == 0 and not robot.tick_advances
        assert np.all(np.diff(stamps) > 0.0)
    finally:
        robot.close()


# ---------------------------------------------------------------------------------------------
# Start-up errors: one line, exit code 2, within seconds
# ---------------------------------------------------------------------------------------------
def run_deploy(*args: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(DEPLOY), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


@needs_sdk
def test_a_wrong_interface_is_one_line_and_exit_2(tmp_path):
    """``--interface eth9`` used to end in the SDK's traceback ("channel factory init
    error."); a domain DDS cannot have, likewise."""
    out = run_deploy("--backend", "go2w", "--interface", "eth9", "--out", str(tmp_path / "a"))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert re.fullmatch(r"error: network interface 'eth9' does not exist on this machine "
                        r"\(it has: .*lo.*\)", lines[0]), lines[0]  # fmt: skip
    with pytest.raises(U.ChannelError, match=r"DDS domain 300 is out of range \(0\.\.232\)"):
        U.initialize_channels(300, "lo")
    with pytest.raises(U.ChannelError, match="'eth9' does not exist"):
        U.initialize_channels(DOMAIN, "eth9")


@needs_sdk
def test_a_missing_robot_is_reported_within_3_s():
    """Nothing publishes on this domain: the go2w backend says so after its 3 s connect
    timeout (it took 15.9 s before), in one line, without a motion-service wait."""
    from atros_wbc.deploy.backends import BackendError, open_backend

    t0 = time.perf_counter()
    with pytest.raises(BackendError) as err:
        open_backend("go2w", interface="lo", domain=DOMAIN)
    elapsed = time.perf_counter() - t0
    assert 3.0 <= elapsed < 3.6, elapsed
    assert str(err.value) == (
        f"no robot state on 'lo', domain {DOMAIN} within 3 s: no rt/lowstate sample arrived (is "
        f"the robot on and wired to this interface, or the simulator running on this domain?)"
    )


@needs_sdk
def test_the_motion_service_release_has_a_timeout_a_result_and_a_flag():
    """A robot that publishes states but serves no motion switcher (the bridge in robot mode):
    the release gives up after ``release_timeout_s`` (+ the SDK client's 0.5 s set-up) and the
    backend refuses to start with the result in its one-line error; with the release off (the
    flag, or the unitree-mujoco profile) it opens at once."""
    from atros_wbc.deploy.backends import BackendError, open_backend
    from atros_wbc.deploy.bridge import SimDDSBridge, robot_config
    from atros_wbc.deploy.sim import SimRobot

    bridge = SimDDSBridge(SimRobot(robot_config("robot")), interface="lo", domain=DOMAIN)
    bridge.start()
    try:
        t0 = time.perf_counter()
        with pytest.raises(BackendError) as err:
            open_backend("go2w", interface="lo", domain=DOMAIN, release_timeout_s=1.0)
        assert time.perf_counter() - t0 < 3.0
        message = str(err.value)
        assert re.match(r"motion service: no answer from the motion switcher within 1\.\d s "
                        r"\(\d+ requests, none delivered\)", message), message  # fmt: skip
        assert "pass --release-motion off" in message and "\n" not in message
        t0 = time.perf_counter()
        backend = open_backend("go2w", interface="lo", domain=DOMAIN, release_motion_service=False)
        assert time.perf_counter() - t0 < 1.0
        assert backend.meta["motion_service"].startswith("not released")
        backend.close()
        assert re.match(r"\d+ states received", backend.meta["link"]), backend.meta["link"]
    finally:
        bridge.stop()


# ---------------------------------------------------------------------------------------------
# Conformance: deploy.py --backend go2w against the bridge in unitree-mujoco mode
# ---------------------------------------------------------------------------------------------
class UnitreeMujocoBridge:
    """The bridge in ``unitree-mujoco`` mode in its own process on ``lo``, ``DOMAIN``, recording
    its ground truth; :meth:`stop` returns its counters and the record."""

    def __init__(self, folder: Path) -> None:
        self.record_path = folder / "truth.csv"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "atros_wbc.deploy.bridge", "--mode", "unitree-mujoco",
             "--interface", "lo", "--domain", str(DOMAIN), "--duration", "300",
             "--record", str(self.record_path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        banner = self.proc.stderr.readline()  # printed once its DDS endpoints exist
        assert banner.startswith("bridge (unitree-mujoco)"), banner + self.proc.stderr.read()
        assert "rt/lowstate at 200 Hz, physics 5 ms" in banner

    def stop(self) -> tuple[dict, np.ndarray]:
        self.proc.terminate()
        out, err = self.proc.communicate(timeout=30)
        assert self.proc.returncode == 0, err
        with open(self.record_path) as f:
            rows = list(csv.reader(f))
        assert tuple(rows[0])[:7] == ("t_s", "x", "y", "z", "vx", "vy", "vz")
        return json.loads(out.strip().splitlines()[-1]), np.array(rows[1:], dtype=float)


def commands_csv(path: Path, speed: float, hold_s: float) -> Path:
    """Ramp to ``speed`` [m/s] over 1 s, hold it to ``hold_s`` (the run ends at that speed)."""
    path.write_text(f"time,vx,vy,yaw_rate\n0,0,0,0\n1,{speed},0,0\n{hold_s},{speed},0,0\n")
    return path


@needs_sdk
def test_crc_less_states_are_refused_in_one_line_that_counts_them(tmp_path):
    """Against unitree_mujoco's states (crc 0) the robot profile checks the CRC: one line that
    counts the states that came, all with a bad CRC, and names the option; exit 2, nothing
    commanded (it used to wait 18.7 s and say 'no robot state')."""
    bridge = UnitreeMujocoBridge(tmp_path)
    try:
        out = run_deploy("--backend", "go2w", "--interface", "lo", "--domain", str(DOMAIN),
                         "--connect-timeout", "2", "--out", str(tmp_path / "run"))  # fmt: skip
    finally:
        stats, _ = bridge.stop()
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    match = re.fullmatch(
        r"error: (\d+) states arrived, all with a bad CRC: their crc field is 0, as from a "
        rf"sender that does not set it \(on 'lo', domain {DOMAIN}, 2 s\); for such a sender "
        r"\(Unitree's simulator\) pass --crc off or --robot unitree-mujoco",
        lines[0],
    )
    assert match, lines[0]
    assert 0.75 * 2 * UNITREE_MUJOCO_STATE_RATE_HZ <= int(match[1]) <= 2.1 * 200  # 200 Hz
    assert stats["commands_received"] == 0  # the robot was never commanded


def truth_at(truth: np.ndarray, wall_s: float) -> np.ndarray:
    """The ground-truth row recorded nearest after ``wall_s`` [s, perf_counter]."""
    return truth[min(np.searchsorted(truth[:, 0], wall_s), len(truth) - 1)]


@needs_sdk
def test_deploy_stands_up_and_tracks_through_the_unitree_mujoco_bridge(tmp_path):
    """``deploy.py --backend go2w --robot unitree-mujoco`` against the bridge behaving as
    Unitree's simulator: the robot, fallen from zero torque, stands up, tracks 0.5 m/s (on the
    simulator's ground truth), stops, lies down and is damped; the run completes, each state
    timed by its arrival (the tick is 0), none checked for a CRC."""
    from atros_wbc.trajectory import TrajectoryLog

    bridge = UnitreeMujocoBridge(tmp_path)
    try:
        out = run_deploy("--backend", "go2w", "--robot", "unitree-mujoco", "--interface", "lo",
                         "--domain", str(DOMAIN), "--commands",
                         str(commands_csv(tmp_path / "v.csv", V_CMD, 5.0)),
                         "--out", str(tmp_path / "run"))  # fmt: skip
    finally:
        stats, truth = bridge.stop()
    assert out.returncode == 0, out.stdout + out.stderr
    assert "robot profile unitree-mujoco: state CRC off, motion service not released, torque " \
        "limits wheels capped at 15 N m" in out.stdout  # fmt: skip
    assert "run ended: completed" in out.stdout, out.stdout
    log = TrajectoryLog.from_csv(tmp_path / "run" / "trajectory.csv")
    origin, start, events = (
        log.meta["clock_origin_s"],
        log.meta["policy_start_s"],
        log.meta["events_s"],
    )
    # the bridge kept real time and 200 Hz; our commands all passed (they carry a CRC)
    assert stats["states_published"] >= 0.9 * UNITREE_MUJOCO_STATE_RATE_HZ * stats["wall_time"]
    assert stats["sim_time"] >= 0.9 * stats["wall_time"]
    assert stats["crc_errors"] == 0 and stats["decode_errors"] == 0
    assert stats["commands_received"] >= 0.5 * len(log)
    # it fell from 0.6 m with the motors off before the loop began, then stood up
    assert truth[0, 3] > 0.55
    assert truth_at(truth, origin)[3] < 0.25
    assert truth_at(truth, origin + start)[3] > 0.35
    # tracking over the hold (policy time 2.5-5 s), ground truth
    hold = (truth[:, 0] >= origin + start + 2.5) & (truth[:, 0] < origin + start + 5.0)
    speed = truth[hold, 4].mean()
    assert speed >= 0.9 * V_CMD, f"{speed:.3f} m/s of {V_CMD}"
    # the ending: the ramp, stood still, then lay down and was damped, level all along
    assert events["still"] is not None and events["liedown"] == events["still"]
    at_liedown = truth_at(truth, origin + events["liedown"])
    assert np.linalg.norm(at_liedown[4:6]) < 0.05 and at_liedown[3] > 0.35
    assert truth_at(truth, origin + events["damping"])[3] < 0.25
    quat = truth[truth[:, 0] >= origin + events["stop"], 8:12]
    up = np.clip(1.0 - 2.0 * (quat[:, 1] ** 2 + quat[:, 2] ** 2), -1.0, 1.0)
    assert np.degrees(np.arccos(up)).max() < 15.0


@needs_sdk
def test_damping_reaches_the_wire_within_60_ms_of_the_simulator_dying(tmp_path):
    """The bridge (unitree-mujoco mode) is killed in the policy phase; a wire tap in this
    process sees the last ``rt/lowstate`` and the first damping ``rt/lowcmd`` after it: the
    stale-state watchdog (50 ms on the receive clock) damps within 60 ms on the wire (62 ms
    was seen before)."""
    from atros_wbc.deploy.wiretap import WireTap

    tap = WireTap("lo", DOMAIN)
    bridge = UnitreeMujocoBridge(tmp_path)
    deploy = subprocess.Popen(
        [sys.executable, str(DEPLOY), "--backend", "go2w", "--robot", "unitree-mujoco",
         "--interface", "lo", "--domain", str(DOMAIN), "--commands",
         str(commands_csv(tmp_path / "v.csv", V_CMD, 20.0)), "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        deadline = time.perf_counter() + 120.0
        policy_kp = float(C.POLICY_KP[0])
        while time.perf_counter() < deadline and deploy.poll() is None:
            with tap._lock:
                kp, stamps = list(tap.command_kp), list(tap.command_times)
            first = next((t for k, t in zip(kp, stamps, strict=True) if k == policy_kp), None)
            if first is not None and stamps[-1] - first > 1.0:  # 1 s into the policy phase
                break
            time.sleep(0.05)
        assert deploy.poll() is None, deploy.communicate()
        bridge.proc.kill()
        out, err = deploy.communicate(timeout=60)
    finally:
        if deploy.poll() is None:
            deploy.kill()
        bridge.proc.kill()
        bridge.proc.communicate()
        tap.close()
    summary = tap.summary()
    assert "run ended: stale_state (no new robot state for 5" in out, out + err
    assert summary["commands_after_last_state"] > 0
    assert not summary["damping_before_last_state"]
    assert 45.0 < summary["damping_latency_ms"] <= 60.0, summary
    assert summary["state_rate_hz"] >= 0.9 * UNITREE_MUJOCO_STATE_RATE_HZ
