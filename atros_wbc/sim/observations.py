"""Observation layout (as data) and the functions that fill it.

``policy`` (57): the paper's proprioceptive vector, in this order (scales from ObservationConfig):

===================  ===  =====================================================  ==============
term                 dim  content                                                scale
===================  ===  =====================================================  ==============
command                3  vx, vy [m/s], yaw rate [rad/s], body frame             (2, 2, 0.25)
base_ang_vel           3  base angular velocity [rad/s], body frame (gyro)       0.25
projected_gravity      3  unit gravity direction in the body frame               1
joint_pos             16  q - q_default [rad], model order, wheel entries = 0    1
joint_vel             16  dq [rad/s], model order (wheels included)              0.05
last_action           16  previous policy action                                 1
===================  ===  =====================================================  ==============

``history`` (H x 57): the last H ``policy`` frames, **oldest first**, the current frame last
(``history[:, -57:] == policy``). After a reset every slot holds the first frame.

``critic``: the clean (noise-free) policy frame followed by the privileged terms of
:data:`CRITIC_TERMS`. ``velocity_target`` (3): the true base linear velocity [m/s], body frame,
unscaled: the estimator's regression target.
"""

from __future__ import annotations

import numpy as np

from atros_wbc.arrays import Array, constant, like, namespace
from atros_wbc.robot.constants import DEFAULT_JOINT_POS, NUM_JOINTS, WHEEL_MASK
from atros_wbc.robot.state import quat_rotate_inverse, yaw_of
from atros_wbc.sim.config import ObservationConfig
from atros_wbc.sim.ground import Ground
from atros_wbc.sim.randomization import Domain
from atros_wbc.sim.sensors import COLLISION_BODIES
from atros_wbc.sim.sim_state import SimState

POLICY_TERMS: tuple[tuple[str, int], ...] = (
    ("command", 3),
    ("base_ang_vel", 3),
    ("projected_gravity", 3),
    ("joint_pos", NUM_JOINTS),
    ("joint_vel", NUM_JOINTS),
    ("last_action", NUM_JOINTS),
)
POLICY_DIM = sum(d for _, d in POLICY_TERMS)  # 57


def critic_terms(config: ObservationConfig) -> tuple[tuple[str, int], ...]:
    """Privileged terms appended to the clean policy frame in the ``critic`` group."""
    return (
        ("base_lin_vel", 3),  # body frame, x lin_vel_scale
        ("wheel_contact", 4),  # 0/1
        ("wheel_contact_force", 4),  # |F| x contact_force_scale
        ("body_collision", len(COLLISION_BODIES)),  # 0/1
        ("friction", 1),  # ground sliding friction coefficient
        ("payload", 1),  # kg added to the trunk
        ("com_offset", 3),  # m, trunk frame
        ("motor_strength", NUM_JOINTS),  # torque scale per joint
        ("gain_scale", 2),  # kp scale, kd scale
        ("delay", 1),  # actuation delay [s] x 50
        ("push_velocity", 3),  # m/s, body frame, last push while active
        ("height_scan", len(config.height_scan_x) * len(config.height_scan_y)),
    )


def term_slices(terms: tuple[tuple[str, int], ...], start: int = 0) -> dict[str, slice]:
    """Column slices of each named term, in order."""
    slices, i = {}, start
    for name, dim in terms:
        slices[name] = slice(i, i + dim)
        i += dim
    return slices


POLICY_SLICES = term_slices(POLICY_TERMS)


def policy_frame(
    out: np.ndarray,
    command: np.ndarray,
    ang_vel_b: np.ndarray,
    gravity_b: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    last_action: np.ndarray,
    config: ObservationConfig,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Fill ``out (N, 57)`` with the policy observation; uniform noise when ``rng`` is given
    (drawn on the host, so that both backends draw the same numbers from one generator, and
    copied to the device for tensors)."""
    n = len(out)

    def noisy(x: Array, amplitude: float) -> Array:
        if rng is None or amplitude == 0.0:
            return x
        return x + like(rng.uniform(-amplitude, amplitude, size=tuple(x.shape)), x)

    s = POLICY_SLICES
    out[:, s["command"]] = command * like(np.asarray(config.command_scale), command)
    out[:, s["base_ang_vel"]] = noisy(ang_vel_b, config.ang_vel_noise) * config.ang_vel_scale
    out[:, s["projected_gravity"]] = noisy(gravity_b, config.gravity_noise)
    joint_pos = q - constant(DEFAULT_JOINT_POS, q)
    joint_pos = noisy(joint_pos, config.joint_pos_noise) * config.joint_pos_scale
    joint_pos[:, constant(WHEEL_MASK, q)] = 0.0  # a continuous wheel's angle: no information
    out[:, s["joint_pos"]] = joint_pos
    out[:, s["joint_vel"]] = noisy(dq, config.joint_vel_noise) * config.joint_vel_scale
    out[:, s["last_action"]] = last_action
    assert out.shape == (n, POLICY_DIM)
    return out


def height_scan_points(config: ObservationConfig) -> np.ndarray:
    """Scan grid ``(P, 2)`` in the yaw-aligned base frame [m], x-major."""
    gx, gy = np.meshgrid(config.height_scan_x, config.height_scan_y, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def height_scan(
    state: SimState, ground: Ground, points: np.ndarray, nominal_height: float
) -> np.ndarray:
    """``(N, P)`` ground below the base at the scan ``points (P, 2)`` (yaw-aligned base frame):
    base height above the ground there minus ``nominal_height``, clipped to +-1 m."""
    xp = namespace(state.base_pos)
    yaw = yaw_of(state.base_quat)
    c, s = xp.cos(yaw)[:, None], xp.sin(yaw)[:, None]
    points = constant(points, state.base_pos)
    px, py = points[:, 0], points[:, 1]
    wx = state.base_pos[:, :1] + c * px - s * py
    wy = state.base_pos[:, 1:2] + s * px + c * py
    rel = state.base_pos[:, 2:3] - ground.height_at(wx, wy)
    return xp.clip(rel - nominal_height, -1.0, 1.0)


def critic_observation(
    clean_frame: np.ndarray,
    state: SimState,
    domain: Domain,
    push_velocity: np.ndarray,
    scan: np.ndarray,
    config: ObservationConfig,
    slices: dict[str, slice],
    physics_dt: float,
) -> np.ndarray:
    """``(N, 57 + privileged)``: the noise-free policy frame, then :func:`critic_terms`
    (``push_velocity``: the world-frame velocity change [m/s] of the last push, rotated into
    the body frame here). NumPy arrays, or tensors on one device (``domain``'s included)."""
    xp, shape = namespace(clean_frame), (len(clean_frame), max(s.stop for s in slices.values()))
    if xp is np:
        out = np.empty(shape, dtype=np.float32)
    else:
        out = xp.empty(shape, dtype=xp.float32, device=clean_frame.device)
    out[:, :POLICY_DIM] = clean_frame
    out[:, slices["base_lin_vel"]] = state.base_lin_vel_b * config.lin_vel_scale
    out[:, slices["wheel_contact"]] = state.wheel_contact
    out[:, slices["wheel_contact_force"]] = state.wheel_force * config.contact_force_scale
    out[:, slices["body_collision"]] = state.collisions
    out[:, slices["friction"]] = domain.friction[:, None]
    out[:, slices["payload"]] = domain.payload[:, None]
    out[:, slices["com_offset"]] = domain.com_offset
    out[:, slices["motor_strength"]] = domain.motor_strength
    out[:, slices["gain_scale"]] = domain.gain_scale
    out[:, slices["delay"]] = domain.delay[:, None] * physics_dt * 50.0
    out[:, slices["push_velocity"]] = quat_rotate_inverse(state.base_quat, push_velocity)
    out[:, slices["height_scan"]] = scan
    return out
