"""The world builder of single-robot runs: one evaluation scenario as one MuJoCo model.

A :class:`ScenarioWorld` is the Go2W (actuators in torque mode, the motor law applied by the
single-robot simulator at every physics step, :mod:`atros_wbc.sim.single`) on the whole course
of a :class:`~atros_wbc.sim.scenarios.Scenario`: its terrain as one height field and its box
geoms, the scenario's contact profile (friction, solref, the wheels' rolling resistance), and
the environment's sensors. Evaluation and compare, the deploy ``sim`` backend (and through it
the sim-to-sim DDS bridge), play and the replays into images and videos all build it here.
"""

from __future__ import annotations

import mujoco
import numpy as np

from atros_wbc.robot.constants import (
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    LEG_IDS,
    WHEEL_BODY_NAMES,
    WHEEL_IDS,
)
from atros_wbc.robot.model import compile_model, load_robot_spec, standing_qpos
from atros_wbc.robot.views import BASE_QUAT, base_pos, base_xy, joint_pos
from atros_wbc.sim.scenarios import START_OFFSET_RAD, Scenario
from atros_wbc.sim.scene import add_terrain, decorate_terrain
from atros_wbc.sim.sensors import SensorLayout, add_env_sensors

START_CLEARANCE = 0.005
"""Height [m] the robot starts above its standing height on the scenario's start."""


class ScenarioWorld:
    """A scenario's MuJoCo model (torque mode, the whole course as one height field and its
    box geoms), its sensor layout and the robot's total mass [kg]."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        spec = load_robot_spec()
        geoms = add_terrain(spec, scenario.terrain, name="ground")
        decorate_terrain(spec, geoms, scenario.terrain.boxes)  # looks only: no physics
        spec.worldbody.add_light(
            pos=[0, 0, 5], dir=[0.3, 0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        )
        profile = scenario.contact_profile
        for geom in geoms:
            geom.priority = 1
            geom.friction = [float(np.mean(profile.friction)), 0.005, 0.0001]
            geom.solref = list(profile.solref)
        add_env_sensors(spec)
        self.model = compile_model(spec, "torque")
        self.layout = SensorLayout.from_model(self.model)
        self._set_mass_dependents()

    def _set_mass_dependents(self) -> None:
        """The robot's mass and the wheels' rolling resistance that scales with it."""
        model = self.model
        self.mass = float(mujoco.mj_getTotalmass(model))  # the ground is on world
        wheel_dofs = FLOATING_BASE_NV + WHEEL_IDS
        model.dof_frictionloss[wheel_dofs] = self.scenario.contact_profile.wheel_friction_loss(
            self.mass
        )

    def add_payload(self, payload_kg: float, body: str = "base") -> None:
        """Add ``payload_kg`` [kg] to ``body`` at its centre of mass (inertia scaled with the
        mass), as training's randomization does, with the rolling resistance of the new mass
        and the derived quantities recomputed."""
        model = self.model
        trunk = model.body(body).id
        mass = model.body_mass[trunk]
        model.body_inertia[trunk] *= (mass + payload_kg) / mass
        model.body_mass[trunk] = mass + payload_kg
        mujoco.mj_setConst(model, mujoco.MjData(model))  # derived quantities of the masses
        self._set_mass_dependents()

    def initial_qpos(self, rng: np.random.Generator) -> np.ndarray:
        """``qpos (nq,)`` at the scenario's start: standing, heading the start yaw and leg
        joints off the default pose, each by a uniform draw of ``rng`` in
        ``+-START_OFFSET_RAD``, wheels ``START_CLEARANCE`` above the start height."""
        qpos = standing_qpos(self.model)
        base_xy(qpos)[:] = self.scenario.start_xy
        yaw = self.scenario.start_yaw + rng.uniform(-START_OFFSET_RAD, START_OFFSET_RAD)
        qpos[BASE_QUAT] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        noise = rng.uniform(-START_OFFSET_RAD, START_OFFSET_RAD, len(LEG_IDS))
        joint_pos(qpos)[LEG_IDS] = DEFAULT_JOINT_POS[LEG_IDS] + noise
        base_pos(qpos)[2] += self.scenario.start_height + START_CLEARANCE
        return qpos

    def rest_on_ground(self, qpos: np.ndarray, clearance: float) -> np.ndarray:
        """``qpos`` with the base moved vertically so that the lowest wheel is ``clearance``
        [m] above the terrain height under the base (the joint positions as given)."""
        model = self.model
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        wheels = WHEEL_BODY_NAMES  # the wheel geoms are named after their bodies
        lowest = min(data.geom(name).xpos[2] - model.geom(name).size[0] for name in wheels)
        ground = self.scenario.terrain.height_at(*base_xy(data.qpos))
        out = np.array(qpos, dtype=float)
        base_pos(out)[2] += ground - lowest + clearance
        return out
