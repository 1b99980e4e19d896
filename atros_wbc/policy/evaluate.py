"""Batched evaluation of an exported policy on an evaluation scenario (training cards, targets).

The exported ONNX network runs on the batched environment's ``policy``/``history`` groups, which
equal what :class:`~atros_wbc.policy.runtime.PolicyRuntime` builds from raw robot states (tested),
so this measures the shipped artefact. One episode per environment, each with its own seed
stream (initial state, sensor noise, randomization; pushes off).

:func:`yaw_response` holds constant commands instead of a course: the steady yaw rate a policy
reaches for each commanded one (does it turn at all, and how far short of the command).
"""

from __future__ import annotations

import math
from dataclasses import astuple
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from atros_wbc.policy.action_noise import ActionStd, action_std_vector, check_action_std
from atros_wbc.policy.config import env_overrides
from atros_wbc.policy.metadata import read_metadata
from atros_wbc.policy.runtime import check_onnx_digest, open_session
from atros_wbc.sim import make_env
from atros_wbc.sim.config import EVALUATION_RANDOMIZATION
from atros_wbc.sim.env import wheel_spread
from atros_wbc.sim.scenarios import StairGeometry, make_scenario, segments_reached

ROBUSTNESS_CASES: dict[str, dict] = {
    "nominal": {},
    "pushes 0.5 m/s every 4 s": {"push_velocity": 0.5, "push_interval_s": 4.0},
    "payload +3 kg": {"payload_kg": (3.0, 3.0)},
    "friction 0.4": {"friction": (0.4, 0.4)},
    "latency 20 ms": {"delay_steps": (4, 4)},
    "motor strength 0.8": {"motor_strength": (0.8, 0.8)},
}
"""Perturbations of the evaluation (``RandomizationConfig`` overrides on top of the evaluation
randomization, ``EVALUATION_RANDOMIZATION``): each fixes one quantity at the value the issue
names. Latency: 4 physics steps of 5 ms between the policy's output and the motors."""


def evaluate_policy(
    policy_dir: str | Path,
    scenario: str,
    episodes: int = 20,
    seed: int = 0,
    speed: float | None = None,
    wheels_braked: bool = False,
    settle_s: float = 2.0,
    perturbation: dict | None = None,
    stairs: StairGeometry | None = None,
    action_noise: ActionStd = 0.0,
) -> dict[str, float]:
    """Success rate, speed tracking, estimator error and the share of episodes that completed
    each course segment (``<segment>_completed``) of ``episodes`` seeded episodes.

    ``speed``: the scenario's travel speed (m/s); ``settle_s``: tracking errors are averaged
    after this time (the command ramp and the start transient); ``perturbation``: randomization
    overrides (e.g. a :data:`ROBUSTNESS_CASES` entry; pushes are off unless it sets them);
    ``stairs``: the flight of a stair scenario (its default if None). ``stall_trailing_x_m``:
    the median world x [m] the trailing wheel centre reached in the episodes that ran out of
    time standing (where a stall stops; NaN without one); ``stall_wheelbase_m``: their median
    distance [m] of the front pair's wheel centres ahead of the rear pair's along the heading
    (``sim.env.wheel_spread``, the reward's input) at the episode's last step (0.39 m standing
    at the default pose; a larger one: a stall with the legs stretched apart).
    ``action_noise``: std [action units] of Gaussian noise added to every action, or per
    action group from a mapping such as ``{"front_legs": 0.08}``
    (:mod:`atros_wbc.policy.action_noise`; seeded by ``seed``; 0 = the policy's mean, as
    deployed): a probe of closed-loop deadlocks, fixed points of the deterministic policy that
    the exploration noise of training escapes.
    """
    check_action_std(action_noise, "action_noise", allow_zero=True)
    noise_std = action_std_vector(action_noise)  # (16,), 0 on the actions left noise-free
    noise_rng = np.random.default_rng(seed)
    session = _session(policy_dir)
    course = make_scenario(scenario, seed=seed, speed=speed, stairs=stairs)
    env = make_env(
        episodes,
        seed=seed,
        scenario=scenario,
        episode_length_s=course.duration,
        wheels_braked=wheels_braked,
        scenario_speed=speed,
        scenario_stairs=None if stairs is None else astuple(stairs),
        randomization={**EVALUATION_RANDOMIZATION, **(perturbation or {})},
    )
    obs = env.get_observations()
    active = np.ones(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    fell = np.zeros(episodes, dtype=bool)
    speed_err, yaw_err, est_err, zero_err, samples = (np.zeros(episodes) for _ in range(5))
    farthest = np.full(episodes, -np.inf)  # world x [m] the trailing wheel centre reached
    wheelbase = np.full(episodes, np.nan)  # m, front pair ahead of the rear, at the last step
    for step in range(env.max_episode_length):
        actions, velocity = _act(session, obs)
        if noise_std.any():
            noise = noise_rng.normal(0.0, 1.0, actions.shape) * noise_std  # as normal(0, std)
            actions = actions + noise.astype(actions.dtype)
        truth = obs["velocity_target"].numpy()
        t = step * env.dt
        if t >= settle_s:
            st = env.state
            count = active.astype(float)
            speed_err += count * np.abs(st.base_lin_vel_b[:, 0] - env.commands[:, 0])
            yaw_err += count * np.abs(st.base_ang_vel_b[:, 2] - env.commands[:, 2])
            est_err += count * np.sum((velocity - truth) ** 2, axis=1)
            zero_err += count * np.sum(truth**2, axis=1)
            samples += count
        obs, _, done, extras = env.step(torch.from_numpy(actions))
        done = done.numpy() & active
        # (a finished env's state is already its reset pose: reaching the goal counts below)
        live = active & ~done
        trailing = env.state.wheel_pos[live, :, 0].min(axis=1)  # the whole robot has passed
        farthest[live] = np.maximum(farthest[live], trailing)
        wheelbase[live] = wheel_spread(env.state)[live]
        if done.any():
            success |= done & extras["terminal"]["reached_goal"]
            fell |= done & extras["terminal"]["fell"]
            active &= ~done
        if not active.any():
            break
    env.close()
    n = np.maximum(samples, 1)
    stalled = ~success & ~fell  # out of time, standing
    return {
        "episodes": episodes,
        "success_rate": float(success.mean()),
        "fall_rate": float(fell.mean()),
        "speed_error_mps": float(np.mean(speed_err / n)),
        "yaw_rate_error_radps": float(np.mean(yaw_err / n)),
        "estimator_velocity_rmse_mps": float(np.sqrt(est_err.sum() / n.sum())),
        "zero_predictor_rmse_mps": float(np.sqrt(zero_err.sum() / n.sum())),
        **{
            f"{name}_completed": float(np.mean(success | reached))
            for name, reached in segments_reached(farthest, course.segments).items()
        },
        "stall_trailing_x_m": float(np.median(farthest[stalled])) if stalled.any() else math.nan,
        "stall_wheelbase_m": float(np.median(wheelbase[stalled])) if stalled.any() else math.nan,
    }


YAW_RESPONSE_RATES: tuple[float, ...] = (-1.0, -0.6, -0.3, 0.0, 0.3, 0.6, 1.0)
"""Yaw-rate commands of :func:`yaw_response` [rad/s] (the training's initial yaw range)."""


def yaw_response(
    policy_dir: str | Path,
    speed: float = 1.0,
    yaw_rates: tuple[float, ...] = YAW_RESPONSE_RATES,
    episodes: int = 4,
    seed: int = 0,
    duration_s: float = 6.0,
    settle_s: float = 2.0,
    wheels_braked: bool = False,
) -> list[dict[str, float]]:
    """Steady response of a policy to constant commands ``(speed, 0, yaw_rate)`` on flat ground.

    ``episodes`` environments per command start from the training's initial states (pushes off)
    and hold the command for ``duration_s``; after ``settle_s`` the body-frame yaw rate [rad/s]
    and forward speed [m/s] are averaged over the environments that have not fallen. One row per
    command: ``command_yaw_rate``, ``yaw_rate``, ``speed``, ``falls`` (environments that fell).
    """
    if not 0.0 <= settle_s < duration_s:
        raise ValueError(f"settle_s must lie in [0, duration_s={duration_s}), got {settle_s}")
    session = _session(policy_dir)
    n = episodes * len(yaw_rates)
    env = make_env(
        n,
        seed=seed,
        terrain="flat",
        episode_length_s=duration_s + 1.0,
        wheels_braked=wheels_braked,
        commands={"resample_interval_s": duration_s + 1.0, "curriculum": False},
        randomization=EVALUATION_RANDOMIZATION,
    )
    command = np.zeros((n, 3))
    command[:, 0] = speed
    command[:, 2] = np.repeat(yaw_rates, episodes)
    env.commands[:] = command
    obs = env.get_observations()  # (its frame still shows the reset's command: one step)
    alive = np.ones(n, dtype=bool)
    yaw, forward, samples = np.zeros(n), np.zeros(n), 0
    for step in range(round(duration_s / env.dt)):
        actions, _ = _act(session, obs)
        obs, _, done, _ = env.step(torch.from_numpy(actions))
        alive &= ~done.numpy()
        env.commands[:] = command  # (a fallen env's reset drew a new one)
        if (step + 1) * env.dt > settle_s:
            yaw += env.state.base_ang_vel_b[:, 2]
            forward += env.state.base_lin_vel_b[:, 0]
            samples += 1
    env.close()
    # (commands, episodes): means over the environments still standing
    alive = alive.reshape(len(yaw_rates), episodes)
    count = alive.sum(axis=1)
    with np.errstate(invalid="ignore"):
        mean_yaw = np.sum(yaw.reshape(alive.shape) * alive, axis=1) / (count * samples)
        mean_speed = np.sum(forward.reshape(alive.shape) * alive, axis=1) / (count * samples)
    return [
        {
            "command_yaw_rate": float(rate),
            "yaw_rate": float(mean_yaw[k]),
            "speed": float(mean_speed[k]),
            "falls": int(episodes - count[k]),
        }
        for k, rate in enumerate(yaw_rates)
    ]


def reward_rates(
    policy_dir: str | Path,
    speed: float = 1.0,
    episodes: int = 4,
    seed: int = 0,
    duration_s: float = 6.0,
    wheels_braked: bool = False,
) -> dict[str, float]:
    """How much each reward term weighs while a policy drives: the mean weighted reward per
    second [1/s] of every term (the environment's default weights, those of the hybrid
    variant; the legged variant's stepping terms too with ``wheels_braked``), over ``episodes``
    environments holding ``(speed, 0, 0)`` on flat ground for ``duration_s``, nominal model,
    no noise. Terms with weight 0 are left out; ``termination`` counts the falls."""
    session = _session(policy_dir)
    variant = "legged" if wheels_braked else "hybrid"
    overrides = env_overrides(variant)
    overrides.pop("commands", None)
    env = make_env(
        episodes,
        seed=seed,
        terrain="flat",
        episode_length_s=duration_s + 1.0,
        **overrides,
        commands={"resample_interval_s": duration_s + 1.0, "curriculum": False},
        randomization={"enabled": False},
        observations={"noise": False},
    )
    command = np.tile([speed, 0.0, 0.0], (episodes, 1))
    env.commands[:] = command
    obs = env.get_observations()
    for _ in range(round(duration_s / env.dt)):
        actions, _ = _act(session, obs)
        obs, _, _, _ = env.step(torch.from_numpy(actions))
        env.commands[:] = command
    sums = {name: float(np.mean(value)) / duration_s for name, value in env.episode_sums.items()}
    env.close()
    return {name: rate for name, rate in sums.items() if rate != 0.0}


def _session(policy_dir: str | Path) -> ort.InferenceSession:
    onnx_path = Path(policy_dir) / "policy.onnx"
    check_onnx_digest(onnx_path, read_metadata(onnx_path.with_name("policy.json")))
    return open_session(onnx_path)


def _act(session: ort.InferenceSession, obs) -> tuple[np.ndarray, np.ndarray]:
    """Actions and predicted body velocity of the exported policy for a batch of observations."""
    actions, velocity, _ = session.run(
        None, {"obs": obs["policy"].numpy(), "history": obs["history"].numpy()}
    )
    return actions, velocity


def evaluate_robustness(
    policy_dir: str | Path,
    episodes: int = 20,
    seed: int = 0,
    speed: float = 1.0,
    wheels_braked: bool = False,
) -> dict[str, dict[str, float]]:
    """:func:`evaluate_policy` on ``flat`` at ``speed`` under each of :data:`ROBUSTNESS_CASES`."""
    return {
        name: evaluate_policy(
            policy_dir, "flat", episodes, seed, speed, wheels_braked, perturbation=case
        )
        for name, case in ROBUSTNESS_CASES.items()
    }
