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
        np.testing.assert_array_equal(tau, expected)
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
