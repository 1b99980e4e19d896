"""The robot quantities observations, rewards and terminations read, derived once per step from
MuJoCo states and sensor rows (batched: every array has a leading environment axis ``N``).
NumPy arrays on the native backend, torch tensors on the simulator's device on the Warp backend
(:mod:`atros_wbc.arrays`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atros_wbc.arrays import constant, namespace
from atros_wbc.energy.motors import DEFAULT_MOTORS
from atros_wbc.robot.state import quat_rotate_inverse
from atros_wbc.robot.views import (
    base_ang_vel,
    base_lin_vel,
    base_pos,
    base_quat,
    joint_pos,
    joint_vel,
)
from atros_wbc.sim.ground import Ground
from atros_wbc.sim.rewards import wheel_clearance
from atros_wbc.sim.sensors import SensorLayout

DOWN = np.array([0.0, 0.0, -1.0])

RISER_REACH = 0.15
"""Radius [m] of the ring around each wheel centre searched for a riser (``wheel_riser``):
more than a tyre radius, so a riser the tyre touches lies inside it."""
_RING = RISER_REACH * np.stack(
    [np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1
)  # (8, 2) world-frame offsets [m]


@dataclass
class SimState:
    """Robot state of ``N`` environments. ``_b``: base frame; otherwise world frame. SI units."""

    base_pos: np.ndarray  # (N, 3) m
    base_quat: np.ndarray  # (N, 4) w, x, y, z
    base_lin_vel_b: np.ndarray  # (N, 3) m/s
    base_ang_vel_b: np.ndarray  # (N, 3) rad/s
    gravity_b: np.ndarray  # (N, 3) unit gravity direction
    q: np.ndarray  # (N, 16) rad, model order
    dq: np.ndarray  # (N, 16) rad/s
    tau: np.ndarray  # (N, 16) N m at the last physics step
    mech_power: np.ndarray  # (N, 16) W, mean |tau * dq| over the policy step's physics steps
    elec_power: np.ndarray  # (N, 16) W, mean bus power over them (energy.motors.DEFAULT_MOTORS)
    wheel_pos: np.ndarray  # (N, 4, 3) m, wheel centres
    wheel_vel: np.ndarray  # (N, 4, 3) m/s
    wheel_axle: np.ndarray  # (N, 4, 3) unit axle directions
    wheel_contact: np.ndarray  # (N, 4) bool
    wheel_force: np.ndarray  # (N, 4) N, contact force magnitude
    wheel_force_w: np.ndarray  # (N, 4, 3) N, net contact force on each wheel, world frame
    collisions: np.ndarray  # (N, C) bool, COLLISION_BODIES touching the ground (0 = trunk)
    base_height: np.ndarray  # (N,) m above the ground under the base
    wheel_clearance: np.ndarray  # (N, 4) m, tyre bottom above the ground
    wheel_riser: np.ndarray  # (N, 4) m, highest ground within RISER_REACH above that under it

    @classmethod
    def from_arrays(
        cls,
        qpos: np.ndarray,
        qvel: np.ndarray,
        sensors: np.ndarray,
        substep_sensors: np.ndarray,
        substep_qvel: np.ndarray,
        layout: SensorLayout,
        ground: Ground,
    ) -> SimState:
        """From ``qpos (N, nq)``, ``qvel (N, nv)``, ``sensors (N, S)`` after the last physics
        step and the per-physics-step ``substep_sensors (N, D, S)``, ``substep_qvel (N, D, nv)``."""
        xp = namespace(qpos)
        pos, quat = base_pos(qpos), base_quat(qpos)
        wheel_pos = sensors[:, layout.wheel_pos].reshape(-1, 4, 3)
        contact = sensors[:, layout.wheel_contact].reshape(-1, 4, 4)
        torque = substep_sensors[:, :, layout.torque]
        substep_dq = joint_vel(substep_qvel)
        ground_base = ground.height_at(pos[:, 0], pos[:, 1])
        ground_wheels = ground.height_at(wheel_pos[..., 0], wheel_pos[..., 1])
        ring = wheel_pos[..., None, :2] + constant(_RING, qpos)  # (N, 4, 8, 2)
        ground_ring = xp.max(ground.height_at(ring[..., 0], ring[..., 1]), axis=2)
        return cls(
            base_pos=pos,
            base_quat=quat,
            base_lin_vel_b=quat_rotate_inverse(quat, base_lin_vel(qvel)),
            base_ang_vel_b=base_ang_vel(qvel),
            gravity_b=quat_rotate_inverse(quat, DOWN),
            q=joint_pos(qpos),
            dq=joint_vel(qvel),
            tau=sensors[:, layout.torque],
            mech_power=xp.mean(xp.abs(torque * substep_dq), axis=1),
            elec_power=xp.mean(DEFAULT_MOTORS.joint_bus_power(torque, substep_dq), axis=1),
            wheel_pos=wheel_pos,
            wheel_vel=sensors[:, layout.wheel_vel].reshape(-1, 4, 3),
            wheel_axle=sensors[:, layout.wheel_axle].reshape(-1, 4, 3),
            wheel_contact=layout.wheels_touching(sensors),
            wheel_force=xp.linalg.vector_norm(contact[:, :, 1:], axis=2),
            wheel_force_w=contact[:, :, 1:],
            collisions=sensors[:, layout.collision] > 0,
            base_height=pos[:, 2] - ground_base,
            wheel_clearance=wheel_clearance(wheel_pos[..., 2], ground_wheels),
            wheel_riser=xp.maximum(ground_ring - ground_wheels, 0.0),
        )
