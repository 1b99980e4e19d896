"""The Unitree SDK2 DDS backend: message encoding (slot order, float32, CRC) and real DDS
traffic over loopback between :class:`SimDDSBridge` and :class:`Go2WRobot`.

The loopback tests use a DDS domain derived from the pid (one per pytest process: the SDK has
one participant per process) on interface ``lo`` only.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from atros_wbc.control import MotorCommand
from atros_wbc.deploy.interface import LowState, damping_command
from atros_wbc.robot.constants import (
    ACTUATOR_NAMES,
    HARDWARE_MOTOR_NAMES,
    LEG_IDS,
    NUM_JOINTS,
    WHEEL_IDS,
)

HAVE_SDK = importlib.util.find_spec("unitree_sdk2py") is not None
_skip_without_sdk = pytest.mark.skipif(not HAVE_SDK, reason='needs pip install -e ".[hardware]"')


def needs_sdk(test):
    """A test of the hardware tier: marked ``hardware``, skipped only without the extra."""
    return pytest.mark.hardware(_skip_without_sdk(test))


if HAVE_SDK:
    from atros_wbc.deploy import unitree as U

DOMAIN = 100 + os.getpid() % 100  # DDS domain of this test process (100..199)
WHEEL_TARGET = 5.0  # rad/s
STATES_ALONE_HZ = 475.0  # rt/lowstate rate [Hz] the bridge must sustain alone (95 % of 500 Hz)
# ... and in any 2 s window of it (90 %): the bridge drops a state rather than burst when the
# scheduler wakes it a period late, so a short window on a loaded 2-core machine reads lower.
STATES_WINDOW_HZ = 450.0
REALTIME_FACTOR = 0.95  # simulated over wall time the bridge must sustain beside the loop
RTOL = 1e-6  # float32 on the wire


def distinct_command() -> MotorCommand:
    """A command whose every field differs per model joint (so a misordered slot shows)."""
    i = np.arange(NUM_JOINTS, dtype=float)
    return MotorCommand(q=0.1 * i - 0.7, dq=-0.3 * i, kp=20.0 + i, kd=0.5 + 0.1 * i, tau=0.25 * i)


def wheel_velocity_command(target: float) -> MotorCommand:
    """Legs damped; wheels in velocity mode: kp 0, kd 1 N m s/rad, dq = ``target`` [rad/s]."""
    cmd = damping_command()
    cmd.kp[WHEEL_IDS] = 0.0
    cmd.kd[WHEEL_IDS] = 1.0
    cmd.dq[WHEEL_IDS] = target
    return cmd


def assert_command_close(a: MotorCommand, b: MotorCommand, rtol: float = RTOL) -> None:
    for name in ("q", "dq", "kp", "kd", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=rtol, atol=1e-7)


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------
@needs_sdk
def test_lowcmd_round_trip_and_slot_order() -> None:
    cmd = distinct_command()
    msg = U.encode_lowcmd(cmd)
    # Through the wire format (CDR, float32) and back.
    wire = type(msg).deserialize(msg.serialize())
    assert U.crc_ok(wire)
    assert_command_close(U.decode_lowcmd(wire), cmd)

    assert list(wire.head) == [0xFE, 0xEF] and wire.level_flag == 0xFF
    assert len(wire.motor_cmd) == 20
    for slot, name in enumerate(HARDWARE_MOTOR_NAMES):
        j = ACTUATOR_NAMES.index(name)
        m = wire.motor_cmd[slot]
        assert m.mode == 0x01
        np.testing.assert_allclose(
            [m.q, m.dq, m.kp, m.kd, m.tau],
            [cmd.q[j], cmd.dq[j], cmd.kp[j], cmd.kd[j], cmd.tau[j]],
            rtol=RTOL,
            atol=1e-7,
        )
    # Slot 12 is FR_wheel, model joint 3 (kp 23); slot 3 is FL_hip, model joint 4 (kp 24).
    assert HARDWARE_MOTOR_NAMES[12] == "FR_wheel" and wire.motor_cmd[12].kp == 23.0
    assert HARDWARE_MOTOR_NAMES[3] == "FL_hip" and wire.motor_cmd[3].kp == 24.0
    for slot in range(16, 20):
        m = wire.motor_cmd[slot]
        assert (m.mode, m.q, m.dq, m.kp, m.kd, m.tau) == (0, 0.0, 0.0, 0.0, 0.0, 0.0)


@needs_sdk
def test_lowcmd_crc_detects_corruption() -> None:
    msg = U.encode_lowcmd(distinct_command())
    assert msg.crc != 0 and U.crc_ok(msg)
    msg.motor_cmd[5].kp += 1.0
    assert not U.crc_ok(msg)
    msg.motor_cmd[5].kp -= 1.0
    assert U.crc_ok(msg)
    msg.level_flag = 0x00
    assert not U.crc_ok(msg)
    msg.level_flag = 0xFF
    msg.crc ^= 1
    assert not U.crc_ok(msg)


def randomize_fields(value, rng: np.random.Generator) -> None:
    """Every scalar field of an IDL message (nested structs and arrays too) set to a random
    value of its kind: floats in +-100, integers in 0..100 (inside every field's range)."""
    import dataclasses

    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        if dataclasses.is_dataclass(item):
            randomize_fields(item, rng)
        elif isinstance(item, list):
            for i, x in enumerate(item):
                if dataclasses.is_dataclass(x):
                    randomize_fields(x, rng)
                else:
                    item[i] = type(x)(
                        rng.uniform(-100, 100) if isinstance(x, float) else rng.integers(101)
                    )
        elif isinstance(item, float):
            setattr(value, f.name, float(np.float32(rng.uniform(-100, 100))))
        else:
            setattr(value, f.name, int(rng.integers(101)))


@needs_sdk
@pytest.mark.parametrize("kind", ["lowcmd", "lowstate"])
def test_message_crc_equals_the_sdks_on_every_field(kind: str) -> None:
    """The one-call packing agrees with the SDK's CRC bit for bit, with every field (reserved
    ones, BMS, remote, ...) random, so a field out of order or a wrong pad shows."""
    sdk = U.load_sdk()
    rng = np.random.default_rng(0)
    for _ in range(20):
        msg = sdk.default_lowcmd() if kind == "lowcmd" else sdk.default_lowstate()
        randomize_fields(msg, rng)
        assert U.message_crc(msg) == int(sdk.crc.Crc(msg))
        wire = type(msg).deserialize(msg.serialize())  # uint8 arrays come back as bytes
        assert U.message_crc(wire) == U.message_crc(msg)
    msg.crc = U.message_crc(msg)
    assert U.crc_ok(msg)
    msg.reserve += 1  # the last word the CRC covers (the crc field follows)
    assert not U.crc_ok(msg)


@needs_sdk
def test_lowcmd_rejects_non_finite_and_decodes_motor_off_as_no_torque() -> None:
    for bad in (np.nan, np.inf, 1e39):  # 1e39 overflows float32
        cmd = damping_command()
        cmd.kd[2] = bad
        with pytest.raises(ValueError, match="not finite"):
            U.encode_lowcmd(cmd)
    msg = U.encode_lowcmd(distinct_command())
    msg.motor_cmd[12].mode = 0x00  # FR_wheel off
    decoded = U.decode_lowcmd(msg)
    j = ACTUATOR_NAMES.index("FR_wheel")
    assert (decoded.q[j], decoded.dq[j], decoded.kp[j], decoded.kd[j], decoded.tau[j]) == (0,) * 5
    assert decoded.kp[ACTUATOR_NAMES.index("FR_hip")] == 20.0


@needs_sdk
def test_lowstate_round_trip() -> None:
    rng = np.random.default_rng(3)
    yaw = 0.3
    state = LowState(
        stamp=12.345,
        quat=np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]),
        gyro=rng.normal(size=3),
        accel=np.array([0.1, -0.2, 9.81]),
        q=rng.uniform(-2.0, 2.0, NUM_JOINTS),
        dq=rng.normal(scale=3.0, size=NUM_JOINTS),
        tau_est=rng.normal(scale=5.0, size=NUM_JOINTS),
        battery_voltage=28.8,
        battery_current=3.5,
        base_pos=np.ones(3),  # ground truth: not sent
    )
    msg = U.encode_lowstate(state)
    wire = type(msg).deserialize(msg.serialize())
    assert U.crc_ok(wire)
    assert wire.tick == 12345 and list(wire.head) == [0xFE, 0xEF]
    np.testing.assert_allclose(wire.imu_state.rpy, [0.0, 0.0, yaw], atol=1e-6)
    j = ACTUATOR_NAMES.index("RL_wheel")
    assert HARDWARE_MOTOR_NAMES[15] == "RL_wheel"
    np.testing.assert_allclose(wire.motor_state[15].q, state.q[j], rtol=RTOL)

    back = U.decode_lowstate(wire)
    assert back.stamp == pytest.approx(12.345, abs=1e-12)
    for name in ("quat", "gyro", "accel", "q", "dq", "tau_est"):
        np.testing.assert_allclose(getattr(back, name), getattr(state, name), rtol=RTOL, atol=1e-7)
    assert back.battery_voltage == pytest.approx(28.8, rel=RTOL)
    assert back.battery_current == pytest.approx(3.5, rel=RTOL)
    assert back.base_pos is None and back.base_lin_vel is None and back.wheel_contact is None

    state.battery_voltage = state.battery_current = None
    back = U.decode_lowstate(U.encode_lowstate(state))
    assert back.battery_voltage is None and back.battery_current is None
    wire.motor_state[0].dq += 0.5
    assert not U.crc_ok(wire)


# ---------------------------------------------------------------------------------------------
# The wire codec: serialized samples without IDL objects (what the bridge and Go2WRobot send)
# ---------------------------------------------------------------------------------------------
def random_state(rng: np.random.Generator, battery: bool = True) -> LowState:
    """A state with every field random (a unit quaternion; battery reading or none)."""
    quat = rng.normal(size=4)
    return LowState(
        stamp=float(rng.uniform(0.0, 5e6)),  # past 2^32 ms: the tick wraps
        quat=quat / np.linalg.norm(quat),
        gyro=rng.normal(size=3),
        accel=rng.normal(scale=5.0, size=3),
        q=rng.uniform(-3.0, 3.0, NUM_JOINTS),
        dq=rng.normal(scale=10.0, size=NUM_JOINTS),
        tau_est=rng.normal(scale=20.0, size=NUM_JOINTS),
        battery_voltage=float(rng.uniform(20.0, 30.0)) if battery else None,
        battery_current=float(rng.normal(scale=5.0)) if battery else None,
    )


def random_command(rng: np.random.Generator) -> MotorCommand:
    """A command with every field random (targets [rad, rad/s], gains, torques [N m])."""
    return MotorCommand(
        q=rng.uniform(-3.0, 3.0, NUM_JOINTS),
        dq=rng.normal(scale=10.0, size=NUM_JOINTS),
        kp=rng.uniform(0.0, 100.0, NUM_JOINTS),
        kd=rng.uniform(0.0, 10.0, NUM_JOINTS),
        tau=rng.normal(scale=10.0, size=NUM_JOINTS),
    )


@needs_sdk
@pytest.mark.parametrize("kind", ["LowCmd_", "LowState_"])
def test_wire_layout_is_the_sdks_serialization_and_crc(kind: str) -> None:
    """The CDR layout packs every field (all random) to the bytes of cyclonedds' serializer,
    and the layout's CRC over those bytes is the SDK's CRC of the message."""
    sdk = U.load_sdk()
    layout = U.wire_layout(kind)
    rng = np.random.default_rng(1)
    for _ in range(20):
        msg = sdk.default_lowcmd() if kind == "LowCmd_" else sdk.default_lowstate()
        randomize_fields(msg, rng)
        leaves: list = []
        U._leaves(msg, leaves)
        data = msg.serialize()
        assert data[:4] == U.CDR_LE_HEADER and layout.plain(data)
        assert layout.cdr.pack(*leaves) == data[4:]
        assert layout.crc(data) == int(sdk.crc.Crc(msg)) == U.message_crc(msg)
        assert layout.stored_crc(data) == msg.crc


@needs_sdk
def test_encoders_give_the_sdks_bytes() -> None:
    """A reused encoder gives, sample after sample, the bytes of ``encode_*`` + ``serialize``."""
    rng = np.random.default_rng(2)
    commands, states = U.LowCmdEncoder(), U.LowStateEncoder()
    for k in range(20):
        cmd = distinct_command() if k == 0 else random_command(rng)
        assert commands.encode(cmd) == U.encode_lowcmd(cmd).serialize()
        state = random_state(rng, battery=k % 2 == 0)
        assert states.encode(state) == U.encode_lowstate(state).serialize()
    bad = damping_command()
    bad.kp[3] = np.inf
    with pytest.raises(ValueError, match=r"MotorCommand\.kp: not finite"):
        commands.encode(bad)
    state = random_state(rng)
    state.tau_est[0] = 1e39  # overflows float32
    with pytest.raises(ValueError, match=r"LowState\.tau_est: not finite"):
        states.encode(state)
    state = random_state(rng)
    state.stamp = -1.0
    with pytest.raises(ValueError, match="stamp"):
        states.encode(state)
    cmd = random_command(rng)  # a refused sample leaves nothing behind
    assert commands.encode(cmd) == U.encode_lowcmd(cmd).serialize()


@needs_sdk
def test_wire_decoders_equal_the_sdk_path_and_check_the_crc() -> None:
    """``lowcmd_from_wire`` / ``lowstate_from_wire`` give exactly what ``deserialize`` then
    ``decode_*`` give (a slot out of servo mode: no torque), refuse a wrong CRC, and read
    another encoding (XCDR2, big-endian) through the SDK's deserializer."""
    from cyclonedds.idl._support import Endianness

    sdk = U.load_sdk()
    rng = np.random.default_rng(4)
    for _ in range(10):
        msg = U.encode_lowcmd(random_command(rng))
        msg.motor_cmd[int(rng.integers(16))].mode = 0x00  # that motor off
        msg.crc = U.message_crc(msg)
        data = msg.serialize()
        assert_command_close(U.lowcmd_from_wire(data), U.decode_lowcmd(msg), rtol=0.0)
        state = random_state(rng, battery=bool(rng.integers(2)))
        wire = U.encode_lowstate(state).serialize()
        got, want = U.lowstate_from_wire(wire), U.decode_lowstate(sdk.LowState_.deserialize(wire))
        for name in ("stamp", "quat", "gyro", "accel", "q", "dq", "tau_est"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        assert (got.battery_voltage, got.battery_current) == (
            want.battery_voltage,
            want.battery_current,
        )
    for sample, decode in ((data, U.lowcmd_from_wire), (wire, U.lowstate_from_wire)):
        for at in (6, len(sample) // 2, len(sample) - 1):  # level_flag, a motor, the crc itself
            corrupt = bytearray(sample)
            corrupt[at] ^= 0x10
            with pytest.raises(U.CrcMismatch):
                decode(bytes(corrupt))
    for other in (
        msg.serialize(use_version_2=True),
        msg.serialize(endianness=Endianness.Big),
    ):
        assert not U.wire_layout("LowCmd_").plain(other)
        assert_command_close(U.lowcmd_from_wire(other), U.decode_lowcmd(msg), rtol=0.0)


def test_import_without_sdk() -> None:
    """The module imports without the SDK; using it raises HardwareUnavailable (an
    ImportError) naming the install command."""
    code = (
        "import sys\n"
        "sys.modules['unitree_sdk2py'] = None\n"
        "sys.modules['cyclonedds'] = None\n"
        "import atros_wbc.deploy.unitree as U\n"
        "from atros_wbc.deploy.interface import damping_command\n"
        "assert issubclass(U.HardwareUnavailable, ImportError)\n"
        "try:\n"
        "    U.encode_lowcmd(damping_command())\n"
        "except U.HardwareUnavailable as e:\n"
        "    print(e)\n"
        "else:\n"
        "    raise SystemExit('no error')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert 'pip install -e ".[hardware]"' in out.stdout
    assert "unitree-sdk2py-dimos==1.0.3" in out.stdout


# ---------------------------------------------------------------------------------------------
# DDS over loopback
# ---------------------------------------------------------------------------------------------
@needs_sdk
def test_initialize_channels_is_once_per_process() -> None:
    U.initialize_channels(DOMAIN, "lo")
    U.initialize_channels(DOMAIN, "lo")  # same arguments: a no-op
    assert U.channels_config() == (DOMAIN, "lo")
    with pytest.raises(RuntimeError, match="already initialized"):
        U.initialize_channels(DOMAIN + 1, "lo")
    with pytest.raises(RuntimeError, match="already initialized"):
        U.initialize_channels(DOMAIN, "eth0")


@needs_sdk
def test_release_motion_service_without_a_robot_gives_up(capsys) -> None:
    """The motion-switcher RPC runs against the real SDK client; with no robot on this domain
    nothing answers, and the call gives up after its timeout (plus the SDK client's one-time
    0.5 s set-up) with a result that says so, the SDK's own error prints silenced."""
    t0 = time.perf_counter()
    result = U.release_motion_service(timeout_s=1.0, poll_s=0.05, rpc_timeout_s=0.3)
    elapsed = time.perf_counter() - t0
    assert not result.released and not result.answered and result.mode == ""
    assert 1.0 <= result.elapsed_s <= 1.4 and elapsed <= 2.5
    assert result.calls >= 2 and result.sdk_errors == result.calls  # no request delivered
    assert "no answer from the motion switcher within 1." in result.message()
    assert "send request error" not in capsys.readouterr().out


def _wheel_speeds(robot: U.Go2WRobot, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Wheel ``dq`` and ``tau_est`` (model order) of the states read over ``duration_s``."""
    dq, tau = [], []
    end = time.perf_counter() + duration_s
    while time.perf_counter() < end:
        s = robot.read()
        dq.append(s.dq[WHEEL_IDS])
        tau.append(s.tau_est[WHEEL_IDS])
        time.sleep(0.01)
    return np.array(dq), np.array(tau)


@needs_sdk
def test_loopback_bridge_process_and_go2w_robot() -> None:
    """A bridge in its own process and a Go2WRobot here: the bridge keeps up with the robot's
    500 Hz state stream in real time (no deployment loop beside it), and a wheel-velocity
    command through ``write`` spins the simulated wheels."""
    from atros_wbc.deploy.benchmark import bridge_figures

    bridge = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "atros_wbc.deploy.bridge",
            "--scenario",
            "flat",
            "--interface",
            "lo",
            "--domain",
            str(DOMAIN),
            "--duration",
            "30",  # a bound only: the test stops it
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    robot = U.Go2WRobot(interface="lo", domain=DOMAIN)
    try:
        assert robot.wait_for_state(15.0) is not None, "no rt/lowstate from the bridge"
        n0, t0, s0 = robot.received, time.perf_counter(), robot.read()
        time.sleep(2.0)
        n1, t1, s1 = robot.received, time.perf_counter(), robot.read()
        rate = (n1 - n0) / (t1 - t0)
        assert rate >= STATES_WINDOW_HZ, f"rt/lowstate received at {rate:.0f} Hz"
        assert 0.5 < (s1.stamp - s0.stamp) / (t1 - t0) < 1.5  # the sim runs in real time
        assert 0.0 <= time.perf_counter() - robot.last_receive_time < 0.1
        dq_before, _ = _wheel_speeds(robot, 0.2)
        assert np.abs(dq_before.mean(axis=0)).max() < 1.0  # lying still, wheels damped

        cmd = wheel_velocity_command(WHEEL_TARGET)
        end = time.perf_counter() + 1.5
        while time.perf_counter() < end:  # 100 Hz for 1.5 s (the wheels settle in ~0.4 s)
            robot.write(cmd)
            time.sleep(0.01)
        dq, tau = _wheel_speeds(robot, 0.3)
        robot.write(damping_command())
        sent = robot.sent
        # Rolling the lying robot costs some torque: ~4.1 of 5 rad/s in the sim.
        assert np.all((dq.mean(axis=0) > 3.0) & (dq.mean(axis=0) < 5.5)), dq.mean(axis=0)
        # The wheels' torque is the motor law kd (dq_target - dq) with kd = 1.
        np.testing.assert_allclose(tau.mean(axis=0), (WHEEL_TARGET - dq).mean(axis=0), atol=0.3)
        assert robot.crc_errors == 0
    finally:
        robot.close()
        bridge.send_signal(signal.SIGTERM)
        out, err = bridge.communicate(timeout=20)
    assert bridge.returncode == 0, err
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["crc_errors"] == 0 and stats["decode_errors"] == 0
    assert 0.5 * sent <= stats["commands_received"] <= sent
    figures = bridge_figures(stats)
    assert figures["states_per_s"] >= STATES_ALONE_HZ, figures
    assert figures["realtime_factor"] >= REALTIME_FACTOR, figures


@needs_sdk
def test_in_process_bridge_shares_the_participant() -> None:
    """Bridge thread and Go2WRobot in one process (one participant, same domain/interface):
    commands arrive bit-exact in float32, a corrupted one is counted and dropped."""
    from atros_wbc.deploy.bridge import SimDDSBridge
    from atros_wbc.deploy.sim import SimRobot, SimRobotConfig

    sim = SimRobot(SimRobotConfig(scenario="flat", noise=False))
    bridge = SimDDSBridge(sim, interface="lo", domain=DOMAIN, state_rate_hz=500.0)
    bridge.start()
    robot = U.Go2WRobot(interface="lo", domain=DOMAIN)
    sdk = U.load_sdk()
    raw = sdk.channel.ChannelPublisher(U.LOWCMD_TOPIC, sdk.LowCmd_)
    raw.Init()

    def wait(predicate, timeout_s: float = 5.0) -> bool:
        end = time.perf_counter() + timeout_s
        while not predicate() and time.perf_counter() < end:
            time.sleep(0.005)
        return predicate()

    try:
        assert robot.wait_for_state(5.0) is not None
        cmd = distinct_command()
        cmd.kp[LEG_IDS] *= 0.1  # gentle: the sim really runs it
        robot.write(cmd)
        assert wait(lambda: bridge.snapshot().commands_received >= 1)
        assert wait(lambda: sim.command.kp[0] == np.float32(cmd.kp[0]))
        for name in ("q", "dq", "kp", "kd", "tau"):  # float32 exactly, model order
            np.testing.assert_array_equal(
                getattr(sim.command, name), getattr(cmd, name).astype(np.float32)
            )

        bad = U.encode_lowcmd(damping_command())
        bad.motor_cmd[0].kd += 1.0  # CRC now stale
        raw.Write(bad)
        assert wait(lambda: bridge.snapshot().crc_errors == 1)
        time.sleep(0.02)
        np.testing.assert_array_equal(sim.command.kp, cmd.kp.astype(np.float32))  # dropped

        # the newest state is the simulation's: stop the physics first (it runs on while we
        # compare), let the last sample arrive, then compare
        robot.write(damping_command())
        bridge.stop()
        time.sleep(0.05)
        state = robot.read()
        assert robot.crc_errors == 0 and robot.received > 0
        np.testing.assert_allclose(state.q[LEG_IDS], sim.data.qpos[7 + LEG_IDS], atol=0.05)
    finally:
        robot.write(damping_command())
        U.close_channel(raw)
        robot.close()
        bridge.stop()
    stats = bridge.snapshot()
    assert stats.commands_received >= 1 and stats.states_published > 0
    assert stats.sim_time == pytest.approx(stats.wall_time, abs=0.25)


@needs_sdk
def test_policy_drives_the_bridged_robot_over_loopback_dds() -> None:
    """The deployment loop, the shipped hybrid policy and its safety filter drive the robot in
    a bridge process through Go2WRobot: the exact hardware code path, on ``lo`` only. The
    bridge keeps real time beside the loop (>= 0.95 x) and the run completes: a slow bridge
    fails this test, it is never skipped (only the missing hardware extra skips it)."""
    from atros_wbc.baseline.safety import SafeActionController, SafetyFilter
    from atros_wbc.deploy.backends import open_backend
    from atros_wbc.deploy.benchmark import bridge_figures
    from atros_wbc.deploy.loop import DeployLoop, LoopConfig
    from atros_wbc.policy.runtime import PolicyRuntime
    from atros_wbc.robot.constants import ASSETS_DIR

    policy = SafeActionController(PolicyRuntime(ASSETS_DIR / "policies" / "hybrid"), SafetyFilter())
    backend = open_backend("sim-dds", interface="lo", domain=DOMAIN)
    config = LoopConfig(standup_s=1.0, settle_s=0.5, duration_s=3.0)
    try:
        loop = DeployLoop(backend.robot, policy, lambda t: np.array([0.8, 0.0, 0.0]), config,
                          backend.clock, {"mass": backend.mass})  # fmt: skip
        result = loop.run()
        received = backend.robot.received
    finally:
        backend.close()
    bridge = backend.meta["bridge"]
    figures = bridge_figures(bridge)
    # where the bridge's wall time went, for the failure messages
    spent = (
        f"{figures['states_per_s']:.0f} states/s at {figures['publish_ms']:.2f} ms each, "
        f"physics {figures['physics_ms']:.2f} ms a step, max lag {bridge['max_lag_s'] * 1e3:.0f} "
        f"ms"
    )
    pace = figures["realtime_factor"]  # simulated over wall time
    assert pace >= REALTIME_FACTOR, f"bridge at {pace:.2f} x real time beside the loop ({spent})"
    assert result.reason == "completed", f"{result.detail} ({spent})"
    # loopback DDS delivers the bridge's state stream; no gap reached the 50 ms watchdog
    assert received > 0.5 * bridge["states_published"] > 0
    assert bridge["crc_errors"] == 0 and bridge["decode_errors"] == 0
    # most commands arrive: the bridge's keep-last-1 reader hands over the newest sample when
    # its listener thread is starved (2 cores, the test suite beside it)
    assert bridge["commands_received"] >= 0.5 * len(result.tick_times)
    assert bridge["distance_m"] > 1.5 * pace  # 0.8 m/s for 3 s, from standing
    # the log's distance (the PRPN estimator's velocity, integrated) agrees with the truth
    log = result.log
    assert log.meta["base_motion_source"] == "estimator"
    estimated = np.linalg.norm(log.base_pos[-1, :2] - log.base_pos[0, :2])
    # the log integrates over the loop's wall clock, the bridge ran `pace` times as much physics
    estimated *= pace
    assert abs(estimated - bridge["distance_m"]) < 0.25 * bridge["distance_m"], spent


@needs_sdk
def test_sim_dds_backend_says_when_its_bridge_never_publishes(monkeypatch) -> None:
    """The backend waits for the bridge's first state (process start-up is not a robot fault);
    a bridge that publishes nothing in time is stopped and named in the error."""
    from atros_wbc.deploy import backends

    with pytest.raises(ValueError, match="unknown scenario 'moon'"):
        backends.open_backend("sim-dds", scenario="moon", interface="lo", domain=DOMAIN)
    monkeypatch.setattr(backends, "BRIDGE_START_TIMEOUT_S", 0.01)
    spawned = []
    popen = subprocess.Popen

    def recording_popen(*args, **kwargs):
        spawned.append(popen(*args, **kwargs))
        return spawned[-1]

    monkeypatch.setattr(backends.subprocess, "Popen", recording_popen)
    with pytest.raises(RuntimeError, match=r"published no robot state on 'lo'.*within 0.01 s"):
        backends.open_backend("sim-dds", interface="lo", domain=DOMAIN)
    assert len(spawned) == 1 and spawned[0].poll() is not None  # the bridge was stopped
