"""The single-robot simulator: the physics-rate motor law, wheel contacts, the closed loop."""

from __future__ import annotations

import numpy as np

from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot import constants as C
from atros_wbc.robot.views import joint_pos, joint_vel
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.sim.single import SingleRobotSim, control_steps, run_closed_loop
from atros_wbc.sim.world import ScenarioWorld


class StandController:
    """Holds the default pose with the standing gains, wheels braked; counts its calls."""

    control_dt = 0.02

    def __init__(self) -> None:
        self.calls: list[float] = []

    def reset(self, state: RobotState) -> None:
        self.calls.clear()

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        self.calls.append(state.time)
        q = np.where(C.WHEEL_MASK, 0.0, C.DEFAULT_JOINT_POS)
        return MotorCommand(q=q, kp=C.STAND_KP.copy(), kd=C.STAND_KD.copy())


def _world() -> ScenarioWorld:
    return ScenarioWorld(make_scenario("flat"))


def test_motor_step_applies_the_motor_law_of_the_state_before_the_step() -> None:
    world = _world()
    sim = SingleRobotSim(world.model, world.layout)
    sim.reset(world.initial_qpos(np.random.default_rng(0)))
    cmd = StandController().act(sim.robot_state(), np.zeros(3))
    for _ in range(20):
        expected = cmd.torque(joint_pos(sim.data.qpos).copy(), joint_vel(sim.data.qvel).copy())
        tau = sim.motor_step(cmd)
        np.testing.assert_allclose(tau, expected, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(sim.data.actuator_force, tau, atol=1e-12)


def test_wheel_contacts_from_the_contact_list_equal_the_sensors() -> None:
    world = _world()
    sim = SingleRobotSim(world.model, world.layout)
    sensorless = SingleRobotSim(world.model, data=sim.data)  # the same state, no layout
    qpos = world.initial_qpos(np.random.default_rng(1))
    qpos[2] += 0.05  # dropped: the wheels leave and touch the ground
    sim.reset(qpos)
    cmd = StandController().act(sim.robot_state(), np.zeros(3))
    seen = set()
    for _ in range(300):
        sim.motor_step(cmd)
        touching = sim.wheel_contact()
        np.testing.assert_array_equal(sensorless.wheel_contact(), touching)
        seen.add(bool(touching.any()))
    assert seen == {False, True}


def test_closed_loop_calls_the_controller_every_control_period_and_records_every_step() -> None:
    world = _world()
    sim = SingleRobotSim(world.model, world.layout)
    sim.reset(world.initial_qpos(np.random.default_rng(2)))
    ctl, rec = StandController(), TrajectoryRecorder()
    every = control_steps(ctl.control_dt, sim.dt)
    run_closed_loop(sim, ctl, 10 * every, lambda s: np.array([0.3, 0.0, 0.0]), rec)
    assert len(ctl.calls) == 10 and len(rec) == 10 * every
    log = rec.log({})
    np.testing.assert_allclose(np.diff(ctl.calls), ctl.control_dt, atol=1e-9)
    np.testing.assert_array_equal(log.command[:, 0], 0.3)

    stopped = TrajectoryRecorder()
    run_closed_loop(sim, ctl, 100, lambda s: np.zeros(3), stopped, after_step=lambda k, a: k == 6)
    assert len(stopped) == 7


def test_a_braked_airborne_wheel_settles_without_chatter() -> None:
    """The legged policy's brake (wheel kd 5 N m s/rad on about 0.011 kg m^2: kd dt / I = 2.2
    at 5 ms) stops a spinning airborne wheel monotonically: the motor law runs implicitly inside
    the actuators, where an explicit torque held over the step diverged into saturation."""
    world = _world()
    world.model.opt.gravity[:] = 0.0  # the robot floats above the ground
    sim = SingleRobotSim(world.model, world.layout)
    qpos = world.initial_qpos(np.random.default_rng(3))
    qpos[2] += 1.0
    sim.reset(qpos)
    sim.data.qvel[6:][C.WHEEL_MASK] = 4.0  # rad/s: the brake's 20 N m stays unsaturated
    kd = np.where(C.WHEEL_MASK, 5.0, C.STAND_KD)
    kp = np.where(C.WHEEL_MASK, 0.0, C.STAND_KP)
    cmd = MotorCommand(q=np.where(C.WHEEL_MASK, 0.0, qpos[7:]), kp=kp, kd=kd)
    speeds, torques = [], []
    for _ in range(40):
        torques.append(sim.motor_step(cmd)[C.WHEEL_MASK])
        speeds.append(joint_vel(sim.data.qvel)[C.WHEEL_MASK].copy())
    speeds, torques = np.array(speeds), np.array(torques)
    assert np.all(speeds > -1e-6)  # never reverses
    assert np.all(np.diff(speeds, axis=0) <= 1e-9)  # slows down every step
    assert speeds[-1].max() < 0.05  # and stops (time constant I / kd, about 2 ms)
    assert np.abs(torques).max() <= 5.0 * 4.0 + 1e-9  # kd x the initial speed, unsaturated
    # the same torque held explicitly over the step overshoots: dq' = dq (1 - kd dt / I) < -dq
    inertia = 5.0 * sim.dt / 2.2
    assert 1.0 - 5.0 * sim.dt / inertia < -1.0


def test_motor_step_saturates_at_the_torque_speed_envelope() -> None:
    """A wheel commanded far above its speed gets only the envelope's torque at its speed."""
    from atros_wbc.robot.actuation import torque_limits

    world = _world()
    world.model.opt.gravity[:] = 0.0
    sim = SingleRobotSim(world.model, world.layout)
    qpos = world.initial_qpos(np.random.default_rng(4))
    qpos[2] += 1.0
    sim.reset(qpos)
    sim.data.qvel[6:][C.WHEEL_MASK] = 25.0  # rad/s, above the current-limited range
    dq_des = np.where(C.WHEEL_MASK, 1000.0, 0.0)
    kd = np.where(C.WHEEL_MASK, 0.5, C.STAND_KD)
    cmd = MotorCommand(q=np.where(C.WHEEL_MASK, 0.0, qpos[7:]), dq=dq_des, kp=C.STAND_KP, kd=kd)
    dq = joint_vel(sim.data.qvel).copy()
    tau = sim.motor_step(cmd)
    lo, hi = torque_limits(dq)
    np.testing.assert_allclose(tau[C.WHEEL_MASK], hi[C.WHEEL_MASK], rtol=1e-12)
    assert 10.0 < hi[C.WHEEL_MASK].max() < 0.7 * C.TORQUE_LIMIT[C.WHEEL_MASK].min()
