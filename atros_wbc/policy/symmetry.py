"""Left-right mirror symmetry of the Go2W's observations and actions (PPO data augmentation).

The robot is symmetric about its body x-z plane. Mirroring a state through it maps ``y -> -y``:
polar vectors (velocities, gravity, offsets) become ``(x, -y, z)``, axial ones (angular
velocity) ``(-x, y, -z)``; the right and left legs trade places (FR <-> FL, RR <-> RL); the hip
joints turn about the body x axis, so their angles, speeds and actions change sign, while the
thigh, calf and wheel joints turn about y and keep theirs; the height scan flips across its y
rows. A left turn mirrored is a right turn: with :func:`augment` every PPO mini-batch holds both
(rsl-rl-lib's ``Symmetry`` extension, Mittal et al., ICRA 2024), so a policy cannot learn to
turn one way only.

``push_velocity`` (critic only) is in the world frame, which has no mirror without the
robot's heading: it is mirrored as if the robot faced +x (the critic sees it for 1 s after a
push).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from atros_wbc.robot.constants import LEGS, NUM_JOINTS
from atros_wbc.sim.config import ObservationConfig
from atros_wbc.sim.observations import POLICY_DIM, POLICY_SLICES, critic_terms, term_slices
from atros_wbc.sim.sensors import COLLISION_BODIES

MIRROR_LEGS: tuple[int, ...] = tuple(
    LEGS.index(leg[0] + {"R": "L", "L": "R"}[leg[1]]) for leg in LEGS
)
"""Leg order of the mirrored robot: FR <-> FL, RR <-> RL (indices into ``LEGS``)."""
_PER_LEG = NUM_JOINTS // len(LEGS)
MIRROR_JOINTS: np.ndarray = np.array(
    [MIRROR_LEGS[j // _PER_LEG] * _PER_LEG + j % _PER_LEG for j in range(NUM_JOINTS)]
)
"""Joint order of the mirrored robot (model order)."""
MIRROR_JOINT_SIGN: np.ndarray = np.array(
    [-1.0 if j % _PER_LEG == 0 else 1.0 for j in range(NUM_JOINTS)]
)
"""Sign of each joint's angle, speed and action under the mirror: hips (x axis) flip."""
POLAR = np.array([1.0, -1.0, 1.0])
AXIAL = np.array([-1.0, 1.0, -1.0])
COMMAND = np.array([1.0, -1.0, -1.0])  # vx, vy, yaw rate


def _body_mirror() -> np.ndarray:
    index = {name: i for i, name in enumerate(COLLISION_BODIES)}
    order = []
    for name in COLLISION_BODIES:
        leg, _, part = name.partition("_")
        if leg in LEGS:
            name = f"{LEGS[MIRROR_LEGS[LEGS.index(leg)]]}_{part}"
        order.append(index[name])
    return np.array(order)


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
        self.frame = mirror_map(POLICY_SLICES, config)
        critic = {**POLICY_SLICES, **term_slices(critic_terms(config), start=POLICY_DIM)}
        self.critic = mirror_map(critic, config)

    @staticmethod
    def _apply(x: torch.Tensor, rule: tuple[np.ndarray, np.ndarray]) -> torch.Tensor:
        index, sign = rule
        return x[..., torch.from_numpy(index)] * torch.from_numpy(sign).to(x.dtype)

    def actions(self, actions: torch.Tensor) -> torch.Tensor:
        return actions[..., torch.from_numpy(MIRROR_JOINTS)] * torch.from_numpy(
            MIRROR_JOINT_SIGN
        ).to(actions.dtype)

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
                "velocity_target": obs["velocity_target"] * torch.tensor(POLAR).to(history.dtype),
            },
            batch_size=obs.batch_size,
        )


_MIRRORS: dict[int, Mirror] = {}


def augment(env, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl-rl ``data_augmentation_func``: the batch followed by its mirror (twice the rows)."""
    mirror = _MIRRORS.setdefault(id(env.cfg.observations), Mirror(env.cfg.observations))
    if obs is not None:
        obs = torch.cat([obs, mirror.observations(obs)], dim=0)
    if actions is not None:
        actions = torch.cat([actions, mirror.actions(actions)], dim=0)
    return obs, actions
