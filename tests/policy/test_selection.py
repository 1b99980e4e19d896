"""Screening: its own seeds, the checkpoints it is asked for, the neighbours of a choice."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from atros_wbc.policy import selection
from atros_wbc.policy.evaluate import evaluate_policy, yaw_response
from atros_wbc.policy.export import export_checkpoint
from atros_wbc.policy.metadata import read_metadata, wheels_braked
from atros_wbc.policy.selection import (
    ROLLING_TARGETS,
    SCREEN_COURSES,
    SCREEN_SEED,
    SHIP_COURSES,
    SHIP_TARGETS,
    TRACKING_COURSES,
    TRACKING_SPEED,
    choose_checkpoint,
    curriculum_levels,
    neighbours,
    reward_rates,
    run_name,
    saved_iterations,
    screen_checkpoint,
    screen_run,
    target_misses,
)
from atros_wbc.policy.train import RunSettings, train

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))

import screen as screen_cli  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("screen") / "run"
    settings = RunSettings(num_envs=8, terrain="flat", save_interval=2, num_steps_per_env=8)
    train(settings, 4, run_dir)
    return run_dir


def export_dir(run_dir: Path, iteration: int) -> Path:
    """``run_dir``'s checkpoint ``iteration`` exported next to the run."""
    out = run_dir.parent / f"export_{iteration}"
    if not out.exists():
        export_checkpoint(run_dir, out, f"model_{iteration}.pt")
    return out


def test_saved_iterations_and_neighbours(tiny_run):
    saved = saved_iterations(tiny_run)
    assert saved == sorted(saved) and 2 in saved
    assert neighbours(tiny_run, 2) == (saved[saved.index(2) - 1], saved[saved.index(2) + 1])
    assert neighbours(tiny_run, saved[0])[0] is None
    assert neighbours(tiny_run, saved[-1])[1] is None


@pytest.mark.slow
def test_screening_scores_every_course_on_its_own_seeds(tiny_run, capsys):
    with pytest.raises(ValueError, match="screening seeds start at 1000"):
        screen_run(tiny_run, [2], episodes=1, seed=0)
    rows = screen_run(tiny_run, [2], episodes=1, seed=SCREEN_SEED)
    assert [r["iteration"] for r in rows] == [2]
    for course, segment in SCREEN_COURSES:
        assert 0.0 <= rows[0][f"{course} {segment}"] <= 1.0
        assert 0.0 <= rows[0][f"{course} course"] <= rows[0][f"{course} {segment}"]
        assert 0.0 <= rows[0][f"{course} falls"] <= 1.0
    assert screen_cli.main([str(tiny_run), "--iterations", "3,99"]) == 2
    assert "no checkpoint for iterations [99]" in capsys.readouterr().err
    assert screen_cli.main([str(tiny_run), "--seed", "5"]) == 2
    assert "screening seeds start at 1000" in capsys.readouterr().err
    # a subset of the courses: only its columns, in the order given; an unknown one refused
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "1",
                            "--courses", "stairs"]) == 0  # fmt: skip
    table = capsys.readouterr().out
    assert "| iteration | stairs ascent | stairs course | stairs falls |" in table
    assert "stairs_down" not in table
    # flat tracking on request: its speed error in m/s, on the nominal model at 1.5 m/s
    rows = screen_run(tiny_run, [2], episodes=2, seed=SCREEN_SEED, courses=(("flat", "tracking"),))
    assert ("flat", "tracking") in TRACKING_COURSES
    nominal = evaluate_policy(
        export_dir(tiny_run, 2), "flat", 2, seed=SCREEN_SEED, speed=TRACKING_SPEED,
        perturbation={"enabled": False},
    )  # fmt: skip
    assert rows[0]["flat speed error"] == pytest.approx(nominal["speed_error_mps"], abs=1e-9)
    assert rows[0]["flat speed error"] > 0.0
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "1",
                            "--courses", "flat"]) == 0  # fmt: skip
    table = capsys.readouterr().out
    assert "| iteration | flat speed error | flat falls |" in table and " m/s |" in table
    # the turning response: the weaker direction's yaw rate, in the commanded sense
    rows = screen_run(tiny_run, [2], episodes=2, seed=SCREEN_SEED, courses=(("yaw", "turning"),))
    right, left = yaw_response(export_dir(tiny_run, 2), yaw_rates=(-1.0, 1.0), episodes=2,
                               seed=SCREEN_SEED)  # fmt: skip
    weaker = min(-right["yaw_rate"], left["yaw_rate"])
    assert rows[0]["yaw response"] == pytest.approx(weaker, abs=1e-9)
    assert 0.0 <= rows[0]["yaw falls"] <= 1.0
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "1",
                            "--courses", "yaw"]) == 0  # fmt: skip
    assert "| iteration | yaw response | yaw falls |" in capsys.readouterr().out
    assert screen_cli.main([str(tiny_run), "--courses", "stairs,slope"]) == 2
    assert "--courses 'stairs,slope': valid courses are stairs" in capsys.readouterr().err


def test_steep_screen_scores_the_forwards_ascent_of_its_own_flight(tiny_run, capsys):
    """``steep``: the forwards ascent of 15 cm risers on 0.27 m treads, randomized, on
    screening seeds; a flight between the reported steep ones (0.26 and 0.28 m treads)."""
    from atros_wbc.policy.selection import STEEP_FLIGHT
    from atros_wbc.report import GEOMETRIES

    assert (STEEP_FLIGHT.riser, STEEP_FLIGHT.tread) == (0.15, 0.27)
    assert (STEEP_FLIGHT.riser, STEEP_FLIGHT.tread) not in GEOMETRIES
    rows = screen_run(
        tiny_run, [2], episodes=2, seed=SCREEN_SEED, courses=(("steep", "steep ascent"),)
    )
    direct = evaluate_policy(export_dir(tiny_run, 2), "stairs", 2, seed=SCREEN_SEED,
                             stairs=STEEP_FLIGHT)  # fmt: skip
    assert rows[0]["steep ascent"] == pytest.approx(direct["ascent_completed"], abs=1e-12)
    assert rows[0]["steep falls"] == pytest.approx(direct["fall_rate"], abs=1e-12)
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "1",
                            "--courses", "steep"]) == 0  # fmt: skip
    assert "| iteration | steep ascent | steep falls |" in capsys.readouterr().out


def test_steering_screen_scores_the_weakest_turn_and_lateral_response(tiny_run, capsys):
    """``steer``: the smallest yaw ratio of the turns (in place and at 1 m/s, both ways) and
    the smaller lateral ratio, from the tracking protocol on screening seeds."""
    from atros_wbc.policy.selection import STEERING_COMMANDS
    from atros_wbc.policy.tracking import command_tracking

    rows = screen_run(tiny_run, [2], episodes=4, seed=SCREEN_SEED, courses=(("steer", "steering"),))
    table = command_tracking(
        export_dir(tiny_run, 2), randomized=True, episodes=4, seed=SCREEN_SEED,
        commands=STEERING_COMMANDS,
    )  # fmt: skip
    yaw = min(r["ratio_wz"] for r in table if r["command_wz"] != 0.0)
    lateral = min(r["ratio_vy"] for r in table if r["command_vy"] != 0.0)
    assert rows[0]["steer yaw ratio"] == pytest.approx(yaw, abs=1e-9)
    assert rows[0]["steer lateral ratio"] == pytest.approx(lateral, abs=1e-9)
    assert 0.0 <= rows[0]["steer falls"] <= 1.0
    assert {c[2] for c in STEERING_COMMANDS} >= {-1.0, 1.0}
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "4",
                            "--courses", "steer"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "| iteration | steer yaw ratio | steer lateral ratio | steer falls |" in out


def test_rolling_screen_scores_the_largest_lifted_share_and_the_cot_at_1_mps(tiny_run, capsys):
    """``roll``: straight commands at 0.5-1.5 m/s, the largest share of time with a wheel off
    the ground and the electrical cost of transport at 1 m/s, from the tracking protocol."""
    from atros_wbc.policy.selection import ROLLING_COMMANDS
    from atros_wbc.policy.tracking import command_tracking

    rows = screen_run(tiny_run, [2], episodes=4, seed=SCREEN_SEED, courses=(("roll", "rolling"),))
    table = command_tracking(
        export_dir(tiny_run, 2), randomized=True, episodes=4, seed=SCREEN_SEED,
        commands=ROLLING_COMMANDS,
    )  # fmt: skip
    assert all(vy == 0.0 and wz == 0.0 for _, vy, wz in ROLLING_COMMANDS)
    assert rows[0]["roll lifted share"] == pytest.approx(max(r["lifted_share"] for r in table))
    at_1 = next(r for r in table if r["command_vx"] == 1.0)
    assert rows[0]["roll cot elec"] == pytest.approx(at_1["cot_elec"], nan_ok=True)
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "4",
                            "--courses", "roll"]) == 0  # fmt: skip
    assert (
        "| iteration | roll lifted share | roll cot elec | roll falls |" in capsys.readouterr().out
    )


@pytest.mark.slow
def test_targets_screen_scores_both_ends_of_the_steering_bands(tiny_run, capsys):
    """``targets``: every target turn (0.5-1.5 rad/s both ways at 0-1.5 m/s), sideways
    command (0.3, 0.5 m/s both ways) and straight command (0.5-2 m/s); the smallest and largest
    yaw and lateral ratios, the largest forward RMSE at 0.5-1.5 m/s, the ratio at 2 m/s and the
    largest yaw drift straight ahead.
    ``targets_nominal``: the same on the nominal model (no randomization, no observation noise),
    beside it in one row."""
    from atros_wbc.policy.selection import TARGET_COMMANDS
    from atros_wbc.policy.tracking import command_tracking

    assert len(TARGET_COMMANDS) == 4 * 3 * 2 + 4 + 4
    assert {vx for vx, _, wz in TARGET_COMMANDS if wz} == {0.0, 0.5, 1.0, 1.5}
    courses = (("targets", "steering targets"), ("targets_nominal", "steering targets, nominal"))
    rows = screen_run(tiny_run, [2], episodes=4, seed=SCREEN_SEED, courses=courses)
    for randomized, course in ((True, "targets"), (False, "targets_nominal")):
        table = command_tracking(
            export_dir(tiny_run, 2), randomized=randomized, episodes=4, seed=SCREEN_SEED,
            commands=TARGET_COMMANDS,
        )  # fmt: skip
        yaw = [r["ratio_wz"] for r in table if r["command_wz"] != 0.0]
        lateral = [r["ratio_vy"] for r in table if r["command_vy"] != 0.0]
        assert rows[0][f"{course} yaw ratio min"] == pytest.approx(min(yaw))
        assert rows[0][f"{course} yaw ratio max"] == pytest.approx(max(yaw))
        assert rows[0][f"{course} lateral ratio min"] == pytest.approx(min(lateral))
        assert rows[0][f"{course} lateral ratio max"] == pytest.approx(max(lateral))
        straight = {r["command_vx"]: r for r in table if r["command_vy"] == r["command_wz"] == 0}
        assert sorted(straight) == [0.5, 1.0, 1.5, 2.0]
        rmse = max(straight[vx]["lin_rmse_mps"] for vx in (0.5, 1.0, 1.5))
        assert rows[0][f"{course} forward rmse max"] == pytest.approx(rmse)
        assert rows[0][f"{course} top speed ratio"] == pytest.approx(straight[2.0]["ratio_vx"])
        drift = max(r["cross_yaw_radps"] for r in straight.values())
        assert rows[0][f"{course} yaw drift max"] == pytest.approx(drift)
    # the two conditions are different measurements of the same policy
    assert rows[0]["targets yaw ratio min"] != rows[0]["targets_nominal yaw ratio min"]
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "4",
                            "--courses", "targets"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "| targets yaw ratio min | targets yaw ratio max |" in out
    assert f"| {rows[0]['targets forward rmse max']:.3f} m/s |" in out  # the same seeds
    assert out.count(" m/s |") == 1 and out.count(" rad/s |") == 1  # the RMSE, the drift


@pytest.mark.slow
def test_grid_screen_scores_the_falls_of_the_reports_whole_command_grid(tiny_run, capsys):
    """``grid``: the report's whole flat grid (every ``vx x wz`` pair, reversing and 2 m/s
    turns included), scored on the share of its episodes that fell and the worst command's;
    ``grid_nominal`` the same on the nominal model."""
    from atros_wbc.policy.tracking import command_tracking, tracking_grid

    grid = tracking_grid()
    assert (-1.0, 0.0, 1.5) in grid and (2.0, 0.0, -1.5) in grid  # beyond TARGET_COMMANDS
    courses = (("grid", "command grid"), ("grid_nominal", "command grid, nominal"))
    rows = screen_run(tiny_run, [2], episodes=4, seed=SCREEN_SEED, courses=courses)
    for randomized, course in ((True, "grid"), (False, "grid_nominal")):
        table = command_tracking(
            export_dir(tiny_run, 2), randomized=randomized, episodes=4, seed=SCREEN_SEED
        )
        falls = [r["falls"] for r in table]
        assert len(falls) == len(grid)
        assert rows[0][f"{course} falls"] == pytest.approx(sum(falls) / (4 * len(grid)))
        assert rows[0][f"{course} worst command falls"] == pytest.approx(max(falls) / 4)
        assert 0.0 <= rows[0][f"{course} falls"] <= rows[0][f"{course} worst command falls"]
    assert screen_cli.main([str(tiny_run), "--iterations", "2", "--episodes", "4",
                            "--courses", "grid_nominal"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "| iteration | grid_nominal worst command falls | grid_nominal falls |" in out


def test_a_screen_written_to_a_file_continues_where_it_stopped(
    tiny_run, capsys, tmp_path, monkeypatch
):
    """``--out``: the rows in a JSON file as each checkpoint finishes; the same command again
    runs only the checkpoints not in it and prints the same cells; a file of other settings,
    or no screen, is refused with exit code 2 and left as it was."""
    calls = []

    def counted(run_dir, iteration, **kwargs):
        calls.append([iteration])
        return screen_checkpoint(run_dir, iteration, **kwargs)

    monkeypatch.setattr(screen_cli, "screen_checkpoint", counted)
    out = tmp_path / "screens" / "flat.json"
    base = [str(tiny_run), "--episodes", "1", "--courses", "flat", "--out", str(out)]
    assert screen_cli.main([*base, "--iterations", "2"]) == 0
    first = capsys.readouterr().out
    saved = json.loads(out.read_text())
    assert calls == [[2]] and [r["iteration"] for r in saved["rows"]] == [2]
    assert saved["screen"]["courses"] == ["flat"] and saved["screen"]["episodes"] == 1
    last = saved_iterations(tiny_run)[-1]
    assert screen_cli.main([*base, "--iterations", f"2,{last}"]) == 0
    second = capsys.readouterr().out
    assert calls == [[2], [last]]  # checkpoint 2 read from the file, not run again
    assert [r["iteration"] for r in json.loads(out.read_text())["rows"]] == [2, last]
    row_2 = next(line for line in first.splitlines() if line.startswith("| 2 |"))
    assert row_2 in second.splitlines()
    # another episode count: refused, the file unchanged
    before = out.read_text()
    other = [str(tiny_run), "--episodes", "2", "--courses", "flat", "--out", str(out)]
    assert screen_cli.main([*other, "--iterations", "2"]) == 2
    err = capsys.readouterr().err
    assert "holds a screen of other settings (episodes)" in err and out.read_text() == before
    not_screen = tmp_path / "notes.json"
    not_screen.write_text('{"mine": 1}')
    assert screen_cli.main([*base[:-1], str(not_screen), "--iterations", "2"]) == 2
    assert "not a screen file" in capsys.readouterr().err
    assert not_screen.read_text() == '{"mine": 1}' and calls == [[2], [last]]
    assert screen_cli.main([str(tiny_run), "--levels", "--out", str(out)]) == 2
    assert "--out writes a screen's episodes" in capsys.readouterr().err


@pytest.mark.slow
def test_a_screen_in_worker_processes_reads_as_one_in_this_process(tiny_run, capsys, tmp_path):
    """``--jobs 2``: each checkpoint screened in a spawned process of its own; the rows are
    those of :func:`screen_run` here, written to ``--out`` in iteration order."""
    out = tmp_path / "jobs.json"
    argv = [str(tiny_run), "--iterations", "0,2", "--episodes", "2", "--courses", "flat"]
    assert screen_cli.main([*argv, "--jobs", "2", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    here = screen_run(
        tiny_run, [0, 2], episodes=2, seed=SCREEN_SEED, courses=(("flat", "tracking"),)
    )
    assert rows == json.loads(json.dumps(here))
    assert "| 0 |" in capsys.readouterr().out


def test_curriculum_levels_split_the_mean_by_terrain_type(tiny_run, capsys, tmp_path):
    """The levels of a full checkpoint's saved environments per terrain type (a flat run: one
    type, the environments' own mean level, no riser); ``--levels`` prints one row per
    checkpoint without running an episode; a policy-only checkpoint is refused in one line."""
    import numpy as np
    import torch

    levels = curriculum_levels(tiny_run / "model_2.pt", "flat")
    state = torch.load(tiny_run / "model_2.pt", map_location="cpu", weights_only=False)
    expected = float(np.mean(state["env_state"]["buffers"]["terrain_level"]))
    assert list(levels) == ["flat"] and levels["flat"][0] == pytest.approx(expected)
    assert np.isnan(levels["flat"][1])
    saved = [str(i) for i in saved_iterations(tiny_run)]
    assert screen_cli.main([str(tiny_run), "--iterations", ",".join(saved), "--levels"]) == 0
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert table[0] == "| iteration | flat |" and [r.split()[1] for r in table[1:]] == saved
    policy_only = tmp_path / "policy_only"
    policy_only.mkdir()
    (policy_only / "run.json").write_text((tiny_run / "run.json").read_text())
    torch.save({"actor_state_dict": {}, "iter": 2}, policy_only / "model_2.pt")
    assert screen_cli.main([str(policy_only), "--levels"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no environment state" in err[0]


def test_reward_rates_merge_the_runs_events_files_and_average_a_window(tmp_path, capsys):
    """Rates from a run's TensorBoard events (as training writes them): a resumed run's later
    file replaces the iterations it repeats, each checkpoint's rate is the mean of the window
    of iterations up to it; ``--rewards`` prints one row per term; a run without events is
    refused in one line."""
    import math

    import torch
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "run"
    for stamp, steps, value in ((100, range(0, 60), 1.0), (200, range(50, 80), 3.0)):
        writer = SummaryWriter(str(tmp_path / str(stamp)))
        for step in steps:
            writer.add_scalar("/episode_reward/tracking_lin_vel", value, step)
            writer.add_scalar("/episode_reward/energy_legs", -0.1 * value, step)
            writer.add_scalar("Loss/value", 5.0, step)  # not a reward term
        writer.close()
        (written,) = (tmp_path / str(stamp)).glob("events.out.tfevents.*")
        run.mkdir(exist_ok=True)
        written.rename(run / f"events.out.tfevents.{stamp}.host.1.0")
    rates = reward_rates(run, [40, 60, 79, 200], window=20)
    assert set(rates[40]) == {"tracking_lin_vel", "energy_legs"}
    assert rates[40]["tracking_lin_vel"] == pytest.approx(1.0)  # steps 21-40: the first file
    assert rates[60]["tracking_lin_vel"] == pytest.approx((9 * 1.0 + 11 * 3.0) / 20)
    assert rates[79]["energy_legs"] == pytest.approx(-0.3)  # 60-79: the resume's
    assert math.isnan(rates[200]["tracking_lin_vel"])  # nothing logged near it
    for i in (20, 79):
        torch.save({"iter": i}, run / f"model_{i}.pt")
    assert screen_cli.main([str(run), "--rewards", "--iterations", "20,79"]) == 0
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert table[0] == "| term | 20 | 79 |" and len(table) == 3  # the header, two terms
    empty = tmp_path / "no_events"
    empty.mkdir()
    torch.save({"iter": 5}, empty / "model_5.pt")
    assert screen_cli.main([str(empty), "--rewards"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no reward logs" in err[0]


def passing_row(iteration: int) -> dict[str, float]:
    """A screened row inside every shipping bound (the bound itself where one side is open)."""
    row: dict[str, float] = {"iteration": iteration}
    for key, (low, high) in SHIP_TARGETS.items():
        row[key] = low if high == float("inf") else (high if low == -float("inf") else low)
    return row


def test_the_shipping_rule_needs_a_checkpoint_and_both_neighbours_to_meet_every_target():
    """Qualified: a row and its two screened neighbours inside every bound, the latest such
    chosen; the ends never (one neighbour). Else the fallback: the fewest misses over a
    checkpoint and its neighbours, ties to its own row's fewer misses, then the later one."""
    rows = [passing_row(i) for i in (100, 125, 150, 175, 200, 225)]
    rows[4]["stairs_backward ascent"] = 0.79  # 200 misses: 175 and 225 lose a neighbour
    chosen = choose_checkpoint(list(reversed(rows)))  # the order given does not matter
    assert (chosen.iteration, chosen.qualified) == (150, True)
    assert chosen.misses[200] == ["stairs_backward ascent"] and chosen.misses[150] == []
    assert "chose 150: it and its two screened neighbours" in chosen.summary()
    rows[1]["targets_nominal yaw ratio max"] = 1.21  # 125 misses: nothing qualifies now
    rows[2]["flat speed error"] = float("nan")  # NaN misses too
    rows[2]["targets forward rmse max"] = 0.11  # 150: two misses
    fallback = choose_checkpoint(rows)
    # misses over each inner triple: 125: 0+1+2=3, 150: 1+2+0=3, 175: 2+0+1=3, 200: 0+1+0=1
    assert (fallback.iteration, fallback.qualified) == (200, False)
    assert fallback.misses[150] == ["flat speed error", "targets forward rmse max"]
    assert "by the fallback" in fallback.summary()
    rows[3]["stairs ascent"] = 0.5  # 200's triple now 2 misses; 225 is an end, never chosen
    rows[4]["stairs_backward ascent"] = 0.8  # the bound itself meets it
    assert choose_checkpoint(rows).iteration == 200
    with pytest.raises(ValueError, match="at least three"):
        choose_checkpoint(rows[:2])


def test_a_braked_policy_is_not_held_to_the_rolling_targets_and_a_row_needs_every_course():
    row = passing_row(5)
    row["roll lifted share"] = 0.6  # a walker's wheels are off the ground in its swing
    assert target_misses(row) == ["roll lifted share"]
    assert target_misses(row, braked=True) == [] and ROLLING_TARGETS <= set(SHIP_TARGETS)
    del row["roll lifted share"], row["steep ascent"]
    with pytest.raises(ValueError, match="iteration 5: no steep ascent"):
        target_misses(row, braked=True)


def test_the_shipped_hybrid_is_the_rules_choice_on_its_committed_screen():
    """The ``hybrid`` policy's screen (run J's polish, committed beside its checkpoints): the
    rule chooses 825, the exported checkpoint, with its neighbours 800 and 850."""
    saved = json.loads((ROOT / "checkpoints/hybrid-recipe-polish-j/screen.json").read_text())
    assert saved["screen"]["courses"] == list(SHIP_COURSES) and saved["screen"]["episodes"] == 40
    chosen = choose_checkpoint(saved["rows"])
    assert (chosen.iteration, chosen.qualified) == (825, True)
    assert [i for i, m in chosen.misses.items() if not m] == [800, 825, 850, 925, 950]
    card = (ROOT / "assets/policies/hybrid/training_card.md").read_text()
    assert "--checkpoint model_825.pt" in card


def test_the_screen_brakes_the_wheels_of_a_policy_trained_with_them_braked(monkeypatch):
    """A ``legged`` checkpoint is screened with its wheels braked (as every report row runs
    it), read from its exported policy.json; a hybrid's are free."""
    assert wheels_braked(read_metadata(ROOT / "assets/policies/legged/policy.json"))
    assert not wheels_braked(read_metadata(ROOT / "assets/policies/hybrid/policy.json"))
    seen = []

    def recorded(policy_dir, scenario, episodes, seed=0, wheels_braked=False, **kw):
        seen.append(wheels_braked)
        return {"speed_error_mps": 0.0, "fall_rate": 0.0}

    monkeypatch.setattr(selection, "evaluate_policy", recorded)
    flat = (("flat", "tracking"),)
    screen_run(ROOT / "checkpoints/legged-grass", [249], episodes=1, courses=flat)
    screen_run(ROOT / "checkpoints/hybrid-recipe-polish-j", [825], episodes=1, courses=flat)
    assert seen == [True, False]


def test_screen_select_prints_the_misses_and_the_choice_from_a_screen_file(
    tiny_run, capsys, tmp_path, monkeypatch
):
    """``--select`` on rows read back from ``--out`` (no episode run): every row's misses and
    the rule's choice; without the shipping courses it is refused with exit code 2."""

    def never(*args, **kwargs):
        raise AssertionError("no checkpoint should be screened again")

    monkeypatch.setattr(screen_cli, "screen_checkpoint", never)
    its = saved_iterations(tiny_run)[:3]
    rows = [passing_row(i) for i in its]
    rows[2]["roll lifted share"] = 0.2
    out = tmp_path / "ship.json"
    screen = {
        "run_dir": str(tiny_run.resolve()),
        "episodes": 1,
        "seed": SCREEN_SEED,
        "randomized": True,
        "courses": list(SHIP_COURSES),
        "action_noise": 0.0,
    }
    out.write_text(json.dumps({"screen": screen, "rows": rows}))
    base = [str(tiny_run), "--episodes", "1", "--courses", ",".join(SHIP_COURSES)]
    argv = [*base, "--iterations", ",".join(map(str, its)), "--out", str(out), "--select"]
    assert screen_cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert f"- {its[2]}: roll lifted share" in printed and f"- {its[1]}: none" in printed
    assert f"chose {its[1]} by the fallback" in printed
    short = [str(tiny_run), "--courses", "stairs,flat", "--iterations", "2", "--select"]
    assert screen_cli.main(short) == 2
    assert "--select needs the courses stairs_backward,stairs_down,steep" in capsys.readouterr().err


def test_a_screen_file_names_a_run_inside_the_working_directory_relatively(tmp_path, monkeypatch):
    """So that a screen committed beside a run's checkpoints reads the same on every machine."""
    monkeypatch.chdir(tmp_path)
    assert run_name(Path("runs/legged/02-polish")) == "runs/legged/02-polish"
    assert run_name(tmp_path / "runs" / "x") == "runs/x"
    outside = tmp_path.parent / "elsewhere"
    assert run_name(outside) == str(outside.resolve())
