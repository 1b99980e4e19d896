"""Smoke tests of every benchmark area (``experiments/benchmark.py sim terrain train wbc safety
deploy``) at its smallest size: the keys are there, the numbers finite and the counts positive,
every ratio is the quotient of the rates it names, and every derived row (a worst case, a pooled
row, a target verdict) follows from the raw figures in the same result. No absolute time is
asserted (the machine is shared); the deployment timing's alignment is checked on synthetic
stamps and by a ratio, side by side in one run."""

from __future__ import annotations

import importlib.util
import math
import time

import numpy as np
import pytest
import torch

from atros_wbc.control import MotorCommand
from atros_wbc.robot.constants import DEFAULT_JOINT_POS, STAND_KD, STAND_KP

HAVE_SDK = importlib.util.find_spec("unitree_sdk2py") is not None


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    """The benchmarks set torch's thread count for their process: restore it afterwards."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def assert_finite_positive(result: dict, keys) -> None:
    for key in keys:
        assert key in result, f"missing {key!r}; have {sorted(result)}"
        value = result[key]
        assert isinstance(value, (int, float)) and not isinstance(value, bool), (key, value)
        assert math.isfinite(value) and value > 0, (key, value)


# --- sim ----------------------------------------------------------------------------------------
def test_sim_benchmark_structure_and_ratios():
    from atros_wbc.sim.benchmark import benchmark_sim

    r = benchmark_sim(4, steps=3, reference_steps=3, terrain="flat", num_threads=2)
    rates = ("a_physics_steps_per_s", "b_env_steps_per_s", "c_reference_steps_per_s")
    assert_finite_positive(r, (*rates, "c1_reference_1_thread_steps_per_s"))
    assert_finite_positive(r, ("peak_rss_mb_after_build", "mj_step_us"))
    assert r["num_envs"] == 4 and r["threads"] == 2
    assert r["c_workers"] == r["threads"]  # the baseline is thread-matched
    b = r["b_env_steps_per_s"]
    assert r["b_over_a"] == pytest.approx(b / r["a_physics_steps_per_s"])
    assert r["b_over_c"] == pytest.approx(b / r["c_reference_steps_per_s"])
    assert r["b_over_c1"] == pytest.approx(b / r["c1_reference_1_thread_steps_per_s"])
    for share in ("collision_narrow_share", "constraint_solver_share"):
        assert 0.0 <= r[share] <= 1.0


def test_sharded_vector_env_steps_as_the_synchronous_one():
    """The thread-matched baseline computes what the single-threaded one computes, in order."""
    from atros_wbc.sim import make_env
    from atros_wbc.sim.benchmark import ShardedVectorEnv
    from atros_wbc.sim.reference_env import SyncVectorEnv

    env = make_env(5, terrain="flat", seed=0, num_threads=1, randomization={"enabled": False})
    serial, parallel = SyncVectorEnv.like(env), SyncVectorEnv.like(env)
    env.close()
    sharded = ShardedVectorEnv(parallel, 2)
    try:
        assert sharded.shards == [(0, 2), (2, 5)]
        actions = np.random.default_rng(0).normal(0.0, 0.3, (5, 16))
        for _ in range(2):
            want, got = serial.step(actions), sharded.step(actions)
            for key in want[0]:
                np.testing.assert_array_equal(got[0][key], want[0][key])
            np.testing.assert_array_equal(got[1], want[1])
            np.testing.assert_array_equal(got[2], want[2])
    finally:
        sharded.close()
    with pytest.raises(ValueError, match="workers"):
        ShardedVectorEnv(serial, 6)


# --- terrain -----------------------------------------------------------------------------------
def test_terrain_benchmarks_structure_and_ratios():
    from atros_wbc.sim.benchmark import (
        TERRAIN_CASES,
        WHEEL_SHAPES,
        benchmark_terrains,
        physics_by_terrain_type,
        wheel_shape_rates,
    )
    from atros_wbc.sim.terrain_types import TERRAIN_TYPES

    r = benchmark_terrains(4, steps=3)
    for protocol in ("standing", "random"):
        assert_finite_positive(r, [f"{protocol} {name}" for name in TERRAIN_CASES])
        plane = r[f"{protocol} plane"]
        boxes, field = list(TERRAIN_CASES)[1:]
        for name in (boxes, field):
            assert r[f"{protocol} {name} / plane"] == pytest.approx(r[f"{protocol} {name}"] / plane)
        ratio = r[f"{protocol} {boxes}"] / r[f"{protocol} {field}"]
        assert r[f"{protocol} {boxes} / {field}"] == pytest.approx(ratio)

    p = physics_by_terrain_type(2, steps=3)
    assert_finite_positive(p, [f"physics {name}" for name in ("flat-plane", *TERRAIN_TYPES)])
    for name in TERRAIN_TYPES:
        ratio = p[f"physics {name}"] / p["physics flat-plane"]
        assert p[f"physics {name} / plane"] == pytest.approx(ratio)

    w = wheel_shape_rates(steps=20)
    assert_finite_positive(
        w, [f"{s} on {world}" for s in WHEEL_SHAPES for world in ("plane", "boxes")]
    )


# --- train -------------------------------------------------------------------------------------
def test_train_benchmark_structure_and_ratio():
    from atros_wbc.policy.benchmark import benchmark_train

    r = benchmark_train(8, iterations=1, terrain="flat", num_threads=1)
    assert_finite_positive(r, ("env_only_steps_per_s", "training_steps_per_s"))
    assert r["num_envs"] == 8 and r["terrain"] == "flat" and r["symmetry"] is False
    ratio = r["training_steps_per_s"] / r["env_only_steps_per_s"]
    assert r["training_over_env"] == pytest.approx(ratio)


def test_profile_times_exclusive_sections_and_is_a_no_op_when_off():
    """Nested sections on a scripted clock: each gets its time less its children's, a name met
    twice adds up, and the time outside every section is ``other``. Off, a marker is the shared
    no-op and a wrapped method only calls through."""
    from atros_wbc import profiling

    ticks = iter([0.0, 1.0, 1.5, 3.0, 3.5, 4.0, 6.0, 10.0])  # s, one per clock read
    profile = profiling.Profile(clock=lambda: next(ticks))
    with profiling.profiling(profile):
        start = profile.clock()  # 0
        with profiling.section("outer"):  # 1 .. 6
            with profiling.section("inner"):  # 1.5 .. 3
                pass
            with profiling.section("inner"):  # 3.5 .. 4
                pass
        total = profile.clock() - start  # 10
    assert profile.seconds == {"outer": 5.0 - 2.0, "inner": 1.5 + 0.5}
    assert profile.calls == {"outer": 1, "inner": 2}
    rows = profiling.shares(profile.seconds, total)
    assert rows["other"] == (5.0, 0.5) and rows["outer"] == (3.0, 0.3)
    assert profiling.active() is None
    assert profiling.section("a") is profiling.section("b")  # off: one shared no-op

    class Thing:
        def twice(self, x):
            return 2 * x

    thing, other, method = Thing(), Thing(), Thing.twice
    undo = profiling.wrap_method(thing, "twice", "twice")
    assert thing.twice(3) == 6 and Thing.twice is method  # the class is untouched
    with profiling.profiling() as found:
        thing.twice(1)
        other.twice(1)  # other instances are not wrapped
    assert found.calls == {"twice": 1}
    undo()
    assert "twice" not in vars(thing)


def _seeded_iteration(profiled: bool):
    """One training iteration, seed 0: 16 environments on flat ground, the stair recipe's PPO
    settings (mirrored batches and mirror loss), 8 steps per environment, half the
    environments 3 steps before their time limit (resets mid-rollout). Returns what it
    computed and, ``profiled``, its :class:`IterationProfile`."""
    import contextlib
    import dataclasses
    import io

    from atros_wbc.policy.benchmark import profile_learn, stair_recipe_settings
    from atros_wbc.policy.train import build_runner

    torch.set_num_threads(1)
    settings = dataclasses.replace(stair_recipe_settings(16, "flat", 2, True), num_steps_per_env=8)
    with contextlib.redirect_stdout(io.StringIO()):
        runner = build_runner(settings, None)
        losses = []
        update = runner.alg.update
        runner.alg.update = lambda: losses.append(update()) or losses[-1]
        env = runner.env
        env.episode_length_buf[::2] = env.max_episode_length - 3
        found = profile_learn(runner, 1) if profiled else runner.learn(1)
    alg, storage = runner.alg, runner.alg.storage
    nets = (alg.actor, alg.critic, alg.target_encoder, alg.prototypes)
    computed = {
        "losses": losses,
        "params": [p.detach().clone() for net in nets for p in net.parameters()],
        "obs": {k: v.clone() for k, v in env.get_observations().items()},
        "rollout": [storage.rewards.clone(), storage.dones.clone(), storage.actions.clone()],
        "sim_state": env.sim.state.copy(),
        "resets": int(storage.dones.sum()),
    }
    env.close()
    return computed, found


def test_train_profile_sections_and_a_profiled_iteration_computes_the_same():
    """Every section of PROFILE_SECTIONS entered, non-negative, the shares (with ``other``)
    adding up to 1; and the profiled iteration bit-identical to the unprofiled one: PPO and
    estimator losses, every network parameter after the update, the rollout's rewards, dones
    and actions, the observations and the simulator state."""
    from atros_wbc.policy.benchmark import PROFILE_SECTIONS

    plain, _ = _seeded_iteration(profiled=False)
    timed, found = _seeded_iteration(profiled=True)
    assert plain["resets"] >= 8  # the resets ran (and were profiled)
    assert plain["losses"] == timed["losses"] and len(plain["losses"]) == 1
    for a, b in zip(plain["params"], timed["params"], strict=True):
        assert torch.equal(a, b)
    for a, b in zip(plain["rollout"], timed["rollout"], strict=True):
        assert torch.equal(a, b)
    assert plain["obs"].keys() == timed["obs"].keys()
    for key in plain["obs"]:
        assert torch.equal(plain["obs"][key], timed["obs"][key]), key
    np.testing.assert_array_equal(plain["sim_state"], timed["sim_state"])

    assert found.iterations == 1 and found.total_s > 0
    missing = [name for name in PROFILE_SECTIONS if found.calls[name] == 0]
    assert not missing, missing
    rows = found.rows()
    assert list(rows) == [*PROFILE_SECTIONS, "other"]
    assert all(s >= 0.0 and share >= 0.0 for s, share in rows.values()), rows
    assert sum(share for _, share in rows.values()) == pytest.approx(1.0, abs=1e-9)
    assert sum(s for s, _ in rows.values()) == pytest.approx(found.total_s, abs=1e-9)


def test_train_benchmark_profile_keys_and_table():
    from atros_wbc.policy.benchmark import (
        ENV_SECTIONS,
        PROFILE_SECTIONS,
        benchmark_train,
        profile_table,
    )

    r = benchmark_train(8, iterations=1, terrain="flat", num_threads=1, symmetry=True, profile=True)
    assert r["settings"] == "stair recipe" and r["torch_threads"] == 1
    ratio = r["training_steps_per_s"] / r["env_only_steps_per_s"]
    assert r["training_over_env"] == pytest.approx(ratio)
    names = [*PROFILE_SECTIONS, "other"]
    assert sum(r[f"profile/{n}_share"] for n in names) == pytest.approx(1.0, abs=1e-9)
    assert sum(r[f"profile/{n}_s"] for n in names) == pytest.approx(r["profile/total_s"])
    # the training rate is of the profiled iterations: 24 steps of 8 environments each
    assert r["training_steps_per_s"] == pytest.approx(24 * 8 / r["profile/total_s"])
    table = profile_table(r)
    assert all(f"  {n} " in table for n in names)
    env = sum(r[f"profile/{n}_share"] for n in ENV_SECTIONS)
    assert f"physics / environment step {r['profile/physics_share'] / env:.2f}" in table
    assert 0.0 < r["profile/physics_share"] / env <= 1.0


# --- wbc and safety ----------------------------------------------------------------------------
def test_wbc_benchmark_reports_every_mode_and_judges_the_worst(monkeypatch):
    """Every run's figures and the worst-run verdicts, and the pooled row computed from exactly
    the reported runs' ticks. What the pooled row must satisfy is what holds for such a pool:

    * pooled median: between the smallest and the largest run median. With ``k`` runs of ``n``
      ticks each and ``m`` the smallest run median, at most ``n / 2`` ticks of a run lie below
      its median, so at most ``N / 2`` of the ``N = k n`` pooled ticks lie below ``m``; when
      exactly ``N / 2`` do, the pooled median is ``(largest lower middle + smallest upper
      middle) / 2``, at least the median of the run that holds that upper middle (symmetric
      above; odd sizes likewise);
    * pooled p99: not bounded above by the runs' p99s (np.percentile interpolates between
      neighbouring ticks, and a pool's top ticks are the runs' tails together: five runs of 19
      ticks at 1 ms and one at 4 ms read p99 3.43 ms each, their pool 4 ms), but between the
      pooled median and max, and at least the smallest run p99 ``P`` while ``k ceil(0.99 (n -
      1)) <= floor(0.99 (N - 1))``: at most ``ceil(0.99 (n - 1))`` ticks of a run lie below its
      p99, so the pool's interpolation starts at a tick >= ``P`` (true for every n up to 80 with
      five runs)."""
    from atros_wbc.baseline import benchmark
    from atros_wbc.baseline.benchmark import TARGETS_MS, WBC_RUNS, benchmark_wbc
    from atros_wbc.baseline.wbc import MODES

    samples: dict[str, np.ndarray] = {}  # prefix -> the tick times [s] its figures come from
    stats = benchmark._stats

    def recording_stats(samples_s, prefix):
        samples[prefix] = np.array(samples_s, dtype=float)
        return stats(samples_s, prefix)

    monkeypatch.setattr(benchmark, "_stats", recording_stats)
    assert {mode for mode, _ in WBC_RUNS.values()} == set(MODES)
    r = benchmark_wbc(duration_s=0.6, repeats=2)  # 0.1 s after the 0.5 s warm-up: 20 ticks
    for name in WBC_RUNS:
        keys = [f"{name}_{s}_ms" for s in ("median", "p99", "max")]
        keys += [f"{name}_{phase}_median_ms" for phase in ("model", "assembly", "solve")]
        assert_finite_positive(r, (*keys, f"{name}_ticks"))
        assert r[f"{name}_median_ms"] <= r[f"{name}_p99_ms"] <= r[f"{name}_max_ms"]
        assert r[f"{name}_cold_retries"] >= 0
        assert r[f"{name}_median_spread_ms"] >= 0.0  # the best of the two repeats is reported
        assert len(samples[name]) == r[f"{name}_ticks"]
    assert len({r[f"{name}_ticks"] for name in WBC_RUNS}) == 1  # pooled: equal weights
    for stat in ("median", "p99"):
        per_run = {name: r[f"{name}_{stat}_ms"] for name in WBC_RUNS}
        assert r[f"wbc_{stat}_ms"] == max(per_run.values())
        assert per_run[r[f"wbc_{stat}_worst"]] == r[f"wbc_{stat}_ms"]
        assert r[f"wbc_{stat}_target_met"] is (r[f"wbc_{stat}_ms"] <= TARGETS_MS[f"wbc_{stat}"])
    # the pool is the reported (best) repeat of every run, each once, and nothing else
    pooled = np.concatenate([samples[name] for name in WBC_RUNS])
    assert np.array_equal(samples["wbc_pooled"], pooled)
    pooled_ms = 1e3 * pooled
    assert r["wbc_pooled_median_ms"] == float(np.median(pooled_ms))
    assert r["wbc_pooled_p99_ms"] == float(np.percentile(pooled_ms, 99))
    medians = [r[f"{name}_median_ms"] for name in WBC_RUNS]
    assert min(medians) <= r["wbc_pooled_median_ms"] <= max(medians)
    assert r["wbc_pooled_median_ms"] <= r["wbc_pooled_p99_ms"] <= r["wbc_pooled_max_ms"]
    k, n = len(WBC_RUNS), int(r["wbc_drive_ticks"])
    assert k * math.ceil(0.99 * (n - 1)) <= math.floor(0.99 * (k * n - 1))  # the bound holds
    assert min(r[f"{name}_p99_ms"] for name in WBC_RUNS) <= r["wbc_pooled_p99_ms"]
    assert r["wbc_pooled_max_ms"] == max(r[f"{name}_max_ms"] for name in WBC_RUNS)


def test_safety_benchmark_structure():
    from atros_wbc.baseline.benchmark import TARGETS_MS, benchmark_safety

    r = benchmark_safety(duration_s=1.0, repeats=1)  # 0.5 s of states at 50 Hz
    for name in ("safety", "safety_tilt"):
        assert_finite_positive(r, [f"{name}_{s}_ms" for s in ("median", "p99", "max")])
        assert r[f"{name}_calls"] == 25
        assert 0.0 <= r[f"{name}_intervention_rate"] <= 1.0
        if r[f"{name}_intervention_rate"] > 0:  # every 5th action jumps: there are some
            assert_finite_positive(r, [f"{name}_qp_median_ms"])
    met = r["safety_median_ms"] <= TARGETS_MS["safety_median"]
    assert r["safety_median_target_met"] is met


# --- deploy ------------------------------------------------------------------------------------
def synthetic_lockstep_stamps(work_ms: list[float], physics_ms: float):
    """Stamps [s] of a lockstep loop as DeployLoop makes them: the first-state wait's read, then
    per tick a physics step (zero length on the first tick) followed by the tick's read and its
    work; and the step of the tick that ends the run (no read)."""
    t, reads, steps = 0.0, [0.0], []
    t += 0.004  # the wait for the first state, then the loop's set-up
    for k, work in enumerate(work_ms):
        step = 0.0 if k == 0 else physics_ms * 1e-3
        steps.append((t, t + step))
        t += step
        reads.append(t)
        t += work * 1e-3
    steps.append((t, t + physics_ms * 1e-3))
    return reads, steps


def test_tick_work_is_each_ticks_own_work_without_physics():
    from atros_wbc.deploy.benchmark import tick_work_ms

    work = [0.3, 1.5, 0.2, 0.25, 2.0, 0.3]  # ms; a policy tick is the long one
    reads, steps = synthetic_lockstep_stamps(work, physics_ms=0.7)
    compute, physics = tick_work_ms(reads, steps, ticks=len(work))
    np.testing.assert_allclose(compute, work[:-1], atol=1e-9)
    np.testing.assert_allclose(physics, 0.7, atol=1e-9)
    assert tick_work_ms(reads, steps, ticks=1)[0].size == 0
    with pytest.raises(ValueError, match="reads"):
        tick_work_ms(reads[:3], steps, ticks=len(work))


def test_arrival_percentiles_are_of_the_intervals():
    from atros_wbc.deploy.bridge import arrival_percentiles_ms

    stamps = np.cumsum(np.r_[0.0, np.full(99, 0.002), 0.020])  # 99 x 2 ms, one 20 ms gap
    p50, p99, worst = arrival_percentiles_ms(stamps)
    assert p50 == pytest.approx(2.0) and worst == pytest.approx(20.0)
    assert 2.0 <= p99 <= 20.0
    assert all(math.isnan(v) for v in arrival_percentiles_ms(np.array([1.0])))


LOOP_KEYS = [
    f"loop_{name}_{p}_ms"
    for name in ("compute", "compute_policy_tick", "physics")
    for p in ("p50", "p99")
]


class SlowStand:
    """A controller that holds the default pose and spends ``delay_s`` [s] per call."""

    control_dt = 0.02

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s

    def reset(self, state) -> None:
        pass

    def act(self, state, command) -> MotorCommand:
        end = time.perf_counter() + self.delay_s
        while time.perf_counter() < end:
            pass
        return MotorCommand(q=DEFAULT_JOINT_POS.copy(), kp=STAND_KP.copy(), kd=STAND_KD.copy())


def test_lockstep_compute_puts_the_policy_work_on_the_policy_ticks():
    """A controller that takes 10 ms per call: the ticks flagged as policy ticks carry it (an
    off-by-one alignment would put it on their neighbours) and the others do not."""
    from atros_wbc.deploy.benchmark import lockstep_compute
    from atros_wbc.deploy.loop import LoopConfig

    config = LoopConfig(standup_s=0.2, settle_s=0.1, duration_s=0.4, damping_s=0.1)
    r = lockstep_compute(0.4, config, controller=SlowStand(0.01))
    assert r["loop_policy_ticks"] == 20  # 0.4 s at 50 Hz
    assert abs(r["loop_ticks"] - 0.8 / config.period) <= 2  # 0.8 s at 500 Hz, less the last
    assert_finite_positive(r, LOOP_KEYS)
    assert r["loop_compute_policy_tick_p50_ms"] > 5.0 * r["loop_compute_p50_ms"]


def test_deploy_benchmark_sim_structure():
    from atros_wbc.deploy.benchmark import benchmark_deploy

    r = benchmark_deploy(duration_s=0.2, backends=("sim",))
    assert r["rate_hz"] == 500.0 and r["policy_s"] == 0.2
    assert r["sim_reason"] in ("completed", "stale_state", "tilt")
    keys = [*LOOP_KEYS, *(f"sim_{k}" for k in ("period_p50_ms", "period_p99_ms", "jitter_p99_ms"))]
    assert_finite_positive(r, (*keys, "loop_ticks", "loop_policy_ticks"))
    assert 0.0 <= r["sim_late_share"] <= 1.0
    assert not any(key.startswith("sim-dds") for key in r)


@pytest.mark.hardware
@pytest.mark.skipif(not HAVE_SDK, reason='needs pip install -e ".[hardware]"')
@pytest.mark.slow
def test_deploy_benchmark_sim_dds_measures_arrival_at_the_bridge():
    import json
    import subprocess
    import sys

    # its own process: DDS allows one participant per process, and the DDS tests of this
    # session may already hold one on another domain
    code = (
        "import json; from atros_wbc.deploy.benchmark import benchmark_deploy; "
        "print(json.dumps(benchmark_deploy(duration_s=0.5, backends=('sim-dds',))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    keys = [f"sim-dds_arrival_period_{s}_ms" for s in ("p50", "p99", "max")]
    keys += ["sim-dds_period_p50_ms", "sim-dds_commands_sent", "sim-dds_commands_received"]
    assert_finite_positive(r, keys)
    assert r["sim-dds_commands_received"] <= r["sim-dds_commands_sent"]
    assert r["sim-dds_arrival_period_p50_ms"] <= r["sim-dds_arrival_period_p99_ms"]
    assert r["sim-dds_arrival_period_p99_ms"] <= r["sim-dds_arrival_period_max_ms"]
    assert_finite_positive(r, ("crc_lowcmd_ms", "crc_lowcmd_sdk_ms", "crc_lowstate_ms"))
    assert r["crc_lowcmd_speedup"] == pytest.approx(r["crc_lowcmd_sdk_ms"] / r["crc_lowcmd_ms"])
