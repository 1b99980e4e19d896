"""Recipes: a tiny one end to end, resumed after a kill, skipped once done, never run into a
folder that holds another run."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from atros_wbc.policy.recipes import (
    RECIPES,
    TINY,
    RecipeError,
    continue_stage,
    run_recipe,
    samples,
    snapshot_stage,
)
from atros_wbc.policy.train import build_runner, train
from atros_wbc.sim.config import with_overrides

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))

import snapshot as snapshot_cli  # noqa: E402
import train as train_cli  # noqa: E402

LEGGED_TRAIN = RECIPES["legged"].stages[0].settings


def curve_iterations(stage_dir: Path) -> list[int]:
    lines = (stage_dir / "learning_curve.csv").read_text().splitlines()[1:]
    return [int(line.split(",")[0]) for line in lines]


def test_tiny_recipe_runs_every_stage_and_hands_each_checkpoint_on(tmp_path):
    final = run_recipe(TINY, tmp_path / "run")
    first, second = TINY.stage_dirs(tmp_path / "run")
    assert final.parent == second
    for stage, stage_dir in zip(TINY.stages, (first, second), strict=True):
        record = json.loads((stage_dir / "stage.json").read_text())
        assert record["stage"] == stage.name and record["iterations"] == stage.iterations
        assert curve_iterations(stage_dir) == list(range(stage.iterations))
        run = json.loads((stage_dir / "run.json").read_text())
        assert run["settings"]["terrain"] == stage.settings.terrain
    run = json.loads((second / "run.json").read_text())
    assert run["init_from"] == str(
        first / json.loads((first / "stage.json").read_text())["final_checkpoint"]
    )
    assert run["action_std"] == 0.8
    # done stages are skipped: nothing is rewritten
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    assert run_recipe(TINY, tmp_path / "run") == final
    after = {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    assert before == after


def test_a_killed_stage_resumes_bit_identical(tmp_path):
    whole = run_recipe(TINY, tmp_path / "whole")
    # a kill after the second stage's first checkpoint: its folder holds model_0 only
    run_dir = tmp_path / "killed"
    first_dir, second_dir = TINY.stage_dirs(run_dir)
    first_final = run_recipe(replace(TINY, stages=TINY.stages[:1]), run_dir)
    stage = TINY.stages[1]
    train(stage.settings, 1, second_dir, init_from=first_final, action_std=stage.action_std)
    assert not (second_dir / "stage.json").exists()
    resumed = run_recipe(TINY, run_dir)
    a, b = (torch.load(p, weights_only=False) for p in (whole, resumed))
    for part in ("actor_state_dict", "critic_state_dict"):
        assert a[part].keys() == b[part].keys()
        assert all(torch.equal(a[part][k], b[part][k]) for k in a[part]), part
    assert a["iter"] == b["iter"]


@pytest.mark.slow
def test_the_hybrid_recipes_train_stage_resumes_bit_identical(tmp_path):
    """The recipe's own settings (stair grid, mirrored batches and mirror loss, riser starts,
    heading and turn-in-place commands, the drive-train randomization, two learner threads)
    on 16 environments: six iterations straight equal four, a kill and a resume."""
    settings = replace(RECIPES["hybrid"].stages[0].settings, num_envs=16, save_interval=2)
    train(settings, 6, tmp_path / "whole")
    train(settings, 4, tmp_path / "part")
    train(settings, 6, tmp_path / "part", resume=True)
    a, b = (torch.load(tmp_path / p / "model_5.pt", weights_only=False) for p in ("whole", "part"))
    for part in ("actor_state_dict", "critic_state_dict", "estimator_state_dict"):
        flat_a, flat_b = _tensors(a[part]), _tensors(b[part])
        assert flat_a.keys() == flat_b.keys() and flat_a, part
        assert all(torch.equal(flat_a[k], flat_b[k]) for k in flat_a), part
    assert a["env_state"]["terrain_seed"] == b["env_state"]["terrain_seed"]
    assert (
        a["env_state"]["buffers"]["terrain_level"] == b["env_state"]["buffers"]["terrain_level"]
    ).all()


def _tensors(state, prefix: str = "") -> dict:
    """Every tensor of a nested state dict by its dotted path."""
    out = {}
    for key, value in state.items():
        if isinstance(value, dict):
            out.update(_tensors(value, f"{prefix}{key}."))
        elif isinstance(value, torch.Tensor):
            out[f"{prefix}{key}"] = value
    return out


def test_a_folder_of_another_run_is_refused(tmp_path):
    run_dir = tmp_path / "run"
    first_dir = TINY.stage_dirs(run_dir)[0]
    other = replace(TINY.stages[0].settings, seed=9)
    train(other, 1, first_dir)
    with pytest.raises(RecipeError, match="other settings"):
        run_recipe(TINY, run_dir)


def test_recipes_cover_the_variants_and_the_cli_checks_its_input(capsys):
    assert {"hybrid", "no-energy", "legged"} <= set(RECIPES)
    assert (
        RECIPES["hybrid"].command
        == "python experiments/train.py --recipe hybrid --run-dir runs/hybrid"
    )
    for name in ("hybrid", "no-energy", "legged"):  # a variant's recipe trains that variant
        assert {s.settings.variant for s in RECIPES[name].stages} == {name}
    assert train_cli.main(["--recipe", "gourmet"]) == 2
    assert "unknown recipe 'gourmet'" in capsys.readouterr().err
    assert train_cli.main(["--recipe", "tiny", "--resume", "runs/x"]) == 2
    assert "drop --resume" in capsys.readouterr().err


def test_a_second_training_seed_shifts_every_stage_seed_and_nothing_else(tmp_path, monkeypatch):
    """``with_seed(recipe, k)``: the same stages, budget and settings, each stage's seed shifted
    by ``k * SEED_STRIDE``, named ``<name>-seed<k>``; ``train.py --recipe NAME --seed k`` runs it
    in ``runs/<name>-seed<k>``; the card names the seeded recipe's command."""
    import json

    from atros_wbc.policy.card import recipe_line
    from atros_wbc.policy.recipes import SEED_STRIDE, with_seed

    for name in ("hybrid", "no-energy", "legged"):
        recipe = RECIPES[name]
        seeded = with_seed(recipe, 1)
        assert with_seed(recipe, 0) is recipe and seeded.seed == 1
        assert seeded.run_name == f"{name}-seed1" and recipe.run_name == name
        assert seeded.command == (
            f"python experiments/train.py --recipe {name} --seed 1 --run-dir runs/{name}-seed1"
        )
        assert samples(seeded) == samples(recipe)
        for a, b in zip(seeded.stages, recipe.stages, strict=True):
            assert a.settings.seed == b.settings.seed + SEED_STRIDE
            assert replace(a.settings, seed=b.settings.seed) == b.settings
            assert (a.name, a.iterations, a.action_std, a.init_env) == (
                b.name, b.iterations, b.action_std, b.init_env
            )  # fmt: skip
        # no two seed indices share a stage seed
        seeds = [s.settings.seed for k in range(3) for s in with_seed(recipe, k).stages]
        assert len(set(seeds)) == len(seeds)
        polish = {"settings": json.loads(json.dumps(asdict(seeded.stages[-1].settings)))}
        assert f"from scratch: `{seeded.command}`" in recipe_line(polish)
    with pytest.raises(ValueError, match="seeded already"):
        with_seed(with_seed(TINY, 1), 2)
    with pytest.raises(ValueError, match=">= 0"):
        with_seed(TINY, -1)
    # the CLI: --seed picks the seeded recipe and its folder
    ran = []
    monkeypatch.setattr(train_cli, "run_recipe", lambda r, d: ran.append((r, d)) or d)
    monkeypatch.chdir(tmp_path)
    assert train_cli.main(["--recipe", "tiny", "--seed", "2"]) == 0
    assert ran == [(with_seed(TINY, 2), Path("runs") / "tiny-seed2")]
    assert train_cli.main(["--recipe", "tiny"]) == 0
    assert ran[-1] == (TINY, Path("runs") / "tiny")


def test_a_used_run_folder_needs_resume(tmp_path, capsys):
    settings = TINY.stages[0].settings
    train(settings, 1, tmp_path / "run")
    curve = (tmp_path / "run" / "learning_curve.csv").read_text()
    with pytest.raises(FileExistsError, match="holds a training run already"):
        train(settings, 2, tmp_path / "run")
    assert (tmp_path / "run" / "learning_curve.csv").read_text() == curve
    code = train_cli.main(
        ["--num-envs", "8", "--iterations", "1", "--run-dir", str(tmp_path / "run")]
    )
    assert code == 2
    assert "--resume it, or give a new --run-dir" in capsys.readouterr().err


def test_the_hybrid_recipe_is_short_and_its_ablations_differ_in_one_thing():
    """The issue's contract: at most 3 stages and 40 M samples; ``no-energy`` and ``legged``
    are the same stages, budget, randomization and seeds, with the variant as the one
    difference."""
    hybrid = RECIPES["hybrid"]
    assert 1 <= len(hybrid.stages) <= 3
    assert 30_000_000 <= samples(hybrid) <= 40_000_000
    assert samples(hybrid) == sum(s.iterations * 256 * 24 for s in hybrid.stages)
    assert not hybrid.stages[0].init_env and hybrid.stages[0].action_std is None  # from scratch
    for name in ("no-energy", "legged"):
        ablation = RECIPES[name]
        assert [s.name for s in ablation.stages] == [s.name for s in hybrid.stages]
        assert samples(ablation) == samples(hybrid)
        for a, h in zip(ablation.stages, hybrid.stages, strict=True):
            assert (a.iterations, a.action_std, a.init_env) == (
                h.iterations,
                h.action_std,
                h.init_env,
            )
            differs = {
                f.name
                for f in fields(h.settings)
                if getattr(a.settings, f.name) != getattr(h.settings, f.name)
            }
            assert differs == {"variant"}, (name, differs)
    # each ablation trains on the hybrid's rewards with its variant's weights kept over them:
    # the polish stage's charge for lifted wheels is the hybrid's, a braked-wheel robot walks
    from atros_wbc.policy.config import ENERGY_TERMS, LEGGED_OFF_WEIGHTS, LEGGED_STEPPING_WEIGHTS
    from atros_wbc.policy.train import run_rewards

    for h, n, g in zip(
        *(RECIPES[r].stages for r in ("hybrid", "no-energy", "legged")), strict=True
    ):
        hybrid_w, no_energy_w, legged_w = (run_rewards(s.settings).weights for s in (h, n, g))
        assert {k for k in hybrid_w if no_energy_w[k] != hybrid_w[k]} == {
            k for k in ENERGY_TERMS if hybrid_w[k] != 0.0
        }
        assert all(no_energy_w[k] == 0.0 for k in ENERGY_TERMS)
        legged_own = {**LEGGED_STEPPING_WEIGHTS, **LEGGED_OFF_WEIGHTS}
        assert {k: legged_w[k] for k in legged_own} == legged_own
    assert run_rewards(hybrid.stages[-1].settings).weights["needless_lift"] < 0.0
    # the recipe's settings survive run.json (JSON lists where the settings hold tuples)
    from atros_wbc.policy.train import RunSettings

    for stage in hybrid.stages:
        saved = json.loads(json.dumps(asdict(stage.settings)))
        assert RunSettings(**saved) == stage.settings
    # the randomization reaches the model errors the issue names
    randomization = hybrid.stages[0].settings.randomization_overrides
    assert randomization["wheel_friction_nm"][1] >= 0.3
    assert randomization["wheel_radius_m"] == (-0.002, 0.002)
    assert {"leg_friction_nm", "leg_damping", "armature_scale"} <= set(randomization)
    # every stage trains over the final command ranges (no curriculum left to widen them), on
    # the same rewards: the recipe's, not a patch per stage
    from atros_wbc.sim.config import CommandConfig, RewardConfig

    for stage in hybrid.stages:
        commands = with_overrides(CommandConfig(), stage.settings.command_overrides)
        assert not commands.curriculum and commands.initial_ranges == CommandConfig().final_ranges
        rewards = with_overrides(RewardConfig(), stage.settings.reward_overrides)
        assert rewards.weights["steering_trot"] > 0.0 and rewards.weights["steering_steps"] > 0.0
        # sideways commands of their own and a lateral kernel of its own (the third run's
        # lateral ratio stayed at 0.00-0.02 without them)
        assert rewards.weights["tracking_lat_vel"] > 0.0
        # and each step's sideways stride (the fourth run stepped in place without it)
        assert rewards.weights["steering_stride"] > 0.0
        assert commands.lateral_fraction > 0.0 and commands.spin_fraction > 0.0
        # turns while driving with no sideways part, and a narrow yaw kernel under turns
        assert commands.drive_fraction > 0.0 and rewards.weights["tracking_ang_vel_fine"] > 0.0
        assert rewards.step_posture_scale == 0.1
    # train: every turn is a steering command to the stepping terms, driving too (beyond vx's
    # range), a lifted wheel is free and a turn at speed is paid as any turn; polish: the same
    # rewards but for those three, turns in place only, lifted wheels under a straight command
    # charged and the narrow yaw kernel once more under turns from walking pace up
    train_rewards, polish_rewards = (
        with_overrides(RewardConfig(), s.settings.reward_overrides) for s in hybrid.stages
    )
    assert train_rewards.steer_spin_max_speed > max(abs(v) for v in commands.final_ranges[0])
    assert train_rewards.weights["needless_lift"] == 0.0
    assert train_rewards.weights["tracking_ang_vel_driving"] == 0.0
    assert polish_rewards.steer_spin_max_speed == RewardConfig().steer_spin_max_speed <= 0.3
    assert polish_rewards.weights["needless_lift"] < 0.0
    assert polish_rewards.weights["tracking_ang_vel_driving"] > 0.0
    assert polish_rewards.turn_drive_min_speed == 0.5
    assert (
        replace(
            polish_rewards,
            steer_spin_max_speed=train_rewards.steer_spin_max_speed,
            turn_drive_min_speed=train_rewards.turn_drive_min_speed,
            weights={
                **polish_rewards.weights,
                "needless_lift": 0.0,
                "tracking_ang_vel_driving": 0.0,
            },
        )
        == train_rewards
    )
    # the polish's commands: the train stage's with a share turning at speed, taken from the
    # drive, sideways and free draws; the turns in place and the stair commands as trained
    train_commands, polish_commands = (
        with_overrides(CommandConfig(), s.settings.command_overrides) for s in hybrid.stages
    )
    assert train_commands.turn_drive_fraction == 0.0 < polish_commands.turn_drive_fraction
    assert polish_commands.turn_drive_min_speed == polish_rewards.turn_drive_min_speed
    assert replace(
        polish_commands,
        drive_fraction=train_commands.drive_fraction,
        lateral_fraction=train_commands.lateral_fraction,
        turn_drive_fraction=0.0,
    ) == replace(train_commands, turn_drive_min_speed=polish_commands.turn_drive_min_speed)
    # `train.py --stage NAME` takes a recipe stage; the first starts from scratch
    first = hybrid.stages[0]
    assert train_cli.stage_start(first.name) == (first, None)


def test_a_snapshot_continues_its_stage_in_a_fresh_run_folder(tmp_path, capsys):
    """A stage's committed snapshot (policy-only checkpoint, curve, run.json) continues in
    another run folder, e.g. a fresh clone's: the stage goes on from the snapshot's iteration
    with every episode restarted, which its run.json records; a snapshot never overwrites."""
    first_stage = replace(TINY, stages=TINY.stages[:1])
    first_final = run_recipe(first_stage, tmp_path / "old")
    stage = TINY.stages[1]
    old_second = TINY.stage_dirs(tmp_path / "old")[1]
    train(stage.settings, 1, old_second, init_from=first_final, action_std=stage.action_std)
    snap = tmp_path / "snap"
    (kept,) = snapshot_stage(old_second, snap)
    state = torch.load(kept, weights_only=False)
    assert "env_state" not in state and state["iter"] == 0 and "optimizer_state_dict" in state
    assert curve_iterations(snap) == [0]
    assert json.loads((snap / "run.json").read_text())["snapshot_of"] == [old_second.as_posix()]
    with pytest.raises(FileExistsError):
        snapshot_stage(old_second, snap)  # that checkpoint is there already
    assert snapshot_cli.main([str(old_second), str(snap)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert snapshot_cli.main([str(old_second), str(snap), "--iterations", "7"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    with pytest.raises(RecipeError, match="another run"):
        snapshot_stage(TINY.stage_dirs(tmp_path / "old")[0], snap)

    new = tmp_path / "new"
    with pytest.raises(RecipeError, match="not done"):
        continue_stage(TINY, new, snap)  # the flat stage comes first
    run_recipe(first_stage, new)
    assert train_cli.main(["--continue-from", str(snap)]) == 2  # a recipe's stage only
    assert "--recipe" in capsys.readouterr().err
    stage_dir = continue_stage(TINY, new, snap)
    with pytest.raises(RecipeError, match="holds a run"):
        continue_stage(TINY, new, snap)
    with pytest.warns(RuntimeWarning, match="policy-only"):
        final = run_recipe(TINY, new)
    assert final == stage_dir / "model_1.pt"
    assert curve_iterations(stage_dir) == [0, 1]
    (entry,) = json.loads((stage_dir / "run.json").read_text())["continuations"]
    assert entry["iteration"] == 1 and entry["environment"] == "restarted"
    assert entry["curricula"] == "kept"  # the stair tiles are a grid of levels


def test_a_policy_only_checkpoint_keeps_the_terrain_curricula(tmp_path):
    """On a terrain grid the policy-only checkpoint carries each environment's level and
    column, and a continuation from it starts every robot there, not at the first levels."""
    settings = replace(LEGGED_TRAIN, num_envs=8, save_interval=1, num_steps_per_env=4)
    runner = train(settings, 2, tmp_path / "run")
    runner.env.terrain_level[:] = np.arange(8) % runner.env.grid.num_levels  # as if promoted
    runner.save(str(tmp_path / "run" / "model_2.pt"))
    (kept,) = snapshot_stage(tmp_path / "run", tmp_path / "snap", [2])
    assert kept.name == "model_2.pt" and curve_iterations(tmp_path / "snap") == [0, 1]
    # an older checkpoint kept afterwards cuts no rows off the curve
    (older,) = snapshot_stage(tmp_path / "run", tmp_path / "snap", [0])
    assert older.name == "model_0.pt" and curve_iterations(tmp_path / "snap") == [0, 1]
    fresh = build_runner(settings, tmp_path / "fresh")
    assert not np.array_equal(fresh.env.terrain_level, runner.env.terrain_level)
    seen = []
    restart = fresh.env.load_curriculum_state

    def restarted(curricula):  # the random state the restarted episodes draw from
        seen.append(fresh.env.rng.bit_generator.state)
        restart(curricula)

    fresh.env.load_curriculum_state = restarted
    with pytest.warns(RuntimeWarning, match="curricula kept"):
        fresh.load(str(tmp_path / "snap" / "model_2.pt"))
    assert fresh.continued["curricula"] == "kept" and fresh.current_learning_iteration == 3
    np.testing.assert_array_equal(fresh.env.terrain_level, runner.env.terrain_level)
    np.testing.assert_array_equal(fresh.env.terrain_col, runner.env.terrain_col)
    # the environment's random stream goes on from the saved state, not from its seed again
    saved_rng = torch.load(tmp_path / "snap" / "model_2.pt", weights_only=False)["curricula"]["rng"]
    assert (
        saved_rng
        == torch.load(tmp_path / "run" / "model_2.pt", weights_only=False)["env_state"]["rng"]
    )
    assert saved_rng != build_runner(settings, tmp_path / "other").env.rng.bit_generator.state
    assert seen == [saved_rng]


def test_a_continuation_staggers_its_restarted_episodes_once(tmp_path, monkeypatch):
    """After a policy-only checkpoint every episode restarts: the first learn call staggers
    them (random episode lengths, as a fresh run), the later chunks of the same run do not."""
    from atros_wbc.policy.runner import PRPNRunner

    stage = TINY.stages[0]
    train(stage.settings, 1, tmp_path / "run")
    snapshot_stage(tmp_path / "run", tmp_path / "snap")
    continue_stage(replace(TINY, stages=TINY.stages[:1]), tmp_path / "new", tmp_path / "snap")
    calls = []
    learn = PRPNRunner.learn

    def recorded(self, n, init_at_random_ep_len=False):
        calls.append(init_at_random_ep_len)
        learn(self, n, init_at_random_ep_len)

    monkeypatch.setattr(PRPNRunner, "learn", recorded)
    stage_dir = TINY.stage_dirs(tmp_path / "new")[0]
    with pytest.warns(RuntimeWarning, match="policy-only"):
        runner = train(stage.settings, 2, stage_dir, resume=True)
    runner.learn_until(3)
    assert calls == [True, False]
