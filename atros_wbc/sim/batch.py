"""N MuJoCo environments stepped together, closed loop at the policy rate, with ``mujoco.rollout``.

One :class:`mujoco.MjModel` per environment (so domain randomization and the terrain window are
per environment), a persistent native thread pool, and preallocated state, control and sensor
arrays: no per-environment Python on the step path. Each call advances every environment by
``decimation`` physics steps with its targets held, except for the first ``delay[i]`` substeps,
which still use the previous targets (actuation delay). The actuators' force range is the
motors' torque-speed envelope (:func:`~atros_wbc.robot.actuation.torque_limits`) at the joint
speeds at the start of the call, held over its substeps (20 ms at the policy rate).

State layout (MuJoCo ``mjSTATE_FULLPHYSICS`` for this model): ``[time, qpos (nq), qvel (nv)]``
plus any activation/plugin state (none for the Go2W); offsets are computed, not assumed.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from mujoco import rollout

from atros_wbc.profiling import section
from atros_wbc.robot.actuation import torque_limits

FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _state_offset(model: mujoco.MjModel, component: mujoco.mjtState) -> int:
    """Offset of ``component`` inside the FULLPHYSICS state vector."""
    offset = 0
    for bit in (mujoco.mjtState.mjSTATE_TIME, mujoco.mjtState.mjSTATE_QPOS):
        if bit == component:
            return offset
        offset += mujoco.mj_stateSize(model, bit)
    if component == mujoco.mjtState.mjSTATE_QVEL:
        return offset
    raise ValueError(f"unsupported state component {component}")


class BatchedSim:
    """``num_envs`` copies of ``model`` with their states as rows of :attr:`state`."""

    def __init__(
        self, model: mujoco.MjModel, num_envs: int, decimation: int, num_threads: int = 2
    ) -> None:
        self.num_envs = num_envs
        self.decimation = decimation
        self.dt = model.opt.timestep
        self.models = [copy.copy(model) for _ in range(num_envs)]
        self._forcerange = [m.actuator_forcerange for m in self.models]  # views, written per step
        self._joint_vel = slice(model.nv - model.nu, model.nv)  # the actuated joints' qvel
        self._datas = [mujoco.MjData(model) for _ in range(max(1, num_threads))]
        self._pool = rollout.Rollout(nthread=num_threads) if num_threads > 1 else None
        self.nq, self.nv, self.nu = model.nq, model.nv, model.nu
        nstate = mujoco.mj_stateSize(model, FULLPHYSICS)
        self.state = np.zeros((num_envs, nstate))
        q0 = _state_offset(model, mujoco.mjtState.mjSTATE_QPOS)
        v0 = _state_offset(model, mujoco.mjtState.mjSTATE_QVEL)
        self._q0, self._v0 = q0, v0
        self.time = self.state[:, 0]
        self.qpos = self.state[:, q0 : q0 + self.nq]
        self.qvel = self.state[:, v0 : v0 + self.nv]
        # outputs of the last step, one row per substep
        self.substep_state = np.zeros((num_envs, decimation, nstate))
        self.substep_sensors = np.zeros((num_envs, decimation, model.nsensordata))
        self.substep_qvel = self.substep_state[:, :, v0 : v0 + self.nv]
        self._control = np.zeros((num_envs, decimation, self.nu))
        # solver warm start per env: passing it makes results independent of which thread's
        # MjData steps an env (otherwise leftovers in MjData change solver outputs slightly)
        self.warmstart = np.zeros((num_envs, self.nv))
        self.prev_ctrl = np.zeros((num_envs, self.nu))
        self._substep = np.arange(decimation)[None, :, None]
        self._scratch = mujoco.MjData(model)  # for resets; never handed to the rollout threads
        mujoco.mj_forward(model, self._scratch)
        self.sensors = np.tile(self._scratch.sensordata, (num_envs, 1))  # after the last substep

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:  # the pool owns native threads
        try:
            self.close()
        except Exception:
            pass

    def models_changed(self, env_ids: np.ndarray, fields: tuple[str, ...] | None = None) -> None:
        """Note that ``fields`` (default: any) of the models of ``env_ids`` were written to
        (nothing to do here: the rollout reads the models themselves)."""

    def set_state(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Write ``qpos (k, nq)``, ``qvel (k, nv)`` into the rows ``env_ids``; time restarts at 0
        and the sensors of those rows are refreshed by a forward pass."""
        with section("reset_forward"):
            rows, sensors = self._reset_rows(env_ids, qpos, qvel, self.prev_ctrl[env_ids])
        self.state[env_ids] = rows
        self.warmstart[env_ids] = 0.0
        self.sensors[env_ids] = sensors

    def _reset_rows(
        self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The state rows ``(k, nstate)`` of ``qpos``, ``qvel`` at time 0 and the sensors
        ``(k, nsensordata)`` of a forward pass of each environment's model there with the
        targets ``ctrl (k, nu)`` (on the reset scratch data)."""
        ids = np.atleast_1d(env_ids)
        rows = np.zeros((ids.size, self.state.shape[1]))
        rows[:, self._q0 : self._q0 + self.nq] = qpos
        rows[:, self._v0 : self._v0 + self.nv] = qvel
        ctrl = np.broadcast_to(ctrl, (ids.size, self.nu))
        sensors = np.empty((ids.size, self.sensors.shape[1]))
        data = self._scratch
        for i, env in enumerate(ids):
            mujoco.mj_setState(self.models[env], data, rows[i], FULLPHYSICS)
            data.ctrl[:] = ctrl[i]
            mujoco.mj_forward(self.models[env], data)
            sensors[i] = data.sensordata
        return rows, sensors

    def _apply_torque_envelope(self) -> None:
        """Each model's actuator force range: the torque-speed envelope at its joint speeds."""
        lo, hi = torque_limits(self.qvel[:, self._joint_vel])
        limits = np.stack([lo, hi], axis=-1)
        for forcerange, row in zip(self._forcerange, limits, strict=True):
            forcerange[:] = row

    def step(self, ctrl: np.ndarray, delay: np.ndarray) -> np.ndarray:
        """Advance every env by ``decimation`` physics steps with ``ctrl (N, nu)``; env ``i``
        keeps its previous ctrl for the first ``delay[i]`` substeps. Returns a boolean ``(N,)``
        mask of environments that diverged (non-finite state or a MuJoCo warning that stopped
        its rollout); their rows hold garbage and must be reset by the caller."""
        held = self._substep < delay[:, None, None]
        np.copyto(self._control, ctrl[:, None, :])
        np.copyto(self._control, self.prev_ctrl[:, None, :], where=held)
        start_time = self.time.copy()
        bad_input = ~np.isfinite(self.state).all(axis=1)
        if bad_input.any():  # never hand NaN to MuJoCo: it would only warn and reset
            self.state[bad_input] = 0.0
            self.warmstart[bad_input] = 0.0
            self.qpos[bad_input] = self.models[0].qpos0
        with section("torque_envelope"):
            self._apply_torque_envelope()
        kwargs = {
            "nstep": self.decimation,
            "state": self.substep_state,
            "sensordata": self.substep_sensors,
            "skip_checks": True,
            "initial_warmstart": self.warmstart,
        }
        with section("physics"):
            if self._pool is not None:
                self._pool.rollout(self.models, self._datas, self.state, self._control, **kwargs)
            else:
                rollout.rollout(self.models, self._datas[0], self.state, self._control, **kwargs)
        np.copyto(self.state, self.substep_state[:, -1])
        np.copyto(self.sensors, self.substep_sensors[:, -1])
        np.copyto(self.prev_ctrl, ctrl)
        if self.decimation > 1:  # qacc of the last substep, the next call's warm start
            np.subtract(self.substep_qvel[:, -1], self.substep_qvel[:, -2], out=self.warmstart)
            self.warmstart /= self.dt
        expected = start_time + self.decimation * self.dt
        stalled = np.abs(self.time - expected) > 0.5 * self.dt
        return bad_input | stalled | ~np.isfinite(self.state).all(axis=1)
