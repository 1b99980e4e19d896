"""The Go2W locomotion environment for rsl-rl-lib 5.x: N robots, 50 Hz policy, 200 Hz physics.

Reads top to bottom: construction (ground, model, batch), ``step`` (action -> targets -> physics ->
state -> rewards -> terminations -> resets -> observations), then the pieces ``step`` calls.
The step path (state, rewards, terminations, observations) runs on NumPy float64 arrays on the
native backend and on torch tensors on the simulator's device on the Warp backend (the same
functions, :mod:`atros_wbc.arrays`); resets, randomization, commands and the curricula run on
the host with NumPy for both, and read the few per-environment values they need (the base
pose, the done masks) from the step path. The rsl-rl boundary hands float32 tensors over.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from atros_wbc.arrays import constant, is_tensor, like, namespace, to_host
from atros_wbc.profiling import section
from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.constants import (
    ACTION_GROUPS,
    CALF_IDS,
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    FRONT_LEGS,
    JOINT_RANGE,
    NUM_JOINTS,
    NUM_LEGS,
    REAR_LEGS,
    THIGH_IDS,
    WHEEL_MASK,
    WHEEL_RADIUS,
)
from atros_wbc.robot.model import (
    compile_model,
    load_robot_spec,
    standing_qpos,
    wheel_positions_base,
)
from atros_wbc.robot.state import yaw_of
from atros_wbc.sim.batch import BatchedSim
from atros_wbc.sim.config import PHYSICS_BACKENDS, EnvConfig, TerminationConfig
from atros_wbc.sim.ground import WINDOW_FIELDS, Ground
from atros_wbc.sim.observations import (
    POLICY_DIM,
    critic_observation,
    critic_terms,
    height_scan,
    height_scan_points,
    policy_frame,
    term_slices,
)
from atros_wbc.sim.randomization import Domain, NominalModel, randomize
from atros_wbc.sim.rewards import (
    RewardInputs,
    advance_air_time,
    advance_liftoff,
    compute_rewards,
)
from atros_wbc.sim.scenarios import (
    START_OFFSET_RAD,
    Scenario,
    StairGeometry,
    heading_rate,
    make_scenario,
)
from atros_wbc.sim.sensors import SensorLayout, add_env_sensors
from atros_wbc.sim.sim_state import SimState
from atros_wbc.sim.terrain_grid import TerrainGrid, generate_terrain
from atros_wbc.sim.terrain_tiles import grid_config, stair_riser
from atros_wbc.sim.terrain_types import STEP_TERRAINS, TERRAIN_TYPES

ACTION_CLIP = 100.0
RISER_STALL_OFFSET = np.zeros(NUM_JOINTS)
for _group, (_thigh, _calf) in {"front_legs": (0.25, -0.48), "rear_legs": (0.65, 0.30)}.items():
    _ids = list(ACTION_GROUPS[_group])
    RISER_STALL_OFFSET[np.intersect1d(_ids, THIGH_IDS)] = _thigh
    RISER_STALL_OFFSET[np.intersect1d(_ids, CALF_IDS)] = _calf
"""``(16,)`` rad from ``DEFAULT_JOINT_POS``, model order: the stretched posture (front legs
reaching forward, rear legs trailing back) in which box-stair policies were found stalled with
the rear wheels spinning against the top riser (boxstairs4 checkpoint 400 on the screening
seeds, medians of the stalled episodes). Riser starts draw their legs between 0 and 1 x this."""


class Go2WEnv(VecEnv):
    """Batched Go2W environment; see :func:`atros_wbc.sim.make_env` for construction."""

    def __init__(self, cfg: EnvConfig, device: str = "cpu", backend: str = "native") -> None:
        if backend not in PHYSICS_BACKENDS:
            valid = ", ".join(PHYSICS_BACKENDS)
            raise ValueError(f"unknown backend {backend!r}; valid backends: {valid}")
        self.cfg = cfg
        self.device = device
        self.backend = backend
        self.num_envs = n = cfg.num_envs
        self.num_actions = NUM_JOINTS
        self.max_episode_length = cfg.max_episode_length
        self.dt = cfg.control_dt
        self.rng = np.random.default_rng(cfg.seed)

        # --- the world: plane, terrain grid, or an evaluation scenario ---------------------
        self.scenario: Scenario | None = None
        self.grid: TerrainGrid | None = None
        if cfg.scenario is not None:
            stairs = None if cfg.scenario_stairs is None else StairGeometry(*cfg.scenario_stairs)
            self.scenario = make_scenario(
                cfg.scenario, seed=cfg.seed, speed=cfg.scenario_speed, stairs=stairs
            )
            terrain = self.scenario.terrain
        elif cfg.terrain == "flat":
            terrain = None
        else:
            self.grid = generate_terrain(grid_config(cfg.terrain), seed=cfg.seed)
            terrain = self.grid.terrain
        self._step_type_ids = [TERRAIN_TYPES.index(name) for name in STEP_TERRAINS]
        self._stairs_up_id = TERRAIN_TYPES.index("stairs_up")
        if cfg.terrain_sampled and terrain is not None:
            terrain = terrain.sampled()
        self.ground = Ground(terrain, cfg.terrain_window_m, cfg.terrain_window_recenter_m)

        # --- the model and the batch ----------------------------------------------------------
        spec = load_robot_spec()
        self.ground.add_to_spec(spec)
        add_env_sensors(spec)
        model = compile_model(spec, "pd")
        if backend == "warp":  # the same batch on MuJoCo Warp (optional extra)
            from atros_wbc.sim.warp_backend import make_warp_sim

            self.sim = make_warp_sim(spec, model, self.ground, n, cfg.decimation, device)
        else:
            self.sim = BatchedSim(model, n, cfg.decimation, cfg.num_threads)
        self.ground.bind(self.sim.models)
        self.sensors = SensorLayout.from_model(model)
        self._nominal = NominalModel.from_model(model, self.ground.geom_ids(model))
        self._qpos_stand = standing_qpos(model)
        self._kd_nominal = cfg.motor_kd

        # --- buffers: the step path's in its namespace (on the device), the others on the host
        # (the native backend's are all NumPy: ``_dev`` and ``to_host`` pass them through)
        self._on_device = is_tensor(self.sim.qpos)
        zeros = lambda *shape, dtype=np.float64: self._dev(np.zeros(shape, dtype))  # noqa: E731
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self._array_device)
        self.commands = np.zeros((n, 3))
        self.command_progress = 0.0
        # command curriculum: tracking reward per second summed over the pooled episodes, and
        # their count (CommandConfig.curriculum_episodes)
        self._command_tally = np.zeros(2)
        self.actions = zeros(n, NUM_JOINTS)
        self.last_actions = zeros(n, NUM_JOINTS)
        self.last_last_actions = zeros(n, NUM_JOINTS)
        self.dq_prev = zeros(n, NUM_JOINTS)
        self.air_time = zeros(n, NUM_LEGS)  # s each wheel has been off the ground
        self.liftoff_xy = zeros(n, NUM_LEGS, 2)  # m, world: each wheel last on the ground
        self.spawn_xy = np.zeros((n, 2))
        self.push_velocity = np.zeros((n, 3))
        self._push_timer = np.zeros(n, dtype=np.int64)
        self._command_timer = np.zeros(n, dtype=np.int64)
        self.heading_target = np.zeros(n)  # rad, world yaw held by heading commands
        self.heading_mode = np.zeros(n, dtype=bool)  # the command holds heading_target
        cols = self.grid.config.num_cols if self.grid is not None else 1
        self.terrain_col = np.arange(n) % cols
        self.terrain_level = self.rng.integers(0, cfg.curriculum.max_init_level + 1, n)
        if self.grid is not None:
            self.terrain_level = np.minimum(self.terrain_level, self.grid.config.num_levels - 1)
        self.domain = Domain.nominal(n)
        self.history = zeros(n, cfg.observations.history_length, POLICY_DIM, dtype=np.float32)
        self._frame = zeros(n, POLICY_DIM)
        self._clean_frame = zeros(n, POLICY_DIM)
        self._critic_slices = term_slices(critic_terms(cfg.observations), POLICY_DIM)
        self._scan_points = height_scan_points(cfg.observations)
        self.episode_sums: dict[str, np.ndarray] = {
            name: zeros(n) for name, w in cfg.rewards.weights.items() if w != 0.0
        }
        self.fault_count = 0  # diverged environments reset since construction
        self._fresh = np.zeros(n, dtype=bool)  # envs whose history must be refilled
        self._riser_start = np.zeros(n, dtype=bool)  # episode began against a riser
        self._log: dict[str, float] = {}
        # the host buffers the step path reads, as it reads them (device copies on the Warp
        # backend, refreshed by _mirror; the arrays themselves on the native one)
        self._commands = self._dev(self.commands)
        self._push = self._dev(self.push_velocity)
        self.on_steps = np.zeros(n, dtype=bool)  # the env's tile is a step tile (STEP_TERRAINS)
        self._on_steps = self._dev(self.on_steps)
        self._domain, self._domain_changed = self.domain, True
        self._base_pos = self._base_quat = np.zeros((n, 0))  # host pose, from _read_state

        self._reset_envs(np.arange(n), first=True)
        self._read_state()
        self._start_strides(np.arange(n))
        self._compute_observations()

    # =========================================================================================
    # rsl-rl interface
    # =========================================================================================
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if self._on_device:
            action = actions.detach().to(self._array_device, torch.float64)
            action = action.clamp(-ACTION_CLIP, ACTION_CLIP)
        else:
            action = np.asarray(actions.detach().cpu(), dtype=float)
            action = np.clip(action, -ACTION_CLIP, ACTION_CLIP)
        xp = namespace(action)
        # a non-finite action is a fault of that environment, whatever its actuation delay: it
        # is reset this step and never reaches the motors, the observation or the reward
        bad_action = ~xp.all(xp.isfinite(action), axis=1)
        action = xp.where(bad_action[:, None], 0.0, action)
        if self.cfg.wheels_braked:
            action[:, constant(WHEEL_MASK, action)] = 0.0  # velocity target 0, brake gain
        self.last_last_actions[:] = self.last_actions
        self.last_actions[:] = self.actions
        self.actions[:] = action
        self.dq_prev[:] = self.sim.qvel[:, FLOATING_BASE_NV:]

        with section("batch_rest"):
            diverged = self.sim.step(action_to_ctrl(action), self._domain.delay) | bad_action
        self.episode_length_buf += 1
        with section("state"):
            self._read_state()
        with section("ground_windows"):
            self._follow_ground()

        st = self.state
        with section("terminations"):
            fallen = fell(st, self.cfg.termination) & ~diverged
        with section("rewards"):
            touchdown_air_time, touchdown_stride = advance_touchdowns(
                self.air_time, self.liftoff_xy, st, self.dt
            )
            inputs = reward_inputs(
                st,
                self._commands,
                self.actions,
                self.last_actions,
                self.last_last_actions,
                self.dq_prev,
                touchdown_air_time,
                touchdown_stride,
                fallen,
                self.dt,
                self._on_steps,
            )
            reward, terms = compute_rewards(inputs, self.cfg.rewards)
            reward = xp.where(diverged, 0.0, reward)
            for name, value in terms.items():
                self.episode_sums[name] += xp.where(diverged, 0.0, value)
            speed_error = xp.linalg.vector_norm(
                self._commands[:, :2] - st.base_lin_vel_b[:, :2], axis=1
            )
        fallen, diverged = to_host(fallen), to_host(diverged)  # the host's resets read them

        with section("terminations"):
            time_limit = to_host(self.episode_length_buf) >= self.max_episode_length
            out_of_bounds, reached_goal = self._out_of_bounds(), self._reached_goal()
            # a fault truncates the episode; it is not the policy's failure
            time_out = time_limit | out_of_bounds | reached_goal | diverged
            done = fallen | time_out
        self._log = {}
        if diverged.any():
            self.fault_count += int(diverged.sum())
        self._log["/faults/diverged_resets"] = float(self.fault_count)
        self._log["/tracking/lin_vel_error"] = float(to_host(speed_error).mean())
        done_ids = np.flatnonzero(done)
        if done_ids.size:
            self._log["/episode/fall_rate"] = float(fallen[done_ids].mean())
            with section("resets"):
                self._reset_envs(done_ids)
            with section("state"):
                self._read_state()
                self._start_strides(done_ids)
        with section("commands"):
            self._advance_timers()
        with section("observations"):
            self._compute_observations()
        extras = {
            "time_outs": torch.from_numpy(time_out & ~fallen).to(self.device),
            "log": dict(self._log),
            "terminal": {  # why each environment's episode ended this step (numpy masks)
                "fell": fallen,
                "reached_goal": reached_goal & ~fallen,
                "time_limit": time_limit & ~fallen,
                "out_of_bounds": out_of_bounds & ~fallen,
                "diverged": diverged,
            },
        }
        return (
            self._obs,
            _as_tensor(reward).to(self.device),
            torch.from_numpy(done).to(self.device),
            extras,
        )

    def close(self) -> None:
        self.sim.close()

    # --- checkpointing: everything needed to continue bit-identically -----------------------
    _BUFFERS = (
        "commands",
        "actions",
        "last_actions",
        "last_last_actions",
        "dq_prev",
        "air_time",
        "liftoff_xy",
        "spawn_xy",
        "push_velocity",
        "_push_timer",
        "_command_timer",
        "heading_target",
        "heading_mode",
        "terrain_level",
        "terrain_col",
        "history",
        "_fresh",
        "_riser_start",
        "_command_tally",
    )
    _MODEL_FIELDS = (
        "body_mass",
        "body_inertia",
        "body_ipos",
        "geom_friction",
        "geom_solref",
        "dof_frictionloss",
        "dof_damping",
        "dof_armature",
        "geom_size",
        "geom_rbound",
        "geom_aabb",
        "actuator_gainprm",
        "actuator_biasprm",
        "body_pos",
    )

    _SIM_ARRAYS = (
        "state",
        "warmstart",
        "prev_ctrl",
        "sensors",
        "substep_state",
        "substep_sensors",
    )

    def state_dict(self) -> dict:
        """The environment's complete mutable state (numpy arrays and the RNG state)."""
        sim = self.sim
        return {
            "num_envs": self.num_envs,
            "terrain_seed": self.cfg.seed,
            "rng": self.rng.bit_generator.state,
            "buffers": {name: np.array(to_host(getattr(self, name))) for name in self._BUFFERS},
            "episode_length": np.array(to_host(self.episode_length_buf)),
            "episode_sums": {k: np.array(to_host(v)) for k, v in self.episode_sums.items()},
            "domain": {k: v.copy() for k, v in vars(self.domain).items()},
            "command_progress": self.command_progress,
            "fault_count": self.fault_count,
            "sim": {name: np.array(to_host(getattr(sim, name))) for name in self._SIM_ARRAYS},
            "window_index": None if self.ground.is_plane else self.ground.window_index.copy(),
            "box_center": None if self.ground.is_plane else self.ground.box_center.copy(),
            "obs": {k: v.cpu().numpy().copy() for k, v in self._obs.items()},
            "models": {
                f: np.stack([getattr(m, f) for m in sim.models]) for f in self._MODEL_FIELDS
            },
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output (same configuration and number of environments)."""
        if state["num_envs"] != self.num_envs:
            raise ValueError(
                f"environment state is for {state['num_envs']} environments, this env has "
                f"{self.num_envs}"
            )
        self.rng.bit_generator.state = state["rng"]
        for name, value in state["buffers"].items():
            _assign(getattr(self, name), value)
        self.episode_length_buf[:] = torch.from_numpy(state["episode_length"])
        # per-episode reward sums (logging only): a fine-tune whose reward terms differ from the
        # checkpoint's keeps the sums of the terms both have and starts the others at zero
        for k, sums in self.episode_sums.items():
            _assign(sums, state["episode_sums"].get(k, 0.0))
        for k, v in state["domain"].items():
            getattr(self.domain, k)[...] = v
        self._domain_changed = True
        self.command_progress = state["command_progress"]
        self.fault_count = state["fault_count"]
        for k, v in state["sim"].items():
            _assign(getattr(self.sim, k), v)
        for f, values in state["models"].items():
            for model, value in zip(self.sim.models, values, strict=True):
                getattr(model, f)[...] = value
        self.sim.models_changed(np.arange(self.num_envs))
        # the constants MuJoCo derives from the masses (subtree masses, dof_M0, invweight0,
        # actuator_acc0, the inertial-frame bounding boxes), as randomize() left them
        scratch = mujoco.MjData(self.sim.models[0])
        for model in self.sim.models:
            mujoco.mj_setConst(model, scratch)
        if state["window_index"] is not None:
            ids = np.arange(self.num_envs)
            self.ground.recenter(ids, self.ground.window_center(state["window_index"]))
            if self.ground.num_slots:
                self.ground.recenter_boxes(ids, state["box_center"])
        self._find_steps(np.arange(self.num_envs))
        self._read_state()
        self._mirror()
        self._obs = TensorDict(
            {k: torch.from_numpy(v.copy()) for k, v in state["obs"].items()},
            batch_size=[self.num_envs],
            device=self.device,
        )

    def load_curriculum_state(self, state: dict) -> None:
        """Take only the curricula of :meth:`state_dict` output (terrain level and column per
        environment, command progress) from an environment on another grid of the same layout
        (levels x columns and the column types equal; tiles may differ, e.g. a new stair
        geometry), and restart every episode there: the robots of the saved state stood on the
        old tiles, so their simulator state is not taken."""
        if state["num_envs"] != self.num_envs:
            raise ValueError(
                f"environment state is for {state['num_envs']} environments, this env has "
                f"{self.num_envs}"
            )
        if self.grid is None:
            raise ValueError("curricula are handed over between terrain grids only")
        level, col = state["buffers"]["terrain_level"], state["buffers"]["terrain_col"]
        if level.max() >= self.grid.num_levels or col.max() >= self.grid.num_cols:
            raise ValueError(
                f"saved curricula reach level {level.max()} / column {col.max()}, this grid has "
                f"{self.grid.num_levels} levels x {self.grid.num_cols} columns"
            )
        self.terrain_level[...] = level
        self.terrain_col[...] = col
        self.command_progress = state["command_progress"]
        self._reset_envs(np.arange(self.num_envs), first=True)
        self._read_state()
        self._start_strides(np.arange(self.num_envs))
        self._compute_observations()

    # =========================================================================================
    # host <-> step path
    # =========================================================================================
    @property
    def _array_device(self) -> str:
        """The torch device of the step path's arrays (the CPU for the native backend)."""
        return str(self.sim.qpos.device) if is_tensor(self.sim.qpos) else "cpu"

    def _dev(self, host: np.ndarray):
        """A host array as the step path holds it: a copy on the device (Warp backend), the
        array itself (native backend)."""
        return like(host, self.sim.qpos)

    def _mirror(self) -> None:
        """Refresh the step path's copies of the host buffers it reads (commands, the last
        push; the randomized domain when a reset or a restore changed it): a few small copies
        per policy step on the Warp backend, nothing on the native one."""
        if not self._on_device:
            return
        self._commands.copy_(torch.from_numpy(self.commands))
        self._push.copy_(torch.from_numpy(self.push_velocity))
        self._on_steps.copy_(torch.from_numpy(self.on_steps))
        if self._domain_changed:
            self._domain = Domain(**{k: self._dev(v) for k, v in vars(self.domain).items()})
            self._domain_changed = False

    # =========================================================================================
    # state, terminations
    # =========================================================================================
    def _read_state(self) -> None:
        """Derive the robot state of every env from the batch's state and sensor rows (on the
        batch's device), and the base pose the host reads (``_base_pos``, ``_base_quat``)."""
        sim = self.sim
        self.state = SimState.from_arrays(
            sim.qpos,
            sim.qvel,
            sim.sensors,
            sim.substep_sensors,
            sim.substep_qvel,
            self.sensors,
            self.ground,
        )
        self._base_pos = to_host(self.state.base_pos)
        self._base_quat = to_host(self.state.base_quat)

    def _start_strides(self, env_ids: np.ndarray) -> None:
        """The restarted robots' wheels count their next strides from where they stand now
        (after the reset's state read)."""
        ids = torch.from_numpy(env_ids).to(self._array_device) if self._on_device else env_ids
        self.liftoff_xy[ids] = self.state.wheel_pos[ids, :, :2]

    def _follow_ground(self) -> None:
        """Move the ground windows after the robots; tell the batch whose models changed."""
        moved = self.ground.follow(self._base_pos[:, :2])
        if moved.size:
            self.sim.models_changed(moved, WINDOW_FIELDS)

    def _out_of_bounds(self) -> np.ndarray:
        if self.ground.is_plane:
            return np.zeros(self.num_envs, dtype=bool)
        x0, x1, y0, y1 = self.ground.terrain.extent
        margin = 1.0
        x, y = self._base_pos[:, 0], self._base_pos[:, 1]
        return (x < x0 + margin) | (x > x1 - margin) | (y < y0 + margin) | (y > y1 - margin)

    def _reached_goal(self) -> np.ndarray:
        if self.scenario is None:
            return np.zeros(self.num_envs, dtype=bool)
        return self._base_pos[:, 0] >= self.scenario.goal_x

    # =========================================================================================
    # observations
    # =========================================================================================
    def _compute_observations(self) -> None:
        self._mirror()
        cfg, st = self.cfg.observations, self.state
        args = (self._commands, st.base_ang_vel_b, st.gravity_b, st.q, st.dq, self.actions)
        # the "previous action" of the next decision is the action just applied
        policy_frame(self._frame, *args, cfg, self.rng if cfg.noise else None)
        policy_frame(self._clean_frame, *args, cfg, None)
        if self._on_device:  # (torch refuses overlapping in-place copies)
            self.history[:, :-1] = self.history[:, 1:].clone()
        else:
            self.history[:, :-1] = self.history[:, 1:]
        self.history[:, -1] = self._frame
        if self._fresh.any():  # the first frame of an episode fills the whole history
            fresh = self._dev(self._fresh)
            first = self._frame[fresh, None, :]
            self.history[fresh] = first.to(self.history.dtype) if self._on_device else first
            self._fresh[:] = False
        scan = height_scan(st, self.ground, self._scan_points, self.cfg.rewards.base_height_target)
        critic = critic_observation(
            self._clean_frame,
            st,
            self._domain,
            self._push,
            scan,
            cfg,
            self._critic_slices,
            self.cfg.physics_dt,
        )
        history = self.history.reshape(self.num_envs, -1)
        self._obs = TensorDict(
            {
                "policy": _as_tensor(self._frame),
                "history": history.clone() if self._on_device else torch.from_numpy(history.copy()),
                "critic": _as_tensor(critic),
                "velocity_target": _as_tensor(st.base_lin_vel_b),
            },
            batch_size=[self.num_envs],
            device=self.device,
        )

    # =========================================================================================
    # commands, pushes
    # =========================================================================================
    def _command_ranges(self) -> np.ndarray:
        c = self.cfg.commands
        start, end = np.asarray(c.initial_ranges), np.asarray(c.final_ranges)
        return start + self.command_progress * (end - start)

    def _resample_commands(self, env_ids: np.ndarray) -> None:
        if self.scenario is not None or env_ids.size == 0:
            return
        ranges = self._command_ranges()
        cmd = self.rng.uniform(ranges[:, 0], ranges[:, 1], size=(env_ids.size, 3))
        c = self.cfg.commands
        standing = self.rng.random(env_ids.size) < c.standing_fraction
        cmd[standing] = 0.0
        self.commands[env_ids] = cmd
        self.heading_mode[env_ids] = False  # a stair command before held one (heading_fraction 0)
        if c.heading_fraction > 0.0:
            heading = (self.rng.random(env_ids.size) < c.heading_fraction) & ~standing
            self.heading_mode[env_ids] = heading
            self.heading_target[env_ids] = self.rng.uniform(-np.pi, np.pi, env_ids.size)
        moving = env_ids[~standing]
        spin = sideways = np.zeros(moving.size, dtype=bool)
        shares = (
            c.spin_fraction,
            c.lateral_fraction,
            c.drive_fraction,
            c.straight_fraction,
            c.turn_drive_fraction,
        )
        if any(share > 0.0 for share in shares):
            # one draw splits the moving commands: [0, spin) turn in place, then sideways, then
            # driving with no sideways part, then driving straight, then turning while driving
            draw = self.rng.random(moving.size)
            edges = np.cumsum(shares)
            spin = draw < edges[0]
            sideways = ~spin & (draw < edges[1])
            if c.drive_fraction > 0.0:
                drive = (draw >= edges[1]) & (draw < edges[2])
                self.commands[moving[drive], 1] = 0.0
            if c.straight_fraction > 0.0:
                straight = moving[(draw >= edges[2]) & (draw < edges[3])]
                self.commands[straight, 1:] = 0.0
                self.heading_mode[straight] = False
            if c.turn_drive_fraction > 0.0:
                turning = moving[(draw >= edges[3]) & (draw < edges[4])]
                self._turn_drive_commands(turning, ranges)
        if c.spin_fraction > 0.0:
            self._single_axis_commands(moving[spin], 2, c.spin_min_rate, ranges[2])
        if c.lateral_fraction > 0.0:
            self._single_axis_commands(moving[sideways], 1, c.lateral_min_speed, ranges[1])
        if c.stair_speed is not None and self.grid is not None:
            self._stair_commands(moving[~spin])
        period = round(c.resample_interval_s / self.dt)
        self._command_timer[env_ids] = period

    def _single_axis_commands(
        self, env_ids: np.ndarray, axis: int, low: float, axis_range: np.ndarray
    ) -> None:
        """Commands of ``env_ids`` along one axis only (0: vx, 1: vy [m/s], 2: yaw rate
        [rad/s]): its magnitude uniform in [``low``, the range's bound], a random sign, no
        heading."""
        value = self._signed_magnitudes(env_ids.size, low, axis_range)
        self.commands[env_ids] = 0.0
        self.commands[env_ids, axis] = value
        self.heading_mode[env_ids] = False

    def _signed_magnitudes(self, n: int, low: float, axis_range: np.ndarray) -> np.ndarray:
        """``n`` values of magnitude uniform in [``low``, the range's bound], random signs."""
        bound = max(float(np.abs(axis_range).max()), low)
        value = self.rng.uniform(low, bound, n)
        return np.where(self.rng.random(n) < 0.5, -1.0, 1.0) * value

    def _turn_drive_commands(self, env_ids: np.ndarray, ranges: np.ndarray) -> None:
        """Turns while driving for ``env_ids``: ``|vx|`` uniform in [``turn_drive_min_speed``,
        the vx range's bound] [m/s], ``|yaw rate|`` in [``spin_min_rate``, the yaw range's
        bound] [rad/s], random signs, no ``vy``, no heading."""
        c = self.cfg.commands
        self._single_axis_commands(env_ids, 0, c.turn_drive_min_speed, ranges[0])
        self.commands[env_ids, 2] = self._signed_magnitudes(
            env_ids.size, c.spin_min_rate, ranges[2]
        )

    def _stair_commands(self, env_ids: np.ndarray) -> None:
        """Commands of the moving environments ``env_ids`` on step tiles (``STEP_TERRAINS``):
        ``|vx|`` in ``CommandConfig.stair_speed`` forwards or backwards, no ``vy``, a heading
        square to the risers (the tiles' flights run along the world axes)."""
        ids = env_ids[self._step_tiles(env_ids)]
        if ids.size == 0:
            return
        c = self.cfg.commands
        speed = self.rng.uniform(*c.stair_speed, ids.size)
        # forwards when the draw is >= 1 - share (at share 0.5: the mapping of every run so far)
        sign = np.where(self.rng.random(ids.size) >= 1.0 - c.stair_forward_share, 1.0, -1.0)
        self.commands[ids, :2] = np.stack([sign * speed, np.zeros(ids.size)], axis=1)
        self.heading_mode[ids] = True
        side = self.rng.integers(0, 4, ids.size) * (np.pi / 2)
        noise = self.rng.uniform(-c.stair_heading_noise, c.stair_heading_noise, ids.size)
        self.heading_target[ids] = np.angle(np.exp(1j * (side + noise)))

    def _steer_headings(self) -> None:
        """Yaw-rate commands of the heading-mode environments, from their current yaw."""
        ids = np.flatnonzero(self.heading_mode)
        if ids.size:
            yaw = yaw_of(self._base_quat[ids])
            limit = float(np.abs(self._command_ranges()[2]).max())
            self.commands[ids, 2] = heading_rate(self.heading_target[ids], yaw, limit)

    def _advance_timers(self) -> None:
        if self.scenario is not None:
            t = to_host(self.episode_length_buf) * self.dt
            self.commands[:] = self.scenario.command(t, yaw_of(self._base_quat))
        else:
            self._command_timer -= 1
            self._resample_commands(np.flatnonzero(self._command_timer <= 0))
            self._steer_headings()
        r = self.cfg.randomization
        period = round(r.push_interval_s / self.dt)
        # the critic sees a push for 1 s after it happened
        self.push_velocity[self._push_timer < period - round(1.0 / self.dt)] = 0.0
        if not r.enabled or r.push_velocity <= 0:
            return
        self._push_timer -= 1
        ids = np.flatnonzero(self._push_timer <= 0)
        if ids.size:
            push = np.zeros((ids.size, 3))
            push[:, :2] = self.rng.uniform(-r.push_velocity, r.push_velocity, (ids.size, 2))
            self.sim.qvel[ids, :3] += self._dev(push)
            self.push_velocity[ids] = push
            self._push_timer[ids] = period

    # =========================================================================================
    # resets: curriculum, randomization, initial state
    # =========================================================================================
    def _reset_envs(self, env_ids: np.ndarray, first: bool = False) -> None:
        if not first:
            self._log_episodes(env_ids)
            self._update_curriculum(env_ids)
        self._find_steps(env_ids)
        k = env_ids.size
        r = self.cfg.randomization
        with section("randomization"):
            self._randomize(env_ids)
        # initial state
        qpos = np.tile(self._qpos_stand, (k, 1))
        qvel = np.zeros((k, self.sim.nv))
        xy, yaw = self._spawn_pose(env_ids)
        # evaluation scenarios start standing still (as compare.py's episodes); training rough
        course = self.scenario is not None
        joint_noise = START_OFFSET_RAD if course else r.init_joint_offset if r.enabled else 0.0
        joints = DEFAULT_JOINT_POS + self.rng.uniform(-joint_noise, joint_noise, (k, NUM_JOINTS))
        legs = ~WHEEL_MASK
        joints[:, legs] = np.clip(joints[:, legs], JOINT_RANGE[legs, 0], JOINT_RANGE[legs, 1])
        qpos[:, 7:] = joints
        tilt = r.init_roll_pitch if r.enabled and not course else 0.0
        roll, pitch = self.rng.uniform(-tilt, tilt, (2, k))
        qpos[:, 3:7] = _quat_from_rpy(roll, pitch, yaw)
        qpos[:, 0:2] = xy
        footprint = self.ground.height_at(
            xy[:, :1] + np.array([[-0.35, 0.35, -0.35, 0.35, 0.0]]),
            xy[:, 1:] + np.array([[-0.25, -0.25, 0.25, 0.25, 0.0]]),
        )
        qpos[:, 2] = footprint.max(axis=1) + self._qpos_stand[2] + 0.02
        vel = r.init_base_velocity if r.enabled and not course else 0.0
        qvel[:, 0:6] = self.rng.uniform(-vel, vel, (k, 6))
        with section("ground_windows"):
            self.ground.recenter(env_ids, xy)
        self.sim.prev_ctrl[env_ids] = self._dev(action_to_ctrl(np.zeros(NUM_JOINTS)))
        self.sim.set_state(env_ids, qpos, qvel)
        self.spawn_xy[env_ids] = xy
        # bookkeeping
        self.episode_length_buf[torch.from_numpy(env_ids).to(self._array_device)] = 0
        for a in (self.actions, self.last_actions, self.last_last_actions, self.dq_prev):
            a[env_ids] = 0.0
        self.dq_prev[env_ids] = self._dev(qvel[:, FLOATING_BASE_NV:])
        self.air_time[env_ids] = 0.0
        for sums in self.episode_sums.values():
            sums[env_ids] = 0.0
        self.push_velocity[env_ids] = 0.0
        self._push_timer[env_ids] = self.rng.integers(
            1, max(2, round(r.push_interval_s / self.dt)), k
        )
        if self.scenario is not None:
            self.commands[env_ids] = self.scenario.command(np.zeros(k))
        else:
            with section("commands"):
                self._resample_commands(env_ids)
        self._riser_start[env_ids] = False
        if self.cfg.curriculum.riser_start_share > 0.0 and self.grid is not None:
            self._start_at_risers(env_ids, qpos)  # (a plane has no risers)
        self._fresh[env_ids] = True

    def _start_at_risers(self, env_ids: np.ndarray, qpos: np.ndarray) -> None:
        """Re-pose ``CurriculumConfig.riser_start_share`` of the just reset ``env_ids`` that
        stand on ``stairs_up`` tiles with a moving stair command: at rest, square to the risers
        of their heading's flight, the trailing pair's tyres 1 cm before one of its risers (the
        top riser in half of them, otherwise one drawn uniformly), the leading pair on the level
        above and the trunk pitched to the wheels' ground heights. ``qpos``: the rows that
        :meth:`_reset_envs` set for ``env_ids`` (their joint angles are kept)."""
        types = self.grid.tile_types[self.terrain_level[env_ids], self.terrain_col[env_ids]]
        moving = self.heading_mode[env_ids] & (np.abs(self.commands[env_ids, 0]) > 0.0)
        candidate = (types == self._stairs_up_id) & moving
        chosen = candidate & (self.rng.random(env_ids.size) < self.cfg.curriculum.riser_start_share)
        rows = np.flatnonzero(chosen)
        if rows.size == 0:
            return
        ids = env_ids[rows]
        k = ids.size
        forward = self.commands[ids, 0] > 0.0
        side = np.round(self.heading_target[ids] / (np.pi / 2)) * (np.pi / 2)
        travel = np.where(forward, 1.0, -1.0)[:, None] * np.stack([np.cos(side), np.sin(side)], 1)
        normal = np.stack([-travel[:, 1], travel[:, 0]], axis=1)
        # the flight along the travel direction from the tile centre (stairs_up climbs outward)
        centre = self.grid.tile_origins[self.terrain_level[ids], self.terrain_col[ids], :2]
        ds = 0.01  # m, ray sample spacing
        s = np.arange(0.0, self.grid.config.tile_size / 2, ds)
        lateral = self.rng.uniform(-0.2, 0.2, k)
        start = centre + lateral[:, None] * normal
        ray = start[:, None] + s[None, :, None] * travel[:, None]
        heights = self.ground.height_at(ray[..., 0], ray[..., 1])
        difficulty = self.grid.config.difficulties[self.terrain_level[ids]]
        riser = stair_riser(difficulty, self.grid.config)  # (k,) m
        jumps = np.diff(heights, axis=1) > 0.5 * riser[:, None]
        top = self.rng.random(k) < 0.5
        pick = self.rng.random(k)
        keep = np.zeros(k, dtype=bool)
        riser_s = np.zeros(k)
        for i in range(k):  # a few environments per reset
            found = np.flatnonzero(jumps[i])
            if found.size == 0:
                continue
            j = found[-1] if top[i] else found[min(int(pick[i] * found.size), found.size - 1)]
            riser_s[i], keep[i] = s[j] + ds / 2, True
        if not keep.any():
            return
        ids, rows, k = ids[keep], rows[keep], int(keep.sum())
        travel, riser_s, forward, start = travel[keep], riser_s[keep], forward[keep], start[keep]
        yaw = side[keep]  # square to the risers (the heading target keeps its noise)
        # the legs between the standing pose and the stretched one of the stalls seen
        pose = qpos[rows].copy()
        stretch = self.rng.uniform(0.0, 1.0, (k, 1))
        legs = ~WHEEL_MASK
        pose[:, 7:][:, legs] += stretch * RISER_STALL_OFFSET[legs]
        pose[:, 7:][:, legs] = np.clip(
            pose[:, 7:][:, legs], JOINT_RANGE[legs, 0], JOINT_RANGE[legs, 1]
        )
        wheels = wheel_positions_base(pose[:, 7:])  # (k, 4, 3) m, base frame
        # the trunk pitched to the wheels' ground heights, the base placed so that the trailing
        # centres lie a tyre radius and 1 cm before the riser: a fixed point in a few passes
        sign = np.where(forward, 1.0, -1.0)
        heading = sign[:, None] * travel  # the trunk's forward axis (square to the risers)
        left = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
        trailing = np.where(forward[:, None], ~FRONT_LEGS, FRONT_LEGS)
        tyre = np.linspace(-WHEEL_RADIUS, WHEEL_RADIUS, 5)  # m, along the tyre's length

        def place(pitch: np.ndarray) -> tuple[np.ndarray, ...]:
            """Base xy, wheel centre heights above the base, ground under the tyres, and the
            pitch [rad, nose up] those grounds ask for, with the trunk at ``pitch``."""
            cp, sp = np.cos(pitch)[:, None], np.sin(pitch)[:, None]
            ahead = wheels[..., 0] * cp - wheels[..., 2] * sp  # (k, 4) m, ahead of the base
            above = wheels[..., 0] * sp + wheels[..., 2] * cp  # (k, 4) m, above the base
            trail = np.where(trailing, ahead * sign[:, None], 0.0).sum(axis=1) / 2  # m, < 0
            xy = start + (riser_s - WHEEL_RADIUS - 0.01 - trail)[:, None] * travel
            centres = (
                xy[:, None]
                + ahead[..., None] * heading[:, None]
                + wheels[..., 1, None] * left[:, None]
            )
            # the highest ground under each tyre's length, so that no tyre starts inside a step
            points = centres[:, :, None] + tyre[:, None] * travel[:, None, None]
            ground = self.ground.height_at(points[..., 0], points[..., 1]).max(axis=2)
            rise = ground[:, FRONT_LEGS].mean(axis=1) - ground[:, ~FRONT_LEGS].mean(axis=1)
            run = ahead[:, FRONT_LEGS].mean(axis=1) - ahead[:, ~FRONT_LEGS].mean(axis=1)
            return xy, above, ground, np.arctan2(rise, run)

        pitch = np.zeros(k)
        for _ in range(3):
            pitch = place(pitch)[3]
        xy, above, ground, _ = place(pitch)
        pose[:, 0:2] = xy
        pose[:, 2] = np.max(ground + WHEEL_RADIUS - above, axis=1) + 0.02
        pose[:, 3:7] = _quat_from_rpy(np.zeros(k), -pitch, yaw)
        self.sim.set_state(ids, pose, np.zeros((k, self.sim.nv)))
        self.ground.recenter(ids, xy)
        self.spawn_xy[ids] = xy
        self.dq_prev[ids] = 0.0
        self._riser_start[ids] = True

    def _spawn_pose(self, env_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = env_ids.size
        if self.scenario is not None:
            xy = np.tile(np.asarray(self.scenario.start_xy, dtype=float), (k, 1))
            noise = self.rng.uniform(-START_OFFSET_RAD, START_OFFSET_RAD, k)
            return xy, self.scenario.start_yaw + noise
        yaw = self.rng.uniform(-np.pi, np.pi, k)
        if self.grid is None:
            return np.zeros((k, 2)), yaw
        origin = self.grid.tile_origins[self.terrain_level[env_ids], self.terrain_col[env_ids]]
        return origin[:, :2] + self.rng.uniform(-1.0, 1.0, (k, 2)), yaw

    def _update_curriculum(self, env_ids: np.ndarray) -> None:
        if self.grid is None or not self.cfg.curriculum.enabled:
            return
        distance = np.linalg.norm(self._base_pos[env_ids, :2] - self.spawn_xy[env_ids], axis=1)
        promote = self.cfg.curriculum.promote_distance
        if promote is None:
            promote = self.grid.config.tile_size / 2
        commanded = np.linalg.norm(self.commands[env_ids, :2], axis=1) * self.cfg.episode_length_s
        up = distance > promote
        down = (distance < 0.5 * commanded) & ~up
        # an episode begun against a riser measures one riser, not the tile
        up &= ~self._riser_start[env_ids]
        down &= ~self._riser_start[env_ids]
        level = self.terrain_level[env_ids] + up.astype(int) - down.astype(int)
        top = self.grid.config.num_levels
        solved = level >= top
        level[solved] = self.rng.integers(0, top, int(solved.sum()))
        self.terrain_level[env_ids] = np.clip(level, 0, top - 1)
        # command curriculum: widen the ranges once tracking is good
        c = self.cfg.commands
        weight = self.cfg.rewards.weights.get("tracking_lin_vel", 0.0)
        if c.curriculum and weight > 0 and "tracking_lin_vel" in self.episode_sums:
            moving = np.linalg.norm(self.commands[env_ids, :2], axis=1) > 0.0
            sums = to_host(self.episode_sums["tracking_lin_vel"][env_ids])[moving]
            self._command_tally += (sums.sum() / self.cfg.episode_length_s, sums.size)
            total, count = self._command_tally
            if count >= max(1.0, c.curriculum_episodes * self.num_envs):
                if total / count > c.curriculum_threshold * weight:
                    self.command_progress = min(1.0, self.command_progress + c.curriculum_step)
                self._command_tally[:] = 0.0

    def _log_episodes(self, env_ids: np.ndarray) -> None:
        for name, sums in self.episode_sums.items():
            self._log[f"/episode_reward/{name}"] = float(
                to_host(sums[env_ids]).mean() / self.cfg.episode_length_s
            )
        self._log["/curriculum/terrain_level"] = float(self.terrain_level.mean())
        self._log["/curriculum/command_progress"] = self.command_progress

    def _randomize(self, env_ids: np.ndarray) -> None:
        self._domain_changed = True
        randomize(
            [self.sim.models[i] for i in env_ids],
            env_ids,
            self._terrain_types(env_ids),
            self.domain,
            self._nominal,
            self.cfg.randomization,
            self.rng,
            kd=self._kd_nominal,
        )

    def _find_steps(self, env_ids: np.ndarray) -> None:
        """``on_steps`` of ``env_ids`` from their tiles (after a curriculum move or a restore)."""
        self.on_steps[env_ids] = self._step_tiles(env_ids)

    def _step_tiles(self, env_ids: np.ndarray) -> np.ndarray:
        """``(k,)`` whether each of ``env_ids`` stands on a step tile (``STEP_TERRAINS``): its
        grid cell's type, the scenario's terrain type, or none on a plane."""
        if self.scenario is not None or self.grid is None:
            kind = self.scenario.terrain_type if self.scenario is not None else "flat"
            return np.full(env_ids.size, kind in STEP_TERRAINS)
        types = self.grid.tile_types[self.terrain_level[env_ids], self.terrain_col[env_ids]]
        return np.isin(types, self._step_type_ids)

    def _terrain_types(self, env_ids: np.ndarray) -> list[str]:
        if self.scenario is not None:
            return [self.scenario.terrain_type] * env_ids.size
        if self.grid is None:
            return ["flat"] * env_ids.size
        idx = self.grid.tile_types[self.terrain_level[env_ids], self.terrain_col[env_ids]]
        return [TERRAIN_TYPES[i] for i in idx]


def fell(state: SimState, t: TerminationConfig) -> np.ndarray:
    """``(N,)`` falls: trunk tilted past the limit, too low, trunk on the ground, or a joint
    spinning beyond any physical speed."""
    xp = namespace(state.q)
    tilted = -state.gravity_b[:, 2] < np.cos(np.radians(t.max_tilt_deg))
    low = state.base_height < t.min_base_height
    trunk = state.collisions[:, 0] if t.base_contact else xp.zeros_like(low)
    spinning = xp.max(xp.abs(state.dq), axis=1) > t.max_joint_velocity
    return tilted | low | trunk | spinning


def advance_touchdowns(
    air_time: np.ndarray, liftoff_xy: np.ndarray, state: SimState, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the wheels' air timers ``(N, 4)`` and last ground positions ``(N, 4, 2)`` in
    place by one policy period ``dt`` [s] to ``state``; returns the reward inputs
    ``touchdown_air_time`` and ``touchdown_stride`` of the wheels that touched down
    (:func:`~atros_wbc.sim.rewards.advance_air_time`,
    :func:`~atros_wbc.sim.rewards.advance_liftoff`)."""
    air = advance_air_time(air_time, state.wheel_contact, dt)
    stride = advance_liftoff(
        liftoff_xy,
        state.wheel_pos[..., :2],
        state.wheel_contact,
        air > 0.0,
        yaw_of(state.base_quat),
    )
    return air, stride


def reward_inputs(
    state: SimState,
    commands: np.ndarray,
    actions: np.ndarray,
    last_actions: np.ndarray,
    last_last_actions: np.ndarray,
    dq_prev: np.ndarray,
    touchdown_air_time: np.ndarray,
    touchdown_stride: np.ndarray,
    terminated: np.ndarray,
    dt: float,
    on_steps: np.ndarray | None = None,
) -> RewardInputs:
    """Assemble the reward terms' inputs from the state and the env's buffers (``on_steps``:
    ``(N,)`` the envs on step tiles, None: none)."""
    return RewardInputs(
        command=commands,
        base_lin_vel_b=state.base_lin_vel_b,
        base_ang_vel_b=state.base_ang_vel_b,
        projected_gravity=state.gravity_b,
        base_height=state.base_height,
        q=state.q,
        dq=state.dq,
        dq_prev=dq_prev,
        tau=state.tau,
        mech_power=state.mech_power,
        elec_power=state.elec_power,
        action=actions,
        last_action=last_actions,
        last_last_action=last_last_actions,
        wheel_contact=state.wheel_contact,
        wheel_vel=state.wheel_vel,
        wheel_axle=state.wheel_axle,
        wheel_clearance=state.wheel_clearance,
        wheel_force_w=state.wheel_force_w,
        wheel_riser=state.wheel_riser,
        wheel_spread=wheel_spread(state),
        touchdown_air_time=touchdown_air_time,
        touchdown_stride=touchdown_stride,
        collisions=state.collisions[:, 1:],
        terminated=terminated,
        dt=dt,
        on_steps=on_steps,
    )


def wheel_spread(state: SimState) -> np.ndarray:
    """``(N,)`` m: the front pair's wheel centres ahead of the rear pair's, along the trunk's
    heading (its yaw) in the horizontal plane."""
    xp = namespace(state.wheel_pos)
    yaw = yaw_of(state.base_quat)
    front, rear = constant(FRONT_LEGS, yaw), constant(REAR_LEGS, yaw)
    pairs = xp.mean(state.wheel_pos[:, front, :2], axis=1) - xp.mean(
        state.wheel_pos[:, rear, :2], axis=1
    )
    return pairs[:, 0] * xp.cos(yaw) + pairs[:, 1] * xp.sin(yaw)


def _as_tensor(values) -> torch.Tensor:
    """A step-path array as the float32 tensor rsl-rl reads (on its device)."""
    if is_tensor(values):
        return values.to(torch.float32)
    return torch.from_numpy(values.astype(np.float32, copy=False))


def _assign(target, value: np.ndarray) -> None:
    """Write the host array ``value`` into the step-path array ``target`` in place."""
    if is_tensor(target):
        target.copy_(torch.as_tensor(value))
    else:
        target[...] = value


def _quat_from_rpy(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Quaternions ``(k, 4)`` w, x, y, z from ZYX Euler angles [rad]."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


__all__ = ["Go2WEnv", "fell", "reward_inputs"]
