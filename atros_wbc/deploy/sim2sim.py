"""Sim-to-sim check: the deployment stack against the training simulator, same policy, same
commands.

The two differ where a robot would differ from training: the deployment ``sim`` backend steps
at 1 kHz with the motor law evaluated per step in torque mode, adds sensor noise and latency,
and starts lying down (stand-up, then the policy); the training simulator runs 200 Hz physics
with the motor law inside MuJoCo's PD actuators and starts at the default pose. Both are
noise-free in their randomization (no pushes, nominal masses and gains). Agreement is measured on
the base's forward velocity and the distance travelled from the policy's start.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from atros_wbc.deploy.commands import CommandSchedule
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.robot.state import quat_rotate_inverse


@dataclass(frozen=True)
class Sim2SimReport:
    """Agreement of two runs over the policy phase (times from the policy's start)."""

    time: np.ndarray  # (T,) s, the common sample times (policy periods)
    vx_deploy: np.ndarray  # (T,) m/s, base-frame forward velocity
    vx_train: np.ndarray  # (T,) m/s
    distance_deploy: float  # m, horizontal distance from the policy's start
    distance_train: float  # m
    vx_rmse: float  # m/s
    vx_max_error: float  # m/s

    @property
    def distance_error(self) -> float:
        return abs(self.distance_deploy - self.distance_train)


def training_rollout(
    policy_dir: str | Path, commands: CommandSchedule, duration_s: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the exported policy in the training simulator (one env, randomization and noise off,
    the command from ``commands``). Returns ``(time (T,), base_pos (T, 3), vx_body (T,))``
    at the start and after every policy step (time from the start)."""
    from atros_wbc.sim import make_env

    runtime = PolicyRuntime(policy_dir)
    env = make_env(
        1,
        terrain="flat",
        seed=seed,
        num_threads=1,
        episode_length_s=duration_s + 1.0,
        wheels_braked=bool(runtime.ignored.any()),  # the legged variant ignores wheel actions
        randomization={"enabled": False},
        observations={"noise": False},
        commands={"resample_interval_s": 1e6, "curriculum": False, "standing_fraction": 0.0},
        curriculum={"enabled": False},
    )
    try:
        steps = round(duration_s / env.dt)
        times, pos, vx = [0.0], [env.state.base_pos[0].copy()], [0.0]
        for k in range(steps):
            env.commands[0] = commands(k * env.dt)
            obs = env.get_observations()
            frame = _with_command(obs["policy"], env)
            history = obs["history"].numpy().astype(np.float32)
            history = history.reshape(1, runtime.history_length, -1)
            history[0, -1] = frame
            actions, _, _ = runtime.session.run(
                None, {"obs": frame[None], "history": history.reshape(1, -1)}
            )
            obs, _, done, _ = env.step(torch.from_numpy(actions))
            if bool(done[0]):
                break
            st = env.state
            times.append((k + 1) * env.dt)
            pos.append(st.base_pos[0].copy())
            vx.append(float(st.base_lin_vel_b[0, 0]))
        return np.array(times), np.array(pos), np.array(vx)
    finally:
        env.close()


def _with_command(policy_obs: torch.Tensor, env) -> np.ndarray:
    """The current policy frame with the command columns set to the env's current command
    (the env computed the frame before the command was replaced this step)."""
    from atros_wbc.sim.observations import POLICY_TERMS, term_slices

    frame = policy_obs.numpy()[0].astype(np.float32).copy()
    cmd = term_slices(POLICY_TERMS, 0)["command"]
    scale = np.asarray(env.cfg.observations.command_scale)
    frame[cmd] = env.commands[0] * scale
    return frame


def compare(
    deploy_time: np.ndarray,
    deploy_pos: np.ndarray,
    deploy_quat: np.ndarray,
    deploy_vel_world: np.ndarray,
    train_time: np.ndarray,
    train_pos: np.ndarray,
    train_vx: np.ndarray,
) -> Sim2SimReport:
    """Compare a deployment run (times from the policy's start, world-frame velocity) with a
    training rollout at the training rollout's sample times."""
    end = min(deploy_time[-1], train_time[-1])
    t = train_time[train_time <= end]
    vx_body = quat_rotate_inverse(deploy_quat, deploy_vel_world)[:, 0]
    vx_dep = np.interp(t, deploy_time, vx_body)
    vx_tr = train_vx[: t.size]
    p0 = np.array([np.interp(0.0, deploy_time, deploy_pos[:, i]) for i in range(2)])
    p1 = np.array([np.interp(end, deploy_time, deploy_pos[:, i]) for i in range(2)])
    q0, q1 = train_pos[0, :2], train_pos[t.size - 1, :2]
    err = vx_dep - vx_tr
    return Sim2SimReport(
        time=t,
        vx_deploy=vx_dep,
        vx_train=vx_tr,
        distance_deploy=float(np.linalg.norm(p1 - p0)),
        distance_train=float(np.linalg.norm(q1 - q0)),
        vx_rmse=float(np.sqrt(np.mean(err**2))),
        vx_max_error=float(np.max(np.abs(err))),
    )
