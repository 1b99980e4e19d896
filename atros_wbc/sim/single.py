"""The single-robot simulator: one Go2W in one MuJoCo world, stepped one physics step at a time.

Everything that runs one robot outside the batched trainer steps it here: evaluation and
compare (:mod:`atros_wbc.evaluation`), the deploy ``sim`` backend
(:class:`~atros_wbc.deploy.sim.SimRobot`, and through it the sim-to-sim DDS bridge), the demo
and the controllers' tests (:mod:`atros_wbc.sim.runs`), and the per-environment reference
environment of the simulator benchmark (:mod:`atros_wbc.sim.reference_env`).

* :meth:`SingleRobotSim.motor_step` is the physics-rate motor law of a
  :class:`~atros_wbc.control.MotorCommand`, run inside the model's actuators as in training:
  gain 1 on ``ctrl = kp q* + kd dq* + tau_ff``, bias ``-kp q - kd dq``, force range the
  torque-speed envelope at the state before the step
  (:func:`~atros_wbc.robot.actuation.torque_limits`). MuJoCo's ``implicitfast`` integrator
  then treats the motor damping implicitly, so a stiff loop (a braked wheel: kd 5 N m s/rad on
  0.011 kg m^2, kd dt / I = 2.2 at 5 ms) stays stable at any physics step; an explicit torque
  held over the step would chatter into saturation.
* :meth:`SingleRobotSim.step` applies actuator inputs as they are (``"pd"`` models: the motor
  law inside MuJoCo's actuators).
* :meth:`SingleRobotSim.record` appends the state after a step to a
  :class:`~atros_wbc.recorder.TrajectoryRecorder`.
* :func:`run_closed_loop` is the closed loop: a :class:`~atros_wbc.control.Controller` called
  every ``control_dt``, its motor law at every physics step, every step recorded.

The model must put the robot's free joint first (every model of this package does); its state
is read through :mod:`atros_wbc.robot.views`.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from atros_wbc.control import Controller, MotorCommand, RobotState
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot.actuation import torque_limits
from atros_wbc.robot.constants import BASE_BODY_NAME, WHEEL_BODY_NAMES
from atros_wbc.robot.views import (
    base_ang_vel,
    base_lin_vel,
    base_pos,
    base_quat,
    joint_pos,
    joint_vel,
)
from atros_wbc.sim.sensors import SensorLayout


def robot_state(model: mujoco.MjModel, data: mujoco.MjData) -> RobotState:
    """The :class:`RobotState` of a robot-first MuJoCo model (ground truth base pose/velocity).

    The gyro is the base angular velocity (the IMU site is aligned with the base, and MuJoCo's
    sensors are evaluated before integration, so they lag the state by one physics step); the
    accelerometer is the sensor's (one step behind).
    """
    return RobotState(
        time=data.time,
        quat=base_quat(data.qpos).copy(),
        gyro=base_ang_vel(data.qvel).copy(),
        accel=data.sensor("imu_acc").data.copy(),
        q=joint_pos(data.qpos).copy(),
        dq=joint_vel(data.qvel).copy(),
        tau=data.actuator_force.copy(),
        base_pos=base_pos(data.qpos).copy(),
        base_lin_vel=base_lin_vel(data.qvel).copy(),
    )


class SingleRobotSim:
    """One robot-first MuJoCo ``model`` and its ``data``.

    ``layout``: the environment's sensors (:func:`~atros_wbc.sim.sensors.add_env_sensors`) when
    the model has them; wheel contacts are read from them, else from MuJoCo's contact list.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        layout: SensorLayout | None = None,
        data: mujoco.MjData | None = None,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model) if data is None else data
        self.layout = layout
        self._base = model.body(BASE_BODY_NAME).id
        self._wheels = np.array([model.body(name).id for name in WHEEL_BODY_NAMES])
        self._actuators = _ActuatorSettings.of(model)  # as loaded; step() applies them
        self._motor_law = False  # the actuators hold a motor law (motor_step) right now

    @property
    def dt(self) -> float:
        """The physics step [s]."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    def reset(self, qpos: np.ndarray) -> None:
        """Back to t = 0 at rest in configuration ``qpos (nq,)`` (derived quantities computed)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)

    def robot_state(self) -> RobotState:
        """What a controller reads now (:func:`robot_state`)."""
        return robot_state(self.model, self.data)

    def motor_step(self, command: MotorCommand, wrench: np.ndarray | None = None) -> np.ndarray:
        """One physics step under the motor law of ``command`` (module docstring: inside the
        actuators, damping implicit, saturated by the torque-speed envelope at the joint speeds
        before the step). ``wrench``: a world-frame force and torque ``(6,)`` [N, N m] on the
        base during the step. Returns the actuator torque ``(16,)`` [N m, model order] at the
        state before the step (``data.actuator_force``; equal to
        :meth:`~atros_wbc.control.MotorCommand.torque` there)."""
        m, d = self.model, self.data
        kp, kd = np.asarray(command.kp, float), np.asarray(command.kd, float)
        lo, hi = torque_limits(joint_vel(d.qvel))
        if not self._motor_law:
            m.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
            m.actuator_gainprm[:] = 0.0
            m.actuator_gainprm[:, 0] = 1.0
            m.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[:] = 0.0
            m.actuator_ctrllimited[:] = 0
            m.actuator_forcelimited[:] = 1
            self._motor_law = True
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kd
        m.actuator_forcerange[:, 0] = lo
        m.actuator_forcerange[:, 1] = hi
        d.ctrl[:] = kp * command.q + kd * command.dq + command.tau
        if wrench is not None:
            d.xfrc_applied[self._base] = wrench
        mujoco.mj_step(m, d)
        return d.actuator_force.copy()

    def step(self, ctrl: np.ndarray | None = None, wrench: np.ndarray | None = None) -> None:
        """One physics step with actuator inputs ``ctrl (16,)`` (``None``: the current ones) to
        the actuators as loaded (after a :meth:`motor_step` they are set back first); ``wrench``
        as in :meth:`motor_step`."""
        d = self.data
        if self._motor_law:
            self._actuators.apply(self.model)
            self._motor_law = False
        if ctrl is not None:
            d.ctrl[:] = ctrl
        if wrench is not None:
            d.xfrc_applied[self._base] = wrench
        mujoco.mj_step(self.model, d)

    def wheel_contact(self) -> np.ndarray:
        """``(4,)`` bool, each wheel (FR, FL, RR, RL) touching something, as of the last step
        (contacts are found before integration)."""
        d = self.data
        if self.layout is not None:
            return self.layout.wheels_touching(d.sensordata)
        bodies = self.model.geom_bodyid[d.contact.geom[: d.ncon]]
        return np.isin(self._wheels, bodies)

    def record(self, recorder: TrajectoryRecorder, command: np.ndarray) -> None:
        """Append the current state to ``recorder``: ground-truth base pose and velocity, joints,
        the actuator torques of the last step, the velocity ``command (3,)`` in force and the
        wheel contacts."""
        d = self.data
        recorder.add(
            d.time,
            base_pos(d.qpos),
            base_quat(d.qpos),
            base_lin_vel(d.qvel),
            base_ang_vel(d.qvel),
            joint_pos(d.qpos),
            joint_vel(d.qvel),
            d.actuator_force,
            command,
            self.wheel_contact(),
        )


_ACTUATOR_FIELDS = (
    "actuator_gaintype",
    "actuator_gainprm",
    "actuator_biastype",
    "actuator_biasprm",
    "actuator_ctrllimited",
    "actuator_forcelimited",
    "actuator_forcerange",
)


class _ActuatorSettings(dict):
    """A model's actuator parameters (:data:`_ACTUATOR_FIELDS`), to put back later."""

    @classmethod
    def of(cls, model: mujoco.MjModel) -> _ActuatorSettings:
        return cls({name: getattr(model, name).copy() for name in _ACTUATOR_FIELDS})

    def apply(self, model: mujoco.MjModel) -> None:
        for name, value in self.items():
            getattr(model, name)[:] = value


def control_steps(control_dt: float, physics_dt: float) -> int:
    """Physics steps per controller call (at least one)."""
    return max(1, round(control_dt / physics_dt))


def run_closed_loop(
    sim: SingleRobotSim,
    controller: Controller,
    steps: int,
    command_at: Callable[[SingleRobotSim], np.ndarray],
    recorder: TrajectoryRecorder,
    wrench_at: Callable[[float], np.ndarray] | None = None,
    after_step: Callable[[int, bool], bool] | None = None,
) -> None:
    """Run ``controller`` on ``sim`` from its current state for up to ``steps`` physics steps.

    ``controller.reset`` sees the current state; then every ``controller.control_dt``
    ``command_at(sim)`` gives the velocity command ``(vx, vy, yaw rate)`` [m/s, m/s, rad/s]
    (base frame) and ``controller.act`` the :class:`MotorCommand` whose motor law
    :meth:`SingleRobotSim.motor_step` applies at every physics step until the next call.
    ``wrench_at(t)`` pushes the base (see :meth:`SingleRobotSim.motor_step`). Every step is
    recorded with the command in force; ``after_step(k, acted)`` (``acted``: the controller
    was called before step ``k``) ends the run by returning True.
    """
    controller.reset(sim.robot_state())
    every = control_steps(controller.control_dt, sim.dt)
    command = np.zeros(3)
    motor = MotorCommand()
    for k in range(steps):
        acted = k % every == 0
        if acted:
            command = command_at(sim)
            motor = controller.act(sim.robot_state(), command)
        sim.motor_step(motor, None if wrench_at is None else wrench_at(sim.data.time))
        sim.record(recorder, command)
        if after_step is not None and after_step(k, acted):
            break
