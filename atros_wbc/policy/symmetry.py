"""Left-right mirror symmetry of the Go2W's observations and actions (PPO data augmentation).

The robot is symmetric about its body x-z plane. Mirroring a state through it maps ``y -> -y``:
polar vectors (velocities, gravity, offsets) become ``(x, -y, z)``, axial ones (angular
velocity) ``(-x, y, -z)``; the right and left legs trade places (FR <-> FL, RR <-> RL); the hip
joints turn about the body x axis, so their angles, speeds and actions change sign, while the
thigh, calf and wheel joints turn about y and keep theirs; the height scan flips across its y
rows. A left turn mirrored is a right turn: with :func:`augment` every PPO mini-batch holds both
(rsl-rl-lib's ``Symmetry`` extension, Mittal et al., ICRA 2024), so a policy cannot learn to
turn one way only.

The critic's ``push_velocity`` (the velocity change of the last push, seen for 1 s after it) is
in the body frame, so it mirrors as a polar vector like the rest.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from atros_wbc.robot.constants import ACTUATOR_NAMES, HIP_IDS, LEGS, NUM_JOINTS
from atros_wbc.sim.config import ObservationConfig
from atros_wbc.sim.observations import POLICY_DIM, POLICY_SLICES, critic_terms, term_slices
from atros_wbc.sim.sensors import COLLISION_BODIES


def _mirror_name(name: str) -> str:
    """``FR_hip`` -> ``FL_hip`` (a leg-prefixed name on the other side; others unchanged)."""
    leg, sep, rest = name.partition("_")
    if leg not in LEGS:
        return name
    return leg[0] + {"R": "L", "L": "R"}[leg[1]] + sep + rest


MIRROR_LEGS: tuple[int, ...] = tuple(LEGS.index(_mirror_name(leg)) for leg in LEGS)
"""Leg order of the mirrored robot: FR <-> FL, RR <-> RL (indices into ``LEGS``)."""
MIRROR_JOINTS: np.ndarray = np.array(
    [ACTUATOR_NAMES.index(_mirror_name(n)) for n in ACTUATOR_NAMES]
)
"""Joint order of the mirrored robot (model order)."""
MIRROR_JOINT_SIGN: np.ndarray = np.where(np.isin(np.arange(NUM_JOINTS), HIP_IDS), -1.0, 1.0)
"""Sign of each joint's angle, speed and action under the mirror: hips (x axis) flip."""
POLAR = np.array([1.0, -1.0, 1.0])
AXIAL = np.array([-1.0, 1.0, -1.0])
COMMAND = np.array([1.0, -1.0, -1.0])  # vx, vy, yaw rate


def _body_mirror() -> np.ndarray:
    return np.array([COLLISION_BODIES.index(_mirror_name(n)) for n in COLLISION_BODIES])


def mirror_map(terms: dict[str, slice], config: ObservationConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(index, sign)`` with ``mirrored[..., k] = sign[k] * x[..., index[k]]`` for a vector laid
    out as ``terms`` (name -> columns; the policy and critic terms of
    :mod:`atros_wbc.sim.observations`)."""
    width = max(s.stop for s in terms.values())
    index, sign = np.arange(width), np.ones(width)
    ny = len(config.height_scan_y)
    rules = {
        "command": (np.arange(3), COMMAND),
        "base_ang_vel": (np.arange(3), AXIAL),
        "projected_gravity": (np.arange(3), POLAR),
        "joint_pos": (MIRROR_JOINTS, MIRROR_JOINT_SIGN),
        "joint_vel": (MIRROR_JOINTS, MIRROR_JOINT_SIGN),
        "last_action": (MIRROR_JOINTS, MIRROR_JOINT_SIGN),
        "base_lin_vel": (np.arange(3), POLAR),
        "wheel_contact": (np.array(MIRROR_LEGS), np.ones(len(LEGS))),
        "wheel_contact_force": (np.array(MIRROR_LEGS), np.ones(len(LEGS))),
        "body_collision": (_body_mirror(), np.ones(len(COLLISION_BODIES))),
        "com_offset": (np.arange(3), POLAR),
        "motor_strength": (MIRROR_JOINTS, np.ones(NUM_JOINTS)),
        "push_velocity": (np.arange(3), POLAR),
        # x-major grid (x, y): the mirror reverses each x row's y samples
        "height_scan": (
            np.arange(len(config.height_scan_x) * ny).reshape(-1, ny)[:, ::-1].ravel(),
            None,
        ),
    }
    for name, cols in terms.items():
        if name not in rules:  # scalars and frame-free terms: friction, payload, gains, delay
            continue
        order, signs = rules[name]
        index[cols] = cols.start + order
        if signs is not None:
            sign[cols] = signs
    return index, sign


class Mirror:
    """The mirror of every observation group of the environment and of the actions."""

    def __init__(self, config: ObservationConfig) -> None:
        critic = {**POLICY_SLICES, **term_slices(critic_terms(config), start=POLICY_DIM)}
        self.frame = self._tensors(mirror_map(POLICY_SLICES, config))
        self.critic = self._tensors(mirror_map(critic, config))
        self.joints = self._tensors((MIRROR_JOINTS, MIRROR_JOINT_SIGN))
        self.velocity = self._tensors((np.arange(3), POLAR))

    @staticmethod
    def _tensors(rule: tuple[np.ndarray, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        index, sign = rule
        return torch.from_numpy(index), torch.from_numpy(sign).float()

    @staticmethod
    def _apply(x: torch.Tensor, rule: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        index, sign = rule
        return x[..., index.to(x.device)] * sign.to(x)  # x's device and dtype (GPU training)

    def actions(self, actions: torch.Tensor) -> torch.Tensor:
        return self._apply(actions, self.joints)

    def observations(self, obs: TensorDict) -> TensorDict:
        """Mirrored copy of ``obs`` (groups ``policy``, ``history``, ``critic``,
        ``velocity_target``; the history frame by frame)."""
        history = obs["history"]
        frames = history.reshape(*history.shape[:-1], -1, POLICY_DIM)
        return TensorDict(
            {
                "policy": self._apply(obs["policy"], self.frame),
                "history": self._apply(frames, self.frame).reshape(history.shape),
                "critic": self._apply(obs["critic"], self.critic),
                "velocity_target": self._apply(obs["velocity_target"], self.velocity),
            },
            batch_size=obs.batch_size,
        )


_MIRRORS: dict[ObservationConfig, Mirror] = {}


def augment(env, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl-rl ``data_augmentation_func``: the batch followed by its mirror (twice the rows)."""
    config = env.cfg.observations
    if config not in _MIRRORS:  # built once per observation layout, not per mini-batch
        _MIRRORS[config] = Mirror(config)
    mirror = _MIRRORS[config]
    if obs is not None:
        obs = torch.cat([obs, mirror.observations(obs)], dim=0)
    if actions is not None:
        actions = torch.cat([actions, mirror.actions(actions)], dim=0)
    return obs, actions
