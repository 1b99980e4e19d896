"""Batched evaluation of an exported policy on an evaluation scenario (training cards, targets).

The exported ONNX network runs on the batched environment's ``policy``/``history`` groups, which
equal what :class:`~atros_wbc.policy.runtime.PolicyRuntime` builds from raw robot states (tested),
so this measures the shipped artefact. One episode per environment, each with its own seed
stream (initial state, sensor noise, randomization; pushes off).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from atros_wbc.sim import make_env
from atros_wbc.sim.scenarios import make_scenario, segments_reached

ROBUSTNESS_CASES: dict[str, dict] = {
    "nominal": {},
    "pushes 0.5 m/s every 4 s": {"push_velocity": 0.5, "push_interval_s": 4.0},
    "payload +3 kg": {"payload_kg": (3.0, 3.0)},
    "friction 0.4": {"friction": (0.4, 0.4)},
    "latency 20 ms": {"delay_steps": (4, 4)},
    "motor strength 0.8": {"motor_strength": (0.8, 0.8)},
}
"""Perturbations of the evaluation (``RandomizationConfig`` overrides on top of the training
randomization): each fixes one quantity at the value the issue names. Latency: 4 physics steps
of 5 ms between the policy's output and the motors."""


def evaluate_policy(
    policy_dir: str | Path,
    scenario: str,
    episodes: int = 20,
    seed: int = 0,
    speed: float | None = None,
    wheels_braked: bool = False,
    settle_s: float = 2.0,
    perturbation: dict | None = None,
) -> dict[str, float]:
    """Success rate, speed tracking, estimator error and the share of episodes that completed
    each course segment (``<segment>_completed``) of ``episodes`` seeded episodes.

    ``speed``: the scenario's travel speed (m/s); ``settle_s``: tracking errors are averaged
    after this time (the command ramp and the start transient); ``perturbation``: randomization
    overrides (e.g. a :data:`ROBUSTNESS_CASES` entry; pushes are off unless it sets them).
    """
    policy_dir = Path(policy_dir)
    session = ort.InferenceSession(str(policy_dir / "policy.onnx"))
    course = make_scenario(scenario, seed=seed, speed=speed)
    env = make_env(
        episodes,
        seed=seed,
        scenario=scenario,
        episode_length_s=course.duration,
        wheels_braked=wheels_braked,
        scenario_speed=speed,
        randomization={"push_velocity": 0.0, **(perturbation or {})},
    )
    obs = env.get_observations()
    active = np.ones(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    fell = np.zeros(episodes, dtype=bool)
    speed_err, yaw_err, est_err, zero_err, samples = (np.zeros(episodes) for _ in range(5))
    farthest = np.full(episodes, -np.inf)  # world x [m] the base reached
    for step in range(env.max_episode_length):
        actions, velocity, _ = session.run(
            None, {"obs": obs["policy"].numpy(), "history": obs["history"].numpy()}
        )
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
        farthest[live] = np.maximum(farthest[live], env.state.base_pos[live, 0])
        if done.any():
            success |= done & extras["terminal"]["reached_goal"]
            fell |= done & extras["terminal"]["fell"]
            active &= ~done
        if not active.any():
            break
    env.close()
    n = np.maximum(samples, 1)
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
    }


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
