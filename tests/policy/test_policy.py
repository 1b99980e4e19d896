"""PRPN training smoke test, resume, export round trip, runtime, checkpoint checks."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import numpy as np
import onnxruntime as ort
import pytest
import torch

from atros_wbc.control import RobotState
from atros_wbc.policy.export import export_policy, policy_metadata
from atros_wbc.policy.runner import CheckpointError, latest_checkpoint
from atros_wbc.policy.runtime import PolicyLoadError, PolicyRuntime
from atros_wbc.policy.train import RunSettings, build_runner, train
from atros_wbc.robot.constants import ACTION_GROUPS

SMOKE = RunSettings(num_envs=8, terrain="flat", seed=1, save_interval=1, num_steps_per_env=8)


def quiet(fn, *args, **kwargs):
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    runner = quiet(train, SMOKE, 3, run_dir)
    return run_dir, runner


def test_smoke_training_writes_checkpoints_and_finite_losses(trained):
    run_dir, runner = trained
    assert latest_checkpoint(run_dir).name == "model_2.pt"
    rows = (run_dir / "learning_curve.csv").read_text().strip().splitlines()
    assert len(rows) == 4  # header + 3 iterations
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(","), strict=True))
    assert math.isfinite(float(last["estimator_velocity_loss"]))
    for p in runner.alg.actor.parameters():
        assert torch.isfinite(p).all()
    assert json.loads((run_dir / "run.json").read_text())["settings"]["variant"] == "hybrid"


def assert_resumed_identically(straight, resumed, tmp_path, networks, column: str) -> None:
    """The runner resumed from a checkpoint (folder ``b``) ends with the same ``networks``
    (``alg`` attributes) bit for bit as the one that ran straight through (folder ``a``), and
    both learning curves hold the same ``mean_reward`` and ``column``."""
    for name in networks:
        a = getattr(straight.alg, name).state_dict()
        b = getattr(resumed.alg, name).state_dict()
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    curves = []
    for run in ("a", "b"):
        with (tmp_path / run / "learning_curve.csv").open() as f:
            rows = list(csv.DictReader(f))
        curves.append([(r["mean_reward"], r[column]) for r in rows])
    assert curves[0] == curves[1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_resume_continues_at_the_right_iteration_with_identical_results(tmp_path, seed):
    """2 + 2 iterations equal 4 bit for bit, at seed 0 with environments reset (re-randomized)
    before the checkpoint: the restored models equal the live ones, derived constants
    included."""
    settings = RunSettings(**{**vars(SMOKE), "seed": seed, "num_steps_per_env": 24})
    straight = quiet(train, settings, 4, tmp_path / "a")
    quiet(train, settings, 2, tmp_path / "b")
    with (tmp_path / "b" / "learning_curve.csv").open() as f:
        lengths = [float(row["mean_episode_length_s"]) for row in csv.DictReader(f)]
    if seed == 0:  # at seed 0 episodes end (robots re-randomized) before the checkpoint
        assert math.isfinite(lengths[-1])
    resumed = quiet(train, settings, 4, tmp_path / "b", resume=True)
    assert resumed.current_learning_iteration == straight.current_learning_iteration == 4
    assert latest_checkpoint(tmp_path / "b").name == "model_3.pt"
    # the episode statistics go on as if never interrupted (the logger's buffers are saved)
    assert_resumed_identically(straight, resumed, tmp_path, ("actor",), "mean_episode_length_s")


def test_a_torn_last_curve_row_is_dropped_on_resume(tmp_path):
    from atros_wbc.policy.runner import truncate_curve

    curve = tmp_path / "learning_curve.csv"
    curve.write_text("iteration,env_steps,mean_reward\n0,64,0.1\n1,128,0.2\n2,19\n1")
    truncate_curve(curve, 3)
    assert curve.read_text().splitlines() == [
        "iteration,env_steps,mean_reward",
        "0,64,0.1",
        "1,128,0.2",
    ]


def test_init_from_with_a_new_action_noise(trained, tmp_path):
    run_dir, _ = trained
    source = latest_checkpoint(run_dir)
    runner = quiet(train, SMOKE, 1, tmp_path / "c", init_from=source, action_std=0.8)
    record = json.loads((tmp_path / "c" / "run.json").read_text())
    assert record["action_std"] == 0.8 and record["init_from"] == str(source)
    # one update from 0.8: PPO moves the learned noise a little, not back to the source's
    std = runner.alg.actor.distribution.std_param.detach()
    assert torch.all((std > 0.7) & (std < 0.9))
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="action_std"):
            train(SMOKE, 1, tmp_path / "d", action_std=bad)
    with pytest.raises(ValueError, match="resumed run keeps"):
        train(SMOKE, 1, tmp_path / "c", resume=True, action_std=0.5)
    # per action group: the named groups' noise set, the others' kept from the source
    grouped = {"front_legs": 0.05, "wheels": 0.3}
    source_actor = torch.load(source, weights_only=False)["actor_state_dict"]
    source_std = source_actor["distribution.std_param"]
    runner = quiet(train, SMOKE, 0, tmp_path / "g", init_from=source, action_std=grouped)
    std = runner.alg.actor.distribution.std_param.detach()
    assert torch.allclose(std[list(ACTION_GROUPS["front_legs"])], torch.tensor(0.05))
    assert torch.allclose(std[list(ACTION_GROUPS["wheels"])], torch.tensor(0.3))
    rear = list(ACTION_GROUPS["rear_legs"])
    assert torch.equal(std[rear], source_std[rear])
    assert json.loads((tmp_path / "g" / "run.json").read_text())["action_std"] == grouped
    for bad in ({"legs": 0.1}, {"wheels": 0.0}, {}):
        with pytest.raises(ValueError, match="action_std"):
            train(SMOKE, 1, tmp_path / "h", action_std=bad)


def test_init_env_starts_a_fine_tune_in_the_checkpoints_environment_state(tmp_path):
    source_dir = tmp_path / "stairs"
    stairs = RunSettings(num_envs=8, terrain="curriculum-stairs", seed=1, max_init_level=6)
    quiet(train, RunSettings(**{**vars(stairs), "save_interval": 1}), 1, source_dir)
    saved = torch.load(latest_checkpoint(source_dir), weights_only=False)["env_state"]
    assert saved["terrain_seed"] == 1
    # the same grid (seed): the whole state, robots where the checkpoint left them
    fine = RunSettings(**{**vars(stairs), "save_interval": 25})
    fresh = quiet(build_runner, fine, None).env
    assert not np.array_equal(fresh.sim.state, saved["sim"]["state"])
    runner = quiet(
        train, fine, 0, tmp_path / "fine", init_from=latest_checkpoint(source_dir), init_env=True
    )
    env = runner.env.state_dict()
    for name, value in saved["domain"].items():  # the randomized robots and terrain levels
        np.testing.assert_array_equal(env["domain"][name], value)
    np.testing.assert_array_equal(env["sim"]["state"], saved["sim"]["state"])
    np.testing.assert_array_equal(runner.env.terrain_level, saved["buffers"]["terrain_level"])
    assert runner.current_learning_iteration == 0  # a new run, counted from 0
    # another seed is another grid (other tiles): the curricula alone, every robot restarted
    # on its saved level and column of the new tiles
    reseeded = RunSettings(**{**vars(stairs), "seed": 7})
    other = quiet(
        train, reseeded, 0, tmp_path / "v", init_from=latest_checkpoint(source_dir), init_env=True
    ).env
    np.testing.assert_array_equal(other.terrain_level, saved["buffers"]["terrain_level"])
    level, col = other.grid.tile_of(other.state.base_pos[:, 0], other.state.base_pos[:, 1])
    np.testing.assert_array_equal(level, other.terrain_level)
    np.testing.assert_array_equal(col, other.terrain_col)
    assert json.loads((tmp_path / "fine" / "run.json").read_text())["init_env"] is True
    with pytest.raises(ValueError, match="give a checkpoint"):
        train(fine, 1, tmp_path / "x", init_env=True)
    other = RunSettings(**{**vars(stairs), "num_envs": 4})
    with pytest.raises(CheckpointError, match="8 environments"):
        quiet(
            train, other, 0, tmp_path / "y", init_from=latest_checkpoint(source_dir), init_env=True
        )
    flat = RunSettings(**{**vars(stairs), "terrain": "flat"})
    with pytest.raises(CheckpointError, match="terrain 'curriculum-stairs'"):
        quiet(
            train, flat, 0, tmp_path / "z", init_from=latest_checkpoint(source_dir), init_env=True
        )
    # a grid of the same layout with other tiles (short flights): the curricula alone, every
    # robot restarted on the new tiles at its saved level and column
    landings = RunSettings(**{**vars(fine), "terrain": "curriculum-stairs-landings"})
    runner = quiet(
        train, landings, 0, tmp_path / "w", init_from=latest_checkpoint(source_dir), init_env=True
    )
    env = runner.env
    np.testing.assert_array_equal(env.terrain_level, saved["buffers"]["terrain_level"])
    np.testing.assert_array_equal(env.terrain_col, saved["buffers"]["terrain_col"])
    assert env.command_progress == saved["command_progress"]
    tile_level, tile_col = env.grid.tile_of(env.state.base_pos[:, 0], env.state.base_pos[:, 1])
    np.testing.assert_array_equal(tile_level, env.terrain_level)
    np.testing.assert_array_equal(tile_col, env.terrain_col)
    assert np.all(env.episode_length_buf.numpy() == 0)


def test_estimator_learning_rate_is_the_runs_and_bounds_its_policy_drift(trained, tmp_path):
    run_dir, _ = trained
    source = latest_checkpoint(run_dir)  # saved with the estimator optimizer at 1e-3
    drift = {}
    for lr in (1e-3, 1e-5):
        settings = RunSettings(**{**vars(SMOKE), "estimator_learning_rate": lr})
        runner = quiet(train, settings, 1, tmp_path / str(lr), init_from=source)
        assert [g["lr"] for g in runner.alg.estimator_optimizer.param_groups] == [lr]
        record = json.loads((tmp_path / str(lr) / "run.json").read_text())
        assert record["settings"]["estimator_learning_rate"] == lr
        with (tmp_path / str(lr) / "learning_curve.csv").open() as f:
            drift[lr] = float(next(csv.DictReader(f))["estimator_policy_kl"])
    # the estimator update moves the actor's inputs (v, z) and so the policy: a 100x smaller
    # rate moves it by far less (Adam steps scale with the rate, the KL with their square)
    assert 0.0 < drift[1e-5] < 0.01 * drift[1e-3]
    with pytest.raises(ValueError, match="estimator_learning_rate"):
        RunSettings(estimator_learning_rate=0.0)


def test_symmetry_run_mirrors_every_mini_batch(tmp_path):
    settings = RunSettings(**{**vars(SMOKE), "symmetry": True, "mirror_loss_coef": 0.5})
    runner = quiet(train, settings, 2, tmp_path)
    assert runner.alg.symmetry is not None and runner.alg.symmetry.use_data_augmentation
    assert runner.alg.symmetry.use_mirror_loss and runner.alg.symmetry.mirror_loss_coeff == 0.5
    for p in runner.alg.actor.parameters():
        assert torch.isfinite(p).all()
    assert json.loads((tmp_path / "run.json").read_text())["settings"]["symmetry"] is True
    with pytest.raises(ValueError, match="needs symmetry"):
        RunSettings(mirror_loss_coef=1.0)


def test_max_init_level_spreads_the_starting_levels():
    levels = {}
    for top in (2, 6):
        settings = RunSettings(num_envs=32, terrain="curriculum-stairs", max_init_level=top)
        levels[top] = quiet(build_runner, settings, None).env.terrain_level
    assert levels[2].min() == 0 and levels[2].max() == 2  # the environment's default
    assert levels[6].min() == 0 and levels[6].max() == 6
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="max_init_level"):
            RunSettings(max_init_level=bad)
    settings = RunSettings(
        num_envs=4, terrain="curriculum-stairs", promote_distance=2.5, riser_start_share=0.25
    )
    env = quiet(build_runner, settings, None).env
    assert env.cfg.curriculum.promote_distance == 2.5  # reaches the environment
    assert env.cfg.curriculum.riser_start_share == 0.25


def test_reward_overrides_reach_the_environment_over_the_variants_weights(tmp_path):
    extra = {"tracking_sigma": 0.1, "weights": {"joint_torques": -1e-4}}
    settings = RunSettings(num_envs=4, terrain="flat", variant="no-energy", reward_overrides=extra)
    rewards = quiet(build_runner, settings, None).env.cfg.rewards
    assert rewards.tracking_sigma == 0.1 and rewards.weights["joint_torques"] == -1e-4
    assert rewards.weights["energy_legs"] == 0.0  # the variant's own weights stay
    assert rewards.weights["tracking_lin_vel"] == 1.0  # terms not named keep their defaults
    run_dir = tmp_path / "run"
    small = RunSettings(**{**vars(SMOKE), "reward_overrides": {"tracking_sigma": 0.1}})
    quiet(train, small, 1, run_dir)
    resumed = quiet(train, RunSettings(), 2, run_dir, resume=True)  # settings from run.json
    assert resumed.env.cfg.rewards.tracking_sigma == 0.1
    with pytest.raises(ValueError, match=r"reward_overrides\.tracking_sigmas"):
        RunSettings(reward_overrides={"tracking_sigmas": 0.1})
    with pytest.raises(ValueError, match="unknown reward terms"):
        RunSettings(reward_overrides={"weights": {"torque": -1.0}})
    with pytest.raises(ValueError, match="tracking_sigma must be > 0"):
        RunSettings(reward_overrides={"tracking_sigma": 0.0})


def test_a_resumed_curve_keeps_the_columns_it_was_started_with(tmp_path):
    quiet(train, SMOKE, 2, tmp_path)
    curve = tmp_path / "learning_curve.csv"
    with curve.open(newline="") as f:
        rows = list(csv.DictReader(f))
    old = [k for k in rows[0] if k != "estimator_policy_kl"]  # a curve from before the column
    with curve.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    quiet(train, SMOKE, 3, tmp_path, resume=True)
    with curve.open(newline="") as f:
        lines = list(csv.reader(f))
    assert lines[0] == old and len(lines) == 4
    assert all(len(line) == len(old) for line in lines)


def test_resuming_from_an_earlier_checkpoint_drops_the_curve_rows_after_it(tmp_path):
    quiet(train, SMOKE, 4, tmp_path)  # checkpoints 0-3, curve rows 0-3
    (tmp_path / "model_3.pt").unlink()  # e.g. the run was killed before its last save
    (tmp_path / "model_2.pt").unlink()
    quiet(train, SMOKE, 4, tmp_path, resume=True)  # from model_1: iterations 2 and 3 again
    with (tmp_path / "learning_curve.csv").open(newline="") as f:
        iterations = [int(row["iteration"]) for row in csv.DictReader(f)]
    assert iterations == [0, 1, 2, 3]


def test_checkpoint_of_another_layout_fails_with_the_sizes(trained, tmp_path):
    run_dir, _ = trained
    runner = quiet(build_runner, RunSettings(num_envs=8, terrain="flat", seed=1), None)
    # a different history length changes the 'history' group size
    from atros_wbc.sim import make_env

    runner.env = make_env(8, terrain="flat", observations={"history_length": 4})
    with pytest.raises(CheckpointError, match=r"obs/history: checkpoint 342 vs environment 228"):
        runner.load(str(latest_checkpoint(run_dir)))
    legged = quiet(build_runner, RunSettings(num_envs=8, variant="legged"), None)
    with pytest.raises(CheckpointError, match="variant 'hybrid', this run is 'legged'"):
        legged.load(str(latest_checkpoint(run_dir)))
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        runner.load(str(tmp_path / "bad.pt"))


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory):
    _, runner = trained
    out = tmp_path_factory.mktemp("policy")
    meta = policy_metadata(runner.env.cfg, "hybrid")
    quiet(export_policy, runner.alg.get_policy(), meta, out)
    return out, runner


def test_onnx_equals_the_torch_actor(exported):
    out, runner = exported
    actor = runner.alg.get_policy().eval()
    session = ort.InferenceSession(str(out / "policy.onnx"))
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(64, 57, generator=gen)
    history = torch.randn(64, 342, generator=gen)
    with torch.no_grad():
        expected = actor({"policy": obs, "history": history})
    actions, velocity, latent = session.run(None, {"obs": obs.numpy(), "history": history.numpy()})
    np.testing.assert_allclose(actions, expected.numpy(), atol=1e-5)
    assert velocity.shape == (64, 3) and latent.shape == (64, 16)
    np.testing.assert_allclose(np.linalg.norm(latent, axis=1), 1.0, atol=1e-5)


def test_runtime_from_metadata_reproduces_the_environment_actions(exported):
    out, runner = exported
    from atros_wbc.sim import make_env

    env = make_env(
        1, terrain="flat", seed=4, randomization={"enabled": False}, observations={"noise": False}
    )
    actor = runner.alg.get_policy().eval()
    runtime = PolicyRuntime(out)
    obs = env.get_observations()
    for _ in range(40):
        st = env.state
        robot = RobotState(
            time=0.0,
            quat=st.base_quat[0],
            gyro=st.base_ang_vel_b[0],
            accel=np.zeros(3),
            q=st.q[0],
            dq=st.dq[0],
            tau=st.tau[0],
        )
        np.testing.assert_allclose(
            runtime.observation(robot, env.commands[0]), obs["policy"][0].numpy(), atol=1e-5
        )
        with torch.no_grad():
            expected = actor(obs)[0].numpy()
        np.testing.assert_allclose(
            runtime.compute_action(robot, env.commands[0]), expected, atol=1e-4
        )
        obs, *_ = env.step(torch.from_numpy(expected[None]))
    command = runtime.motor_command(np.ones(16))
    np.testing.assert_allclose(command.dq[[3, 7, 11, 15]], 5.0)
    np.testing.assert_allclose(command.q[1], 0.8 + 0.25)
    env.close()


def test_runtime_rejects_missing_files(tmp_path):
    with pytest.raises(PolicyLoadError, match="policy file not found"):
        PolicyRuntime(tmp_path)


def test_variants_configure_the_same_pipeline_differently():
    from atros_wbc.policy.config import (
        LEGGED_INIT_STD,
        LEGGED_STEPPING_WEIGHTS,
        env_overrides,
        train_config,
    )
    from atros_wbc.sim.config import EnvConfig, with_overrides

    legged = with_overrides(EnvConfig(num_envs=1), env_overrides("legged"))
    hybrid = with_overrides(EnvConfig(num_envs=1), env_overrides("hybrid"))
    no_energy = with_overrides(EnvConfig(num_envs=1), env_overrides("no-energy"))
    assert legged.wheels_braked and not hybrid.wheels_braked
    for name, weight in LEGGED_STEPPING_WEIGHTS.items():
        assert legged.rewards.weights[name] == weight != 0.0
        assert hybrid.rewards.weights[name] == 0.0 == no_energy.rewards.weights[name]
    assert legged.commands.initial_ranges[0] == (-1.0, 1.0)
    assert no_energy.rewards.weights["energy_legs"] == 0.0 < -hybrid.rewards.weights["energy_legs"]
    std = {
        v: train_config(v)["actor"]["distribution_cfg"]["init_std"] for v in ("hybrid", "legged")
    }
    assert std == {"hybrid": 0.5, "legged": LEGGED_INIT_STD}
    with pytest.raises(ValueError, match="unknown variant"):
        env_overrides("wheeled")


def test_staged_curve_follows_init_from_through_every_stage(tmp_path):
    from atros_wbc.policy.card import staged_curve

    def run(name, init_from, rows, extra=()):
        d = tmp_path / name
        d.mkdir()
        (d / "run.json").write_text(json.dumps({"settings": {}, "init_from": init_from}))
        fields = ["iteration", "env_steps", "wall_time_s", *extra]
        lines = [",".join(fields)] + [",".join(str(v) for v in r) for r in rows]
        (d / "learning_curve.csv").write_text("\n".join(lines) + "\n")
        return d

    run("a", None, [(i, 100 * (i + 1), 10.0 * (i + 1)) for i in range(5)])
    run(
        "b",
        str(tmp_path / "a" / "model_3.pt"),
        [(i, 50 * (i + 1), 5.0 * (i + 1)) for i in range(4)],
    )
    c = run("c", str(tmp_path / "b" / "model_2.pt"), [(0, 10, 1.0, 0.5), (1, 20, 2.0, 0.4)],
            extra=("estimator_policy_kl",))  # fmt: skip
    stages, rows = staged_curve(c, 1)
    assert stages == ["`a` (4 iterations)", "`b` (3 iterations)", "`c` (2 iterations)"]
    assert [r["iteration"] for r in rows] == list(range(9))
    assert rows[-1]["env_steps"] == 400 + 150 + 20
    assert rows[-1]["wall_time_s"] == pytest.approx(40.0 + 15.0 + 2.0)
    assert rows[-1]["estimator_policy_kl"] == 0.4 and "estimator_policy_kl" not in rows[0]
    with pytest.raises(FileNotFoundError, match=r"no learning_curve\.csv"):
        staged_curve(tmp_path / "missing", 0)


def test_an_interrupted_export_is_refused_by_every_loader(exported, tmp_path):
    """policy.json carries policy.onnx's SHA-256 and is renamed into place last: a network
    that is not the one the metadata describes (an export cut between two renames) is refused
    by the runtime and the batched evaluation alike, with one line."""
    import shutil

    from atros_wbc.policy.evaluate import evaluate_policy

    out, _ = exported
    meta = json.loads((out / "policy.json").read_text())
    assert len(meta["onnx_sha256"]) == 64
    assert not list(out.glob(".*.tmp"))  # no temporary file left
    mixed = tmp_path / "mixed"
    shutil.copytree(out, mixed)
    (mixed / "policy.json").write_text(json.dumps({**meta, "onnx_sha256": "0" * 64}))
    with pytest.raises(PolicyLoadError, match="an export was interrupted or mixed"):
        PolicyRuntime(mixed)
    with pytest.raises(PolicyLoadError, match="SHA-256 differs"):
        evaluate_policy(mixed, "flat", episodes=1)
    PolicyRuntime(out)  # the intact export loads


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m["motor"]["kp"].__setitem__(0, float("nan")), "motor.kp is not finite"),
        (lambda m: m["motor"].__setitem__("kp", m["motor"]["kp"][:12]), "motor.kp: has 12 entries"),
        (lambda m: m["action"].__setitem__("scale", [1.0] * 12), "action.scale: has 12 entries"),
        (lambda m: m["motor"].pop("kd"), "motor: 'kd' is a required property"),
        (lambda m: m["motor"]["kd"].__setitem__(3, -1.0), "motor.kd has negative entries"),
        (lambda m: m["motor"]["kp"].__setitem__(1, 0.0), "motor.kp must be > 0 on joints"),
        (lambda m: m.__setitem__("format_version", 1), "format_version 1, this runtime reads 2"),
        (lambda m: m["observation"].__setitem__("history_order", "newest_first"), "history_order"),
        (lambda m: m["observation"]["terms"][0].__setitem__("dim", 4), "command has dim 4"),
        (lambda m: m["observation"].__setitem__("dim", 58), "add up to 57, dim says 58"),
        (lambda m: m["command"]["ranges"][0].__setitem__(0, 3.0), "command.ranges has a range"),
        (lambda m: m.pop("world"), "'world' is a required property"),
        (lambda m: m.__setitem__("physics_dt", 0.003), "not a whole number of physics_dt"),
    ],
)
def test_bad_policy_metadata_is_refused_naming_the_field(tmp_path, change, message):
    import shutil
    from pathlib import Path

    shipped = Path(__file__).resolve().parents[2] / "assets" / "policies" / "hybrid"
    policy = tmp_path / "policy"
    shutil.copytree(shipped, policy)
    meta = json.loads((policy / "policy.json").read_text())
    change(meta)
    (policy / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyLoadError, match=message.replace("(", r"\(")):
        PolicyRuntime(policy)
    (policy / "policy.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match="is not valid JSON"):
        PolicyRuntime(policy)


def test_desired_kl_steers_the_adaptive_step_and_is_checked():
    """The run's desired_kl reaches PPO's adaptive schedule, and its learning rate shrinks
    after an update whose KL exceeded twice the target (rsl-rl's rule)."""
    small = RunSettings(**{**vars(SMOKE), "desired_kl": 1e-6})
    runner = quiet(build_runner, small, None)
    assert runner.alg.desired_kl == 1e-6
    before = runner.alg.learning_rate
    quiet(runner.learn, 1)
    assert runner.alg.learning_rate < before
    for bad in (0.0, -0.01, math.inf):
        with pytest.raises(ValueError, match="desired_kl"):
            RunSettings(**{**vars(SMOKE), "desired_kl": bad})
