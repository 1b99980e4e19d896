"""The per-environment baseline a user would otherwise write: a Gymnasium-style single Go2W
environment (one ``MjData``, ``mj_step`` with the decimation, observations and rewards computed
for that one robot) in a synchronous vector. It calls the same observation, reward and
termination functions as :class:`~atros_wbc.sim.env.Go2WEnv` (with a batch of one), so the two
compute the same quantities and the benchmark compares only how they are computed. The robot is
stepped by the single-robot simulator (:class:`~atros_wbc.sim.single.SingleRobotSim`) on the
batched environment's own models, actuators in ``"pd"`` mode as in training.
"""

from __future__ import annotations

import mujoco
import numpy as np

from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.constants import NUM_JOINTS, NUM_LEGS
from atros_wbc.robot.views import joint_vel
from atros_wbc.sim.config import EnvConfig
from atros_wbc.sim.env import Go2WEnv, advance_touchdowns, fell, reward_inputs
from atros_wbc.sim.ground import Ground
from atros_wbc.sim.observations import (
    POLICY_DIM,
    critic_observation,
    critic_terms,
    height_scan,
    height_scan_points,
    policy_frame,
    term_slices,
)
from atros_wbc.sim.randomization import Domain
from atros_wbc.sim.rewards import compute_rewards
from atros_wbc.sim.sensors import SensorLayout
from atros_wbc.sim.sim_state import SimState
from atros_wbc.sim.single import SingleRobotSim


class SingleGo2WEnv:
    """One robot. ``step(action (16,)) -> (obs dict, reward, terminated, truncated, info)``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        qpos0: np.ndarray,
        command: np.ndarray,
        ground: Ground,
        layout: SensorLayout,
        cfg: EnvConfig,
        domain: Domain | None = None,
        seed: int = 0,
    ) -> None:
        self.sim = SingleRobotSim(model, layout)
        self.model, self.data = model, self.sim.data
        self.qpos0, self.command = qpos0.copy(), command.reshape(1, 3).copy()
        self.ground, self.layout, self.cfg = ground, layout, cfg
        self.rng = np.random.default_rng(seed)
        self.domain = Domain.nominal(1) if domain is None else domain
        self.slices = term_slices(critic_terms(cfg.observations), POLICY_DIM)
        self.points = height_scan_points(cfg.observations)
        self.history = np.zeros((cfg.observations.history_length, POLICY_DIM))
        self.reset()

    def reset(self) -> dict[str, np.ndarray]:
        self.sim.reset(self.qpos0)
        self.actions = np.zeros((3, NUM_JOINTS))  # current, last, last-but-one
        self.steps = 0
        self.air_time = np.zeros((1, NUM_LEGS))  # s each wheel has been off the ground
        self.history[:] = np.nan
        state = self._state(self.data.sensordata[None, None], self.data.qvel)
        self.liftoff_xy = state.wheel_pos[..., :2].copy()  # m, world: each wheel last down
        return self._observe(state)

    def _state(self, substep_sensors: np.ndarray, substep_qvel: np.ndarray) -> SimState:
        d = self.data
        return SimState.from_arrays(
            d.qpos[None],
            d.qvel[None],
            d.sensordata[None],
            substep_sensors.reshape(1, -1, self.model.nsensordata),
            substep_qvel.reshape(1, -1, self.model.nv),
            self.layout,
            self.ground,
        )

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        m, d, sim, cfg = self.model, self.data, self.sim, self.cfg
        dq_prev = joint_vel(d.qvel)[None].copy()
        self.actions = np.roll(self.actions, 1, axis=0)
        self.actions[0] = action
        ctrl = action_to_ctrl(action)
        sensors = np.empty((cfg.decimation, m.nsensordata))
        qvel = np.empty((cfg.decimation, m.nv))
        for k in range(cfg.decimation):
            sim.step(ctrl if k == 0 else None)  # the action held over the decimation
            sensors[k], qvel[k] = d.sensordata, d.qvel
        self.steps += 1
        state = self._state(sensors, qvel)
        terminated = fell(state, cfg.termination)
        touchdown, stride = advance_touchdowns(
            self.air_time, self.liftoff_xy, state, cfg.control_dt
        )
        inputs = reward_inputs(
            state,
            self.command,
            self.actions[0:1],
            self.actions[1:2],
            self.actions[2:3],
            dq_prev,
            touchdown,
            stride,
            terminated,
            cfg.control_dt,
        )
        reward, _ = compute_rewards(inputs, cfg.rewards)
        truncated = self.steps >= cfg.max_episode_length
        obs = self._observe(state)
        if terminated[0] or truncated:
            obs = self.reset()
        return obs, float(reward[0]), bool(terminated[0]), truncated, {}

    def _observe(self, state: SimState) -> dict[str, np.ndarray]:
        cfg = self.cfg.observations
        args = (self.command, state.base_ang_vel_b, state.gravity_b, state.q, state.dq)
        noise = self.rng if cfg.noise else None
        frame = policy_frame(np.empty((1, POLICY_DIM)), *args, self.actions[0:1], cfg, noise)
        clean = policy_frame(np.empty((1, POLICY_DIM)), *args, self.actions[0:1], cfg, None)
        self.history = np.roll(self.history, -1, axis=0)
        self.history[-1] = frame[0]
        if np.isnan(self.history[0, 0]):
            self.history[:] = frame[0]
        scan = height_scan(state, self.ground, self.points, self.cfg.rewards.base_height_target)
        push = np.zeros((1, 3))
        critic = critic_observation(
            clean, state, self.domain, push, scan, cfg, self.slices, self.cfg.physics_dt
        )
        return {
            "policy": frame[0],
            "history": self.history.ravel(),
            "critic": critic[0],
            "velocity_target": state.base_lin_vel_b[0],
        }


class SyncVectorEnv:
    """N :class:`SingleGo2WEnv` stepped one after another (Gymnasium's ``SyncVectorEnv``)."""

    def __init__(self, envs: list[SingleGo2WEnv]) -> None:
        self.envs = envs

    @classmethod
    def like(cls, env: Go2WEnv) -> SyncVectorEnv:
        """The same models, terrain windows, start states and commands as the batched ``env``."""
        singles = [
            SingleGo2WEnv(
                env.sim.models[i],
                env.sim.qpos[i],
                env.commands[i],
                env.ground,
                env.sensors,
                env.cfg,
                domain=env.domain.rows(slice(i, i + 1)),
                seed=i,
            )
            for i in range(env.num_envs)
        ]
        return cls(singles)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        results = [env.step(a) for env, a in zip(self.envs, actions, strict=True)]
        obs = {key: np.stack([r[0][key] for r in results]) for key in results[0][0]}
        rewards = np.array([r[1] for r in results])
        dones = np.array([r[2] or r[3] for r in results])
        return obs, rewards, dones
