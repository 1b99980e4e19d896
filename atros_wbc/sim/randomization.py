"""Domain randomization: per-environment physical parameters sampled at every reset and written
into that environment's MuJoCo model (masses, centre of mass, payload, ground friction, softness
and restitution, rolling resistance, motor strength, PD gains; optionally joint friction loss,
damping and rotor armature per joint and the tyre radius per wheel) or kept for the step
(delay)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from atros_wbc.robot.actuation import configure_actuators
from atros_wbc.robot.constants import (
    BASE_BODY_NAME,
    FLOATING_BASE_NV,
    LEG_IDS,
    NUM_JOINTS,
    POLICY_KD,
    POLICY_KP,
    WHEEL_BODY_NAMES,
    WHEEL_IDS,
)
from atros_wbc.sim.config import RandomizationConfig
from atros_wbc.sim.terrain_types import CONTACT_PROFILES


@dataclass
class Domain:
    """Sampled parameters, one row per environment (what the critic is told)."""

    friction: np.ndarray  # (N,) ground sliding friction
    payload: np.ndarray  # (N,) kg on the trunk
    com_offset: np.ndarray  # (N, 3) m, trunk COM shift
    motor_strength: np.ndarray  # (N, 16) torque scale
    gain_scale: np.ndarray  # (N, 2) kp and kd scale
    delay: np.ndarray  # (N,) actuation delay in physics steps

    @classmethod
    def nominal(cls, n: int) -> Domain:
        return cls(
            friction=np.ones(n),
            payload=np.zeros(n),
            com_offset=np.zeros((n, 3)),
            motor_strength=np.ones((n, NUM_JOINTS)),
            gain_scale=np.ones((n, 2)),
            delay=np.zeros(n, dtype=np.int64),
        )

    def rows(self, index: slice) -> Domain:
        """The parameters of a subset of environments (copies)."""
        return Domain(**{k: v[index].copy() for k, v in vars(self).items()})


@dataclass(frozen=True)
class NominalModel:
    """The unrandomized values that randomization scales, and where they live in the model."""

    mass: np.ndarray
    inertia: np.ndarray
    ipos: np.ndarray
    base_body: int
    ground_geoms: np.ndarray  # ids of the ground geoms (height field or plane, box pool)
    robot_bodies: np.ndarray  # (nbody,) bool: the robot's bodies (not the terrain's static body)
    dof_frictionloss: np.ndarray  # (nv,) N m
    dof_damping: np.ndarray  # (nv,) N m s/rad
    dof_armature: np.ndarray  # (nv,) kg m^2
    wheel_geoms: np.ndarray  # (4,) ids of the tyre geoms (cylinders, axis along the geom's z)
    wheel_size: np.ndarray  # (4, 3) their geom_size: radius, half width [m]

    @classmethod
    def from_model(cls, model: mujoco.MjModel, ground_geoms: np.ndarray) -> NominalModel:
        base = model.body(BASE_BODY_NAME).id
        wheel_geoms = np.array([model.geom(name).id for name in WHEEL_BODY_NAMES], dtype=np.intp)
        return cls(
            dof_frictionloss=model.dof_frictionloss.copy(),
            dof_damping=model.dof_damping.copy(),
            dof_armature=model.dof_armature.copy(),
            wheel_geoms=wheel_geoms,
            wheel_size=model.geom_size[wheel_geoms].copy(),
            mass=model.body_mass.copy(),
            inertia=model.body_inertia.copy(),
            ipos=model.body_ipos.copy(),
            base_body=base,
            ground_geoms=np.atleast_1d(np.asarray(ground_geoms, dtype=np.intp)),
            robot_bodies=model.body_rootid == model.body_rootid[base],
        )


def damping_ratio(restitution: float) -> float:
    """Contact damping ratio whose damped-spring bounce has coefficient ``restitution``
    (e = exp(-zeta pi / sqrt(1 - zeta^2))); 0 gives critical damping (1)."""
    if restitution <= 0.0:
        return 1.0
    log_e = np.log(restitution)
    return float(-log_e / np.sqrt(np.pi**2 + log_e**2))


def _drive_train(
    model: mujoco.MjModel,
    nominal: NominalModel,
    cfg: RandomizationConfig,
    rng: np.random.Generator,
    rolling_loss: float,
) -> None:
    """Write the joints' friction loss, damping and armature and the tyres' radii into
    ``model``: drawn from the ranges of ``cfg`` that are set (per joint, per wheel; in this
    order), the nominal model's values for the others and when ``cfg.enabled`` is false.
    ``rolling_loss``: the wheel joints' friction loss that stands for the tyres' rolling
    resistance [N m]; a drawn wheel friction is added to it."""
    on = cfg.enabled
    legs, wheels = FLOATING_BASE_NV + LEG_IDS, FLOATING_BASE_NV + WHEEL_IDS

    def draw(span: tuple[float, float] | None, size: int, nominal_value: np.ndarray) -> np.ndarray:
        return rng.uniform(*span, size) if on and span is not None else nominal_value

    model.dof_frictionloss[legs] = draw(
        cfg.leg_friction_nm, legs.size, nominal.dof_frictionloss[legs]
    )
    model.dof_frictionloss[wheels] = rolling_loss + draw(cfg.wheel_friction_nm, wheels.size, 0.0)
    model.dof_damping[legs] = draw(cfg.leg_damping, legs.size, nominal.dof_damping[legs])
    model.dof_damping[wheels] = draw(cfg.wheel_damping, wheels.size, nominal.dof_damping[wheels])
    joints = FLOATING_BASE_NV + np.arange(NUM_JOINTS)
    model.dof_armature[joints] = nominal.dof_armature[joints] * draw(
        cfg.armature_scale, NUM_JOINTS, np.ones(NUM_JOINTS)
    )
    radius = nominal.wheel_size[:, 0] + draw(cfg.wheel_radius_m, wheels.size, 0.0)
    half_width = nominal.wheel_size[:, 1]
    geoms = nominal.wheel_geoms
    model.geom_size[geoms, 0] = radius
    # the broad phase's bounds of a cylinder (axis along its z): MuJoCo derives them at compile
    # time only
    model.geom_rbound[geoms] = np.hypot(radius, half_width)
    model.geom_aabb[geoms, 3:] = np.stack([radius, radius, half_width], axis=1)


def randomize(
    models: list[mujoco.MjModel],
    env_ids: np.ndarray,
    terrain_types: list[str],
    domain: Domain,
    nominal: NominalModel,
    cfg: RandomizationConfig,
    rng: np.random.Generator,
    kp: np.ndarray = POLICY_KP,
    kd: np.ndarray = POLICY_KD,
) -> None:
    """Sample parameters for ``env_ids`` (their ``models``, standing on ``terrain_types``),
    write them into the models and record them in ``domain``. With ``cfg.enabled`` false the
    nominal values are written (the terrain's nominal contact profile still applies). ``kp``,
    ``kd``: the nominal motor-law gains that the gain and strength scales multiply."""
    on = cfg.enabled
    nb = len(nominal.mass)
    scratch = mujoco.MjData(models[0]) if models else None
    for model, env, terrain in zip(models, env_ids, terrain_types, strict=True):
        profile = CONTACT_PROFILES[terrain]
        scale = rng.uniform(*cfg.link_mass_scale, nb) if on else np.ones(nb)
        scale[~nominal.robot_bodies] = 1.0  # the world and the terrain body
        payload = rng.uniform(*cfg.payload_kg) if on else 0.0
        base = nominal.base_body
        scale[base] += payload / nominal.mass[base]
        model.body_mass[:] = nominal.mass * scale
        model.body_inertia[:] = nominal.inertia * scale[:, None]
        com = rng.uniform(*cfg.com_offset_m, 3) if on else np.zeros(3)
        model.body_ipos[base] = nominal.ipos[base] + com
        friction_range = cfg.friction or profile.friction
        friction = rng.uniform(*friction_range) if on else float(np.mean(friction_range))
        model.geom_friction[nominal.ground_geoms, 0] = friction
        restitution = rng.uniform(*cfg.restitution) if on else 0.0
        model.geom_solref[nominal.ground_geoms] = (profile.solref[0], damping_ratio(restitution))
        robot_mass = model.body_mass[nominal.robot_bodies].sum()  # not the terrain's body
        strength = rng.uniform(*cfg.motor_strength, NUM_JOINTS) if on else np.ones(NUM_JOINTS)
        gains = rng.uniform(*np.transpose([cfg.kp_scale, cfg.kd_scale])) if on else np.ones(2)
        configure_actuators(model, "pd", kp=kp * gains[0] * strength, kd=kd * gains[1] * strength)
        _drive_train(model, nominal, cfg, rng, profile.wheel_friction_loss(robot_mass))
        mujoco.mj_setConst(model, scratch)  # derived quantities of the new masses
        domain.friction[env], domain.payload[env], domain.com_offset[env] = friction, payload, com
        domain.motor_strength[env], domain.gain_scale[env] = strength, gains
    lo, hi = cfg.delay_steps if on else (0, 0)
    domain.delay[env_ids] = rng.integers(lo, hi + 1, len(env_ids))
