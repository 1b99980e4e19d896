"""The left-right mirror of observations and actions agrees with the mirrored physics."""

from __future__ import annotations

import numpy as np
import torch

from atros_wbc.policy.symmetry import COMMAND, MIRROR_JOINT_SIGN, MIRROR_JOINTS, Mirror, augment
from atros_wbc.sim import make_env
from atros_wbc.sim.observations import POLICY_DIM, critic_terms, height_scan_points, term_slices

QUIET = {"randomization": {"enabled": False}, "observations": {"noise": False}}


def _mirror_state(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mirror image through the world x-z plane of one MuJoCo state (free base first)."""
    q, v = qpos.copy(), qvel.copy()
    q[1] *= -1.0  # base y
    q[3:7] *= np.array([1.0, -1.0, 1.0, -1.0])  # quaternion (w, x, y, z) of M R M
    q[7:] = MIRROR_JOINT_SIGN * qpos[7:][MIRROR_JOINTS]
    v[1] *= -1.0  # linear velocity (world)
    v[3:6] *= np.array([-1.0, 1.0, -1.0])  # angular velocity (axial)
    v[6:] = MIRROR_JOINT_SIGN * qvel[6:][MIRROR_JOINTS]
    return q, v


def test_mirrored_robot_sees_the_mirrored_observations():
    """Env 1 starts as the mirror image of env 0 (turning, rolling, legs moving) and gets the
    mirrored command and actions: after 0.4 s its every observation group is the mirror of
    env 0's."""
    env = make_env(2, terrain="flat", seed=0, **QUIET)
    mirror = Mirror(env.cfg.observations)
    rng = np.random.default_rng(0)
    qpos, qvel = env.sim.qpos[0].copy(), env.sim.qvel[0].copy()
    qpos[1], qvel[:6] = 0.3, [0.5, 0.2, 0.0, 0.1, -0.2, 0.6]
    qvel[6:] = rng.uniform(-1.0, 1.0, 16)
    mirrored = _mirror_state(qpos, qvel)
    env.sim.set_state(
        np.array([0, 1]), np.stack([qpos, mirrored[0]]), np.stack([qvel, mirrored[1]])
    )
    command = np.array([0.8, 0.2, 0.5])
    for _ in range(20):
        env.commands[:] = [command, command * COMMAND]
        a0 = torch.from_numpy(rng.uniform(-0.5, 0.5, (1, 16)).astype(np.float32))
        obs, *_ = env.step(torch.cat([a0, mirror.actions(a0)]))
    env.close()
    expected = mirror.observations(obs[:1])
    for group in ("policy", "history", "critic", "velocity_target"):
        torch.testing.assert_close(obs[group][1:], expected[group], atol=2e-3, rtol=0.0)
    assert obs["policy"][0, 2] != 0.0  # a real yaw command, mirrored


def test_mirror_twice_is_the_identity_and_augment_doubles_the_batch():
    env = make_env(4, terrain="flat", seed=1, **QUIET)
    obs = env.get_observations()
    env.close()
    mirror = Mirror(env.cfg.observations)
    twice = mirror.observations(mirror.observations(obs))
    for group in obs.keys():
        torch.testing.assert_close(twice[group], obs[group], atol=0.0, rtol=0.0)
    actions = torch.randn(4, 16)
    torch.testing.assert_close(mirror.actions(mirror.actions(actions)), actions)
    big_obs, big_actions = augment(env, obs, actions)
    assert big_obs.batch_size[0] == 8 and big_actions.shape == (8, 16)
    torch.testing.assert_close(big_actions[4:], mirror.actions(actions))


def test_height_scan_mirror_reflects_the_scan_points_across_the_body_x_axis():
    env = make_env(1, terrain="flat", seed=1, **QUIET)
    obs = env.get_observations().clone()
    env.close()
    config = env.cfg.observations
    scan = term_slices(critic_terms(config), start=POLICY_DIM)["height_scan"]
    y = torch.from_numpy(height_scan_points(config)[:, 1]).float()
    obs["critic"][0, scan] = y  # a ground that rises to the left: height = y of each point
    mirrored = Mirror(config).observations(obs)
    torch.testing.assert_close(mirrored["critic"][0, scan], -y)  # ... rises to the right
