"""The step path on torch tensors equals the step path on NumPy arrays (atros_wbc.arrays).

The Warp backend computes the environment's state, rewards, terminations and observations
with the same functions as the native backend, on tensors that stay on its device. Here the
native environment's own arrays are handed to those functions as float64 CPU tensors and the
results compared with the environment's NumPy ones: equal to float64 rounding (transcendental
functions of torch and NumPy may differ in the last bit), the terrain query exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("array_api_compat")  # the warp extra; CI installs it

from atros_wbc.robot.state import yaw_of
from atros_wbc.sim import make_env
from atros_wbc.sim.env import fell, reward_inputs, wheel_spread
from atros_wbc.sim.observations import (
    critic_observation,
    height_scan,
    policy_frame,
)
from atros_wbc.sim.randomization import Domain
from atros_wbc.sim.rewards import REWARD_TERMS, advance_liftoff, compute_rewards
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.sim.sim_state import SimState
from atros_wbc.sim.terrain_grid import generate_terrain
from atros_wbc.sim.terrain_tiles import grid_config

N = 12


def _t(a):
    return torch.from_numpy(np.array(a))


@pytest.fixture(scope="module")
def stepped_env():
    """A randomized stair-curriculum env after 12 random-action steps (wheels on risers,
    legs swinging)."""
    env = make_env(N, terrain="curriculum-stairs", seed=4, num_threads=1)
    rng = np.random.default_rng(1)
    for _ in range(12):
        env.step(torch.from_numpy(rng.normal(0.0, 0.6, (N, 16)).astype(np.float32)))
    yield env
    env.close()


def _tensor_state(env) -> SimState:
    sim = env.sim
    return SimState.from_arrays(
        _t(sim.qpos),
        _t(sim.qvel),
        _t(sim.sensors),
        _t(sim.substep_sensors),
        _t(sim.substep_qvel),
        env.sensors,
        env.ground,
    )


def test_sim_state_on_tensors_equals_the_numpy_state(stepped_env):
    env = stepped_env
    tensor = _tensor_state(env)
    for name, value in vars(env.state).items():
        got = getattr(tensor, name)
        assert torch.is_tensor(got), name
        np.testing.assert_allclose(got.numpy(), value, rtol=1e-12, atol=1e-12, err_msg=name)
    assert env.state.wheel_riser.max() > 0.02  # a riser is near some wheel
    assert np.array_equal(
        fell(tensor, env.cfg.termination).numpy(), fell(env.state, env.cfg.termination)
    )
    np.testing.assert_allclose(wheel_spread(tensor).numpy(), wheel_spread(env.state), atol=1e-12)
    # the strides' bookkeeping: the same update and the same strides on both
    rng = np.random.default_rng(3)
    liftoff = env.state.wheel_pos[..., :2] + rng.uniform(-0.1, 0.1, (N, 4, 2))
    landed = rng.random((N, 4)) < 0.5
    yaw = yaw_of(env.state.base_quat)
    host_liftoff, device_liftoff = liftoff.copy(), _t(liftoff)
    host = advance_liftoff(
        host_liftoff, env.state.wheel_pos[..., :2], env.state.wheel_contact, landed, yaw
    )
    device = advance_liftoff(
        device_liftoff, tensor.wheel_pos[..., :2], tensor.wheel_contact, _t(landed), _t(yaw)
    )
    np.testing.assert_allclose(device.numpy(), host, atol=1e-12)
    np.testing.assert_allclose(device_liftoff.numpy(), host_liftoff, atol=1e-12)
    assert np.abs(host).max() > 0.0 and env.state.wheel_contact.any()


def test_rewards_on_tensors_equal_the_numpy_rewards(stepped_env):
    env = stepped_env
    rng = np.random.default_rng(2)
    touchdown = rng.uniform(0.0, 0.4, (N, 4))
    stride = rng.uniform(-0.2, 0.2, (N, 4, 2))
    fallen = np.arange(N) % 5 == 0
    buffers = (env.commands, env.actions, env.last_actions, env.last_last_actions, env.dq_prev)
    on_steps = np.arange(N) % 3 == 0
    args = (touchdown, stride, fallen, env.dt, on_steps)
    weights = {name: env.cfg.rewards.weights.get(name) or 0.1 for name in REWARD_TERMS}
    # every term weighted, the posture terms scaled on the step tiles
    config = dataclasses.replace(env.cfg.rewards, weights=weights, step_posture_scale=0.1)
    host = compute_rewards(reward_inputs(env.state, *buffers, *args), config)
    tensors = [_t(b) for b in buffers]
    device = compute_rewards(
        reward_inputs(
            _tensor_state(env),
            *tensors,
            _t(touchdown),
            _t(stride),
            _t(fallen),
            env.dt,
            _t(on_steps),
        ),
        config,
    )
    assert len(host[1]) == len(REWARD_TERMS)  # every term compared
    np.testing.assert_allclose(device[0].numpy(), host[0], rtol=1e-10, atol=1e-12)
    for name, value in host[1].items():
        np.testing.assert_allclose(
            device[1][name].numpy(), value, rtol=1e-10, atol=1e-12, err_msg=name
        )


def test_observations_on_tensors_equal_the_numpy_observations(stepped_env):
    env = stepped_env
    cfg, st, tensor = env.cfg.observations, env.state, _tensor_state(env)
    host_frame, device_frame = np.zeros((N, 57)), torch.zeros(N, 57, dtype=torch.float64)
    args = (env.commands, st.base_ang_vel_b, st.gravity_b, st.q, st.dq, env.actions)
    tensor_args = (_t(env.commands), tensor.base_ang_vel_b, tensor.gravity_b, tensor.q, tensor.dq)
    policy_frame(host_frame, *args, cfg, np.random.default_rng(5))
    policy_frame(device_frame, *tensor_args, _t(env.actions), cfg, np.random.default_rng(5))
    np.testing.assert_allclose(device_frame.numpy(), host_frame, rtol=1e-12, atol=1e-12)
    target = env.cfg.rewards.base_height_target
    scan = height_scan(st, env.ground, env._scan_points, target)
    device_scan = height_scan(tensor, env.ground, env._scan_points, target)
    np.testing.assert_allclose(device_scan.numpy(), scan, atol=1e-12)
    assert np.ptp(scan) > 0.05  # the scan sees stairs
    domain = Domain(**{k: _t(v) for k, v in vars(env.domain).items()})
    push = np.random.default_rng(3).normal(0.0, 0.5, (N, 3))
    rest = (env._critic_slices, env.cfg.physics_dt)
    host = critic_observation(host_frame, st, env.domain, push, scan, cfg, *rest)
    device = critic_observation(device_frame, tensor, domain, _t(push), device_scan, cfg, *rest)
    assert device.dtype == torch.float32
    np.testing.assert_allclose(device.numpy(), host, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("kind", ["grid", "grid-sampled", "scenario", "grass"])
def test_the_device_terrain_query_equals_the_host_query(kind):
    """On random points, points on every cell edge of the box raster and points off the map:
    the device copy (height map and box-top raster, or the boxes themselves for a few) gives
    the host query's heights exactly."""
    if kind.startswith("grid"):
        terrain = generate_terrain(grid_config("curriculum-stairs"), seed=0).terrain
        terrain = terrain.sampled() if kind == "grid-sampled" else terrain
    else:
        terrain = make_scenario("stairs" if kind == "scenario" else "grass").terrain
    x0, x1, y0, y1 = terrain.extent
    rng = np.random.default_rng(0)
    x, y = rng.uniform(x0 - 1.0, x1 + 1.0, 50_000), rng.uniform(y0 - 1.0, y1 + 1.0, 50_000)
    x[:5000] = np.round(x[:5000] / 0.05) * 0.05  # on the raster's cell edges
    y[2500:7500] = np.round(y[2500:7500] / 0.05) * 0.05
    host = terrain.height_at(x, y)
    device = terrain.height_at(torch.from_numpy(x), torch.from_numpy(y))
    assert torch.is_tensor(device)
    assert np.array_equal(device.numpy(), host)
    assert np.ptp(host) > 0.05
