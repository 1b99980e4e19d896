"""Simulator throughput, measured side by side in one process (``experiments/benchmark.py sim``).

(a) physics limit: ``mujoco.rollout`` of the environment's own models and terrain windows with
    the same decimation and constant controls (state fed back, nothing else);
(b) the full environment step (observations, rewards, resets, randomization) with the same
    constant controls, so the physics work equals (a) and b/a isolates the environment's cost;
(c) the baseline a user would otherwise write: a Gymnasium-style single environment per robot
    (:mod:`atros_wbc.sim.reference_env`), same models and controls, thread-matched: split over
    as many worker processes as (a) and (b) have threads (:class:`ShardedVectorEnv`, the design
    of Gymnasium's ``AsyncVectorEnv``; Python threads would serialize on the GIL), and beside it
    (c1) the same environments in one synchronous vector on one thread;

and where one physics step's time goes (:func:`physics_breakdown`, MuJoCo's own timers). (a) and
(b) step the physics on ``num_threads`` threads (``mujoco.rollout``); the rest of (b) runs on
the calling thread (torch and numpy, one thread).
"""

from __future__ import annotations

import itertools
import multiprocessing
import resource
import time
from multiprocessing.connection import Connection

import mujoco
import numpy as np
import torch

from atros_wbc.arrays import is_tensor
from atros_wbc.robot.actuation import action_to_ctrl
from atros_wbc.robot.constants import NUM_JOINTS
from atros_wbc.robot.views import base_pos
from atros_wbc.sim import make_env
from atros_wbc.sim.env import Go2WEnv
from atros_wbc.sim.ground import WINDOW_FIELDS
from atros_wbc.sim.reference_env import SyncVectorEnv


def _rate(fn, steps: int, num_envs: int) -> float:
    """Env-steps per second of ``fn`` called ``steps`` times (best of three thirds)."""
    chunk = max(1, steps // 3)
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(chunk):
            fn()
        best = min(best, (time.perf_counter() - start) / chunk)
    return num_envs / best


def _shard_worker(conn: Connection, vector: SyncVectorEnv) -> None:
    """A :class:`ShardedVectorEnv` worker: step ``vector`` with each action batch received,
    send the result back; ``None`` ends it. An error is sent back as its text."""
    while True:
        actions = conn.recv()
        if actions is None:
            break
        try:
            conn.send(vector.step(actions))
        except Exception as exc:  # reported to the parent, which raises it
            conn.send(f"{type(exc).__name__}: {exc}")
    conn.close()


class ShardedVectorEnv:
    """The environments of a :class:`SyncVectorEnv` in ``workers`` contiguous shards, each in
    its own forked process, stepped together (one round trip of the actions and results through
    a pipe per shard and step, as Gymnasium's ``AsyncVectorEnv``). ``step`` returns what
    :meth:`SyncVectorEnv.step` returns, in the same environment order. Linux (``fork``: the
    workers inherit the environments, models included, without pickling)."""

    def __init__(self, vector: SyncVectorEnv, workers: int) -> None:
        n = len(vector.envs)
        if not 1 <= workers <= n:
            raise ValueError(f"workers must be in [1, {n}] (one environment each), got {workers}")
        context = multiprocessing.get_context("fork")
        bounds = np.linspace(0, n, workers + 1).round().astype(int)
        self.shards = list(itertools.pairwise(bounds.tolist()))
        self._conns: list[Connection] = []
        self._procs: list[multiprocessing.process.BaseProcess] = []
        for lo, hi in self.shards:
            parent, child = context.Pipe()
            proc = context.Process(
                target=_shard_worker, args=(child, SyncVectorEnv(vector.envs[lo:hi])), daemon=True
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        for conn, (lo, hi) in zip(self._conns, self.shards, strict=True):
            conn.send(actions[lo:hi])
        results = [conn.recv() for conn in self._conns]
        errors = [r for r in results if isinstance(r, str)]
        if errors:
            raise RuntimeError(f"a ShardedVectorEnv worker failed: {errors[0]}")
        obs = {key: np.concatenate([r[0][key] for r in results]) for key in results[0][0]}
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        return obs, rewards, dones

    def close(self) -> None:
        """End the workers (idempotent)."""
        for conn in self._conns:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            conn.close()
        for proc in self._procs:
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        self._conns, self._procs = [], []


def benchmark_sim(
    num_envs: int = 1024,
    steps: int = 60,
    reference_steps: int = 6,
    terrain: str = "curriculum",
    num_threads: int = 2,
    seed: int = 0,
) -> dict[str, float]:
    """Env-steps/s of (a), (b), (c), (c1) and the ratios ``b_over_a``, ``b_over_c`` (the
    thread-matched baseline) and ``b_over_c1`` (the single-threaded one); see the module
    docstring. ``steps`` / ``reference_steps``: calls timed for (a), (b) / for (c), (c1) (the
    best third of them counts). Also the process's peak resident memory once the ``num_envs``
    environments are built and stepped (MB; the process's imports included)."""
    torch.set_num_threads(1)
    env = make_env(
        num_envs,
        terrain=terrain,
        seed=seed,
        num_threads=num_threads,
        randomization={"push_velocity": 0.0},
    )
    zeros = torch.zeros(num_envs, NUM_JOINTS)
    for _ in range(5):  # settle onto the ground
        env.step(zeros)
    sim = env.sim
    ctrl = np.tile(action_to_ctrl(np.zeros(NUM_JOINTS)), (num_envs, 1))
    no_delay = np.zeros(num_envs, dtype=np.int64)
    saved = sim.state.copy()

    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kB
    physics = _rate(lambda: sim.step(ctrl, no_delay), steps, num_envs)
    sim.state[:] = saved
    environment = _rate(lambda: env.step(zeros), steps, num_envs)
    breakdown = physics_breakdown(env, ctrl)
    vector = SyncVectorEnv.like(env)
    zero_actions = np.zeros((num_envs, NUM_JOINTS))
    single = _rate(lambda: vector.step(zero_actions), reference_steps, num_envs)
    env.close()
    workers = min(num_threads, num_envs)
    if workers > 1:
        sharded = ShardedVectorEnv(vector, workers)
        try:
            reference = _rate(lambda: sharded.step(zero_actions), reference_steps, num_envs)
        finally:
            sharded.close()
    else:  # one thread: the single-threaded vector is the thread-matched one
        reference = single
    return {
        "num_envs": num_envs,
        "threads": num_threads,
        "c_workers": workers,
        "a_physics_steps_per_s": physics,
        "b_env_steps_per_s": environment,
        "c_reference_steps_per_s": reference,
        "c1_reference_1_thread_steps_per_s": single,
        "b_over_a": environment / physics,
        "b_over_c": environment / reference,
        "b_over_c1": environment / single,
        "peak_rss_mb_after_build": peak_rss_mb,
        **breakdown,
    }


def physics_breakdown(
    env: Go2WEnv, ctrl: np.ndarray, samples: int = 8, steps: int = 200
) -> dict[str, float]:
    """Mean wall time of one ``mj_step`` [us] and the shares of it spent in collision detection
    (narrow phase: geom pairs, e.g. a tyre against the height field) and in the constraint
    solver, from MuJoCo's timers on copies of the first ``samples`` environments (their
    models, terrain windows and current states) stepped single-threaded with ``ctrl (N, nu)``.
    """
    timers = mujoco.mjtTimer
    keys = {
        "step": timers.mjTIMER_STEP,
        "narrow": timers.mjTIMER_COL_NARROW,
        "solver": timers.mjTIMER_CONSTRAINT,
    }
    total = dict.fromkeys(keys, 0.0)
    samples = min(samples, env.num_envs)
    for e in range(samples):
        model = env.sim.models[e]
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:], data.ctrl[:] = env.sim.qpos[e], env.sim.qvel[e], ctrl[e]
        for _ in range(steps):
            mujoco.mj_step(model, data)
        for name, key in keys.items():
            total[name] += data.timer[int(key)].duration  # s, summed over the steps
    step = total["step"]
    if step <= 0.0:  # timers off (no timer callback)
        return {}
    return {
        "mj_step_us": step / (samples * steps) * 1e6,
        "collision_narrow_share": total["narrow"] / step,
        "constraint_solver_share": total["solver"] / step,
    }


def _settled_env(num_envs: int, seed: int, num_threads: int, settle: int, **kwargs) -> Go2WEnv:
    """An environment without pushes, stepped ``settle`` times with zero actions."""
    env = make_env(
        num_envs, seed=seed, num_threads=num_threads, randomization={"push_velocity": 0.0}, **kwargs
    )
    zeros = torch.zeros(num_envs, NUM_JOINTS)
    for _ in range(settle):
        env.step(zeros)
    return env


TERRAIN_CASES: dict[str, dict] = {
    "plane": {"terrain": "flat"},
    "stairs (boxes)": {"terrain": "curriculum-stairs"},
    "stairs (height field, 5 cm)": {"terrain": "curriculum-stairs", "terrain_sampled": True},
}
"""The worlds of :func:`benchmark_terrains`: the plane, the stair curriculum with box stairs,
and the same curriculum with its boxes burnt into a 5 cm height field (the ramp stairs this
project trained on before)."""


def benchmark_terrains(
    num_envs: int = 256, steps: int = 30, num_threads: int = 2, seed: int = 0
) -> dict[str, float]:
    """Env-steps/s of the full environment step in each :data:`TERRAIN_CASES` world, side by
    side, under two protocols: ``standing`` (constant zero actions, pushes off: the physics of
    robots standing, as :func:`benchmark_sim`) and ``random`` (actions ~ N(0, 0.5), robots
    falling and resetting as early in training); each rate over the plane's, and the box stairs'
    over the height-field stairs'."""
    torch.set_num_threads(1)
    out: dict[str, float] = {"num_envs": num_envs, "threads": num_threads}
    zeros = torch.zeros(num_envs, NUM_JOINTS)
    for name, kwargs in TERRAIN_CASES.items():
        env = _settled_env(num_envs, seed, num_threads, 5, **kwargs)
        out[f"standing {name}"] = _rate(lambda e=env, a=zeros: e.step(a), steps, num_envs)
        gen = torch.Generator().manual_seed(seed)
        actions = [torch.randn(num_envs, NUM_JOINTS, generator=gen) * 0.5 for _ in range(8)]
        cycle = itertools.cycle(actions)
        out[f"random {name}"] = _rate(lambda e=env, c=cycle: e.step(next(c)), steps, num_envs)
        env.close()
    boxes, field = list(TERRAIN_CASES)[1:]
    for protocol in ("standing", "random"):
        plane = out[f"{protocol} plane"]
        for name in (boxes, field):
            out[f"{protocol} {name} / plane"] = out[f"{protocol} {name}"] / plane
        out[f"{protocol} {boxes} / {field}"] = (
            out[f"{protocol} {boxes}"] / out[f"{protocol} {field}"]
        )
    return out


def physics_by_terrain_type(
    num_envs: int = 32, steps: int = 30, num_threads: int = 1, seed: int = 0
) -> dict[str, float]:
    """Physics-only env-steps/s (``mujoco.rollout`` of the environment's models with constant
    zero-action controls, robots standing) on the plane and on a grid of each terrain type
    alone, with each rate over the plane's: where a mixed curriculum's physics time goes."""
    from atros_wbc.sim.terrain_types import TERRAIN_TYPES

    torch.set_num_threads(1)
    out: dict[str, float] = {}
    ctrl = np.tile(action_to_ctrl(np.zeros(NUM_JOINTS)), (num_envs, 1))
    no_delay = np.zeros(num_envs, dtype=np.int64)
    for name in ("flat-plane", *TERRAIN_TYPES):
        terrain = "flat" if name == "flat-plane" else name
        env = _settled_env(num_envs, seed, num_threads, 10, terrain=terrain)
        sim = env.sim
        out[f"physics {name}"] = _rate(lambda s=sim: s.step(ctrl, no_delay), steps, num_envs)
        env.close()
    plane = out["physics flat-plane"]
    for name in TERRAIN_TYPES:
        out[f"physics {name} / plane"] = out[f"physics {name}"] / plane
    return out


WHEEL_SHAPES: tuple[str, ...] = ("cylinder", "sphere", "capsule")
"""Wheel collision shapes :func:`wheel_shape_rates` compares (the model's is the cylinder)."""


def wheel_shape_rates(steps: int = 2000) -> dict[str, float]:
    """Single-thread ``mj_step`` rates [steps/s] of the Go2W standing with the standing gains on
    the plane and on the landing of the box ``stairs`` course, with the wheels' collision geom
    as the model's cylinder, a sphere of the tyre radius, or a capsule of the tyre radius: the
    measurement behind keeping cylinders (docs/model.md). Each rate is the best of three."""
    from atros_wbc.robot.actuation import configure_actuators
    from atros_wbc.robot.constants import STAND_KD, STAND_KP, WHEEL_BODY_NAMES, WHEEL_RADIUS
    from atros_wbc.robot.model import load_robot_spec, standing_qpos
    from atros_wbc.sim.scenarios import make_scenario
    from atros_wbc.sim.scene import add_flat_ground, add_terrain

    stairs = make_scenario("stairs")
    on_landing = 0.5 * sum(stairs.segments["landing"])
    out: dict[str, float] = {}
    for shape in WHEEL_SHAPES:
        for world in ("plane", "boxes"):
            spec = load_robot_spec()
            for name in WHEEL_BODY_NAMES:
                geom = spec.geom(name)
                if shape == "sphere":
                    geom.type, geom.size = mujoco.mjtGeom.mjGEOM_SPHERE, [WHEEL_RADIUS, 0, 0]
                elif shape == "capsule":  # axis along the axle: radius, half length of the core
                    geom.type, geom.size = mujoco.mjtGeom.mjGEOM_CAPSULE, [WHEEL_RADIUS, 1e-3, 0]
            if world == "plane":
                add_flat_ground(spec)
            else:
                for geom in add_terrain(spec, stairs.terrain):
                    geom.priority = 1
            model = spec.compile()  # not compile_model: its check asks for cylinder wheels
            configure_actuators(model, "pd", kp=STAND_KP, kd=STAND_KD)
            data = mujoco.MjData(model)
            data.qpos[:] = standing_qpos(model)
            if world == "boxes":
                pos = base_pos(data.qpos)
                pos[0] = on_landing
                pos[2] += stairs.terrain.height_at(on_landing, 0.0)
            data.ctrl[:] = action_to_ctrl(np.zeros(NUM_JOINTS))  # the default pose, wheels at 0
            for _ in range(400):  # settle
                mujoco.mj_step(model, data)
            best = 0.0
            for _ in range(3):
                start = time.perf_counter()
                for _ in range(steps):
                    mujoco.mj_step(model, data)
                best = max(best, steps / (time.perf_counter() - start))
            out[f"{shape} on {world}"] = best
    return out


WARP_SIZES: tuple[int, ...] = (1024, 4096, 8192)
"""World counts of the Warp benchmark (``experiments/benchmark.py sim --backend warp``)."""


def benchmark_warp_sim(
    sizes: tuple[int, ...] = WARP_SIZES,
    steps: int = 30,
    terrain: str = "curriculum-stairs",
    device: str = "cuda:0",
    seed: int = 0,
    native_step_path: bool = False,
) -> dict[str, float]:
    """Env-steps/s of the Warp backend at each world count in ``sizes``, on ``device``:
    ``warp_<N>_physics_steps_per_s`` (:meth:`WarpSim.step` alone with constant targets on
    the device), ``warp_<N>_env_steps_per_s`` (the full environment step, randomization and
    pushes on, constant zero actions) and ``warp_<N>_step_path_steps_per_s`` (the same step
    with the physics removed: :func:`step_path_rate`), and the host's microseconds per world
    for a reset and a moved box window (``warp_<N>_reset_us_per_world``,
    ``warp_<N>_box_window_us_per_world``: :func:`host_world_costs`). One env-step is
    ``decimation`` (4) physics steps. With ``native_step_path``, also the native backend's
    step path at the same sizes (NumPy on the host: ``native_<N>_step_path_steps_per_s``)
    and the ratio ``warp_<N>_step_path_over_native``. ``steps``: calls timed per size (the
    best third counts), after two untimed steps that compile kernels and settle the robots."""
    from atros_wbc.sim.warp_backend import require_warp

    require_warp()
    torch.set_num_threads(1)
    result: dict[str, float] = {"device": device, "terrain": terrain}
    for n in sizes:
        result.update(_warp_rates(n, steps, terrain, device, seed))
        if native_step_path:
            env = make_env(n, terrain=terrain, seed=seed, num_threads=1)
            native = step_path_rate(env, steps)
            env.close()
            result[f"native_{n}_step_path_steps_per_s"] = native
            result[f"warp_{n}_step_path_over_native"] = (
                result[f"warp_{n}_step_path_steps_per_s"] / native
            )
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return result


def step_path_rate(env: Go2WEnv, steps: int) -> float:
    """Env-steps/s of ``env.step`` (zero actions) with the physics removed: the batch's step
    returns at once with no fault and the state held, so what is timed is the step path
    (state, rewards, terminations, observations), the resets of the episodes that time out
    and the host's bookkeeping, on either backend. Two untimed steps first."""
    n, sim = env.num_envs, env.sim
    zeros = torch.zeros(n, NUM_JOINTS, device=env.device)
    if is_tensor(sim.qpos):
        no_fault = torch.zeros(n, dtype=torch.bool, device=sim.qpos.device)
    else:
        no_fault = np.zeros(n, dtype=bool)
    physics = sim.step
    sim.step = lambda ctrl, delay: no_fault
    try:
        for _ in range(2):
            env.step(zeros)
        return _rate(lambda: _synchronized(env.step(zeros)), steps, n)
    finally:
        sim.step = physics


def _synchronized(result):
    """``result`` of a step once the device has finished it (CUDA queues the work; a timer
    must not stop before it ran)."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()
    return result


def _warp_rates(n: int, steps: int, terrain: str, device: str, seed: int) -> dict[str, float]:
    """One world count of :func:`benchmark_warp_sim`."""
    start = time.perf_counter()
    env = make_env(n, terrain=terrain, seed=seed, backend="warp", device=device)
    build_s = time.perf_counter() - start
    zeros = torch.zeros(n, NUM_JOINTS, device=env.device)
    for _ in range(2):
        env.step(zeros)
    sim = env.sim
    ctrl = action_to_ctrl(torch.zeros(n, NUM_JOINTS, dtype=torch.float64, device=sim.qpos.device))
    no_delay = torch.zeros(n, dtype=torch.int64, device=sim.qpos.device)
    saved = sim.state.clone()
    physics = _rate(lambda: _synchronized(sim.step(ctrl, no_delay)), steps, n)
    sim.state.copy_(saved)
    environment = _rate(lambda: _synchronized(env.step(zeros)), steps, n)
    step_path = step_path_rate(env, steps)
    reset_us, window_us = host_world_costs(env)
    env.close()
    return {
        f"warp_{n}_build_s": build_s,
        f"warp_{n}_physics_steps_per_s": physics,
        f"warp_{n}_env_steps_per_s": environment,
        f"warp_{n}_step_path_steps_per_s": step_path,
        f"warp_{n}_reset_us_per_world": reset_us,
        f"warp_{n}_box_window_us_per_world": window_us,
    }


def host_world_costs(env: Go2WEnv, worlds: int = 64) -> tuple[float, float]:
    """The host's time [us] per world for what the step path leaves to it, on ``worlds``
    worlds spread over the batch: a reset (curriculum, randomization of the host models,
    spawn, the reset rows' sensors, the upload of their model fields) and a box window moved
    by 0.5 m (the pool re-posed, uploaded). Each the best of three."""
    ids = np.unique(np.linspace(0, env.num_envs - 1, worlds).round().astype(np.int64))
    sim, ground = env.sim, env.ground

    def reset() -> None:
        env._reset_envs(ids)
        sim._upload_models()

    def move() -> None:
        if ground.num_slots:
            ground.recenter_boxes(ids, ground.box_center[ids] + 0.5)
            sim.models_changed(ids, WINDOW_FIELDS)
        sim._upload_models()

    costs = []
    for fn in (reset, move):
        best = np.inf
        for _ in range(3):
            start = time.perf_counter()
            fn()
            _synchronized(None)
            best = min(best, time.perf_counter() - start)
        costs.append(best / ids.size * 1e6)
    return costs[0], costs[1]
