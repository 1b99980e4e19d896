"""Results as artifacts: docs/results.md is what results/*.json renders to, each card's table is
what its evaluation.json renders to, and the report command runs a protocol end to end."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from pathlib import Path

import pytest

from atros_wbc import report
from atros_wbc.policy.card import EVALUATION_HEADING, evaluation_section

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))


def _write_tables(results: Path, tables: dict[str, dict]) -> Path:
    """``results/<protocol>.json`` for each protocol's tables (20 episodes, no stack)."""
    results.mkdir(exist_ok=True)
    for name, table in tables.items():
        payload = {"protocol": name, "command": "c", "episodes": 20, "versions": {},
                   "tables": table}  # fmt: skip
        (results / f"{name}.json").write_text(json.dumps(payload))
    return results


def test_results_page_is_what_the_committed_json_renders_to():
    """Edit a number on the page (or in a JSON file) and this fails: regenerate with
    ``python experiments/report.py --render`` (or rerun the protocol)."""
    assert report.load_results(), "results/*.json missing"
    assert report.DOC_PATH.read_text() == report.render()


def test_every_card_table_is_its_evaluation_json():
    for policy in sorted(report.POLICIES_DIR.iterdir()):
        card = (policy / "training_card.md").read_text().splitlines()
        evals = json.loads((policy / "evaluation.json").read_text())
        heading = next(line for line in card if line.startswith(EVALUATION_HEADING))
        found = re.search(r"\((\d+) seeded episodes per row, seeds (\d+)-", heading)
        assert found, heading
        expected = evaluation_section(evals, int(found[1]), int(found[2]))
        start = card.index(heading)
        assert card[start : start + len(expected)] == expected, policy.name


def test_report_runs_a_protocol_and_renders_it(tmp_path, capsys):
    import report as report_cli

    results, doc = tmp_path / "results", tmp_path / "results.md"
    args = ["--results", str(results), "--doc", str(doc)]
    assert report_cli.main(["--only", "yaw", "--episodes", "1", *args]) == 0
    data = json.loads((results / "yaw.json").read_text())
    assert data["command"] == "python experiments/report.py --only yaw --episodes 1"
    rows = data["tables"]["hybrid"]
    assert [r["command_yaw_rate"] for r in rows] == [-1.0, -0.6, -0.3, 0.0, 0.3, 0.6, 1.0]
    page = doc.read_text()
    assert page == report.render(results)
    straight = next(r for r in rows if r["command_yaw_rate"] == 0.0)
    assert f"| hybrid | 0.00 | {straight['yaw_rate']:.2f} | {straight['speed']:.2f} |" in page
    assert report_cli.main(["--only", "moon", *args]) == 2
    assert "unknown protocol" in capsys.readouterr().err


@pytest.mark.slow
def test_measuring_some_controllers_again_keeps_the_other_rows(tmp_path):
    """``--controllers`` replaces only the named rows of a protocol's JSON (here: the batched
    stair protocol at 1 episode, the legged row measured again), keeping the others."""
    results = tmp_path / "results"
    first = report.run_protocol("stairs-randomized", 1, results, ("hybrid", "legged"))
    before = json.loads(first.read_text())["tables"]
    for rows in before.values():
        rows[0]["success_rate"] = 0.123  # marks the hybrid row, which must survive
    data = json.loads(first.read_text())
    data["tables"] = before
    first.write_text(json.dumps(data))
    report.run_protocol("stairs-randomized", 1, results, ("legged",))
    after = json.loads(first.read_text())["tables"]
    for course, rows in after.items():
        assert [r["controller"] for r in rows] == ["hybrid", "legged"], course
        assert rows[0]["success_rate"] == 0.123
    with pytest.raises(ValueError, match="holds 1 episodes per row"):
        report.run_protocol("stairs-randomized", 2, results, ("legged",))


def test_a_candidates_rows_leave_the_json_with_its_folder(tmp_path, monkeypatch):
    """Once a candidate is shipped or withdrawn (its folder gone), measuring other rows again
    drops its tables and rows; while its folder exists they stay."""
    results = tmp_path / "results"
    path = report.run_protocol("yaw", 1, results, ("hybrid",))
    data = json.loads(path.read_text())
    hybrid = data["tables"]["hybrid"]
    data["tables"]["hybrid-recipe"] = hybrid
    path.write_text(json.dumps(data))
    monkeypatch.setattr(report, "candidates", lambda: ("hybrid-recipe",))
    report.run_protocol("yaw", 1, results, ("hybrid",))
    assert list(json.loads(path.read_text())["tables"]) == ["hybrid", "hybrid-recipe"]
    monkeypatch.setattr(report, "candidates", lambda: ())
    report.run_protocol("yaw", 1, results, ("hybrid",))
    tables = json.loads(path.read_text())["tables"]
    assert list(tables) == ["hybrid"]
    # the yaw table's rows carry no controller: measured again, the table is replaced whole
    assert [r["command_yaw_rate"] for r in tables["hybrid"]] == [
        r["command_yaw_rate"] for r in hybrid
    ]
    assert report._absent_policy("hybrid-recipe: flat, nominal")
    assert report._absent_policy("hybrid-seed1")  # a seed policy's folder gone too
    assert not report._absent_policy("flat, nominal")
    assert not report._absent_policy("hybrid")


def test_a_row_measured_on_uncommitted_code_says_so(tmp_path):
    """The commit stamp of a measured row: the checkout's short commit, ``+dirty`` once a
    tracked file other than the report's own outputs differs from it."""
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    for path in ("atros_wbc/x.py", "results/a.json", "docs/results.md"):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text("0\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    clean = report.git_commit(tmp_path)
    assert re.fullmatch(r"[0-9a-f]{7,}", clean)
    (tmp_path / "results/a.json").write_text("1\n")  # the report's own output
    (tmp_path / "docs/results.md").write_text("1\n")
    (tmp_path / "notes.txt").write_text("untracked\n")
    assert report.git_commit(tmp_path) == clean
    (tmp_path / "atros_wbc/x.py").write_text("1\n")
    assert report.git_commit(tmp_path) == f"{clean}+dirty"
    assert report.git_commit(tmp_path / "atros_wbc" / "..") == f"{clean}+dirty"
    outside = tmp_path.parent / f"{tmp_path.name}-nogit"
    outside.mkdir()
    assert report.git_commit(outside) == "unknown"


def test_results_name_their_stack_and_a_stale_one_is_flagged(tmp_path, capsys):
    """Each result file records the versions that measured it, the page names them, and
    re-rendering a file measured under another stack warns; re-measuring some rows of it is
    refused (a file never mixes stacks)."""
    import report as report_cli

    from atros_wbc.versions import stack_versions

    results, doc = tmp_path / "results", tmp_path / "results.md"
    args = ["--results", str(results), "--doc", str(doc)]
    assert report_cli.main(["--only", "yaw", "--episodes", "1", *args]) == 0
    data = json.loads((results / "yaw.json").read_text())
    assert data["versions"] == stack_versions()
    assert f"under MuJoCo {data['versions']['mujoco']}, torch " in doc.read_text()
    assert report.stale_results(results) == []
    data["versions"]["mujoco"] = "3.0.0"
    (results / "yaw.json").write_text(json.dumps(data))
    capsys.readouterr()
    assert report_cli.main(["--render", *args]) == 0
    err = capsys.readouterr().err
    assert "warning: yaw: mujoco 3.0.0 (measured) vs" in err
    assert "under MuJoCo 3.0.0" in doc.read_text()
    code = report_cli.main(["--only", "yaw", "--episodes", "1", "--controllers", "hybrid", *args])
    assert code == 2
    assert "measured under another stack" in capsys.readouterr().err


@pytest.mark.slow
def test_cot_against_speed_runs_every_speed_and_renders_a_table_and_a_figure(tmp_path, monkeypatch):
    """The CoT-against-speed protocol (two speeds, one episode, two controllers here): a table
    per course and speed, a row per controller with the mean and spread of the CoT; the page
    shows controllers x speeds and links one figure per course, drawn beside the results."""
    monkeypatch.setattr(report, "COT_SPEEDS", (0.5, 1.0))
    monkeypatch.setattr(report, "COT_TERRAINS", ("flat",))
    results = tmp_path / "results"
    path = report.run_protocol(
        "cot-speed", episodes=1, results_dir=results, controllers=("hybrid", "wbc-drive")
    )
    data = json.loads(path.read_text())
    assert list(data["tables"]) == ["flat, 0.5 m/s", "flat, 1 m/s"]
    for table, rows in data["tables"].items():
        assert [r["controller"] for r in rows] == ["hybrid", "wbc-drive"]
        for r in rows:
            assert r["speed_mps"] == float(table.split(", ")[1].split()[0])
            assert r["success_rate"] == 1.0 and r["falls"] == 0
            assert 0.0 < r["cot_mech"] < r["cot_elec"] < 5.0  # copper loss on top of the work
            assert abs(r["mean_speed_mps"] - r["speed_mps"]) < 0.25
            assert math.isnan(r["cot_elec_std"])  # one episode: no spread
    # electrical CoT falls with speed for a rolling robot (the standing losses spread thinner)
    slow, fast = (data["tables"][t][0]["cot_elec"] for t in data["tables"])
    assert fast < slow
    figure = results / report.cot_figure_name("flat")
    assert figure.stat().st_size > 10_000
    page = report.render(results)
    assert "## Cost of transport against speed" in page
    assert f"![CoT against speed, flat]({report.cot_figure_name('flat')})" in page
    assert "| controller | 0.5 m/s | 1 m/s |" in page
    hybrid = data["tables"]["flat, 0.5 m/s"][0]
    assert f"| hybrid | {hybrid['cot_elec']:.3f} / {hybrid['cot_mech']:.3f} |" in page


def test_ablation_groups_training_seeds_and_reads_each_claim(tmp_path):
    """The ablation section from compare JSON: a learned controller's seeds as a mean row and
    one row each; a claim is counted only where both sides succeed, and its reading follows
    its ratio."""

    def row(name: str, success: float, cot: float) -> dict:
        return {"controller": name, "success_rate": success, "falls": 0, "mean_speed_mps": 1.0,
                "cot_mech": cot / 4, "cot_elec": cot, "rolling_fraction": 1.0,
                "wheel_energy_share": 0.3}  # fmt: skip

    flat = [
        row("hybrid", 1.0, 0.2),
        row("hybrid-seed1", 1.0, 0.3),
        row("no-energy", 1.0, 0.5),
        row("legged", 0.5, 0.9),
        row("wbc-drive", 1.0, 0.2),
        row("wbc-step", 1.0, 3.0),
    ]
    results = tmp_path / "results"
    results.mkdir()
    payload = {"protocol": "compare-flat", "command": "c", "episodes": 2, "versions": {},
               "tables": {"flat": flat}}  # fmt: skip
    (results / "compare-flat.json").write_text(json.dumps(payload))
    page = report.render(results)
    assert "| flat 1.0 m/s | hybrid | mean | 100% | 0 | 1.00 | 0.062 | 0.250 | 100% | 30% |" in page
    assert "| flat 1.0 m/s | hybrid | hybrid-seed1 | 100% |" in page
    assert "| flat 1.0 m/s | no-energy | 1 | 100% |" in page
    # hybrid's seed mean 0.25 against no-energy 0.5: holds; legged fails half: not compared;
    # the WBC: its cheapest mode that succeeds (drive, 0.2), against which the hybrid is not
    claim = "| energy-aware vs no-energy | flat 1.0 m/s | hybrid 0.250 (100%) | "
    assert claim + "no-energy 0.500 (100%) | 0.50 | holds |" in page
    assert "not compared: success 100% / 50%" in page
    claim = "| hybrid vs the WBC | flat 1.0 m/s | hybrid 0.250 (100%) | "
    assert claim + "wbc-drive 0.200 (100%) | 1.25 | does not hold |" in page


def test_the_whole_body_controllers_targets_render_from_the_compare_json(tmp_path):
    """Issue 40's rows in the targets table: the slope's success and falls of wbc-drive and
    wbc-hybrid, and wbc-hybrid's stair courses, each judged against its bound."""

    def row(name: str, success: float, falls: int = 0, **more) -> dict:
        return {"controller": name, "success_rate": success, "falls": falls, **more}

    results = tmp_path / "results"
    tables = {
        "compare-slope": {"slope": [row("wbc-drive", 1.0), row("wbc-hybrid", 0.9, falls=1)]},
        "compare-stairs": {
            "stairs": [row("wbc-hybrid", 0.0, **{"ascent/completed": 1.0})],
            "stairs_backward": [row("wbc-hybrid", 0.0, **{"ascent/completed": 0.75})],
            "stairs_down": [row("wbc-hybrid", 0.95)],
        },
    }
    page = report.render(_write_tables(results, tables))
    assert "| wbc-drive slope success, nominal | >= 90 % | 100% | met |" in page
    assert "| wbc-hybrid slope success, nominal | >= 90 % | 90% | met |" in page
    assert "| wbc-hybrid slope falls, nominal | 0 | 1 | **missed** |" in page
    assert "| wbc-hybrid stairs ascent, nominal | >= 80 % | 100% | met |" in page
    assert "| wbc-hybrid stairs whole course, nominal | >= 80 % | 0% | **missed** |" in page
    assert "| wbc-hybrid stairs_backward ascent, nominal | >= 80 % | 75% | **missed** |" in page
    assert "| wbc-hybrid stairs_down success, nominal | >= 95 % | 95% | met |" in page


def test_the_steep_flights_are_targets_of_the_forwards_ascent(tmp_path):
    """Issue 37's steep flights (15 cm risers on 0.26 and 0.28 m treads) in the targets table:
    the forwards ascent judged at >= 90 %; the other flights' rows keep their 80 % bound."""
    assert {(0.15, 0.26), (0.15, 0.28)} <= set(report.GEOMETRIES)
    results = tmp_path / "results"
    results.mkdir()
    rows = [
        {"controller": "15 cm / 0.26 m", "stairs ascent": 0.9, "stairs_backward ascent": 0.1},
        {"controller": "15 cm / 0.28 m", "stairs ascent": 0.85, "stairs_backward ascent": 1.0},
        {"controller": "12 cm / 0.28 m", "stairs ascent": 0.8, "stairs_backward ascent": 0.75},
    ]
    payload = {"protocol": "stairs-geometry", "command": "c", "episodes": 20, "versions": {},
               "tables": {"hybrid": rows}}  # fmt: skip
    (results / "stairs-geometry.json").write_text(json.dumps(payload))
    page = report.render(results)
    assert "| ascent forwards, steep 15 cm / 0.26 m, randomized | >= 90 % | 90% | met |" in page
    assert (
        "| ascent forwards, steep 15 cm / 0.28 m, randomized | >= 90 % | 85% | **missed** |" in page
    )
    assert "| ascent forwards, 12 cm / 0.28 m, randomized | >= 80 % | 80% | met |" in page
    assert "| ascent backwards, 12 cm / 0.28 m, randomized | >= 80 % | 75% | **missed** |" in page
    assert "steep 15 cm / 0.26 m, randomized | >= 80 %" not in page  # forwards only, at 90 %


def test_robustness_rows_of_a_controller_replace_theirs_by_case(tmp_path, monkeypatch):
    """Measuring the robustness protocol again for some controllers replaces those tables' rows
    case by case and keeps the other tables; each table renders with its own columns (the
    whole-body controllers' CoT, the policy's speed error)."""
    results = tmp_path / "results"
    results.mkdir()
    old = {"hybrid": [{"case": "nominal", "episodes": 20, "success_rate": 1.0,
                       "fall_rate": 0.0, "speed_error_mps": 0.04}],
           "wbc-drive": [{"case": "nominal", "episodes": 5, "success_rate": 0.2,
                          "fall_rate": 0.0, "cot_elec": 9.0},
                         {"case": "latency 20 ms", "episodes": 5, "success_rate": 0.4,
                          "fall_rate": 0.2, "cot_elec": 9.0}]}  # fmt: skip
    payload = {"protocol": "robustness", "command": "c", "episodes": 20,
               "versions": report.stack_versions(), "tables": old}  # fmt: skip
    (results / "robustness.json").write_text(json.dumps(payload))

    def measured(episodes, only=None):
        assert only == ("wbc-drive",)
        return {"wbc-drive": [{"case": "latency 20 ms", "episodes": 5, "success_rate": 1.0,
                               "fall_rate": 0.0, "cot_elec": 0.25}]}  # fmt: skip

    protocol = report.PROTOCOLS["robustness"]
    monkeypatch.setitem(report.PROTOCOLS, "robustness", dataclasses.replace(protocol, run=measured))
    report.run_protocol("robustness", results_dir=results, controllers=("wbc-drive",))
    tables = json.loads((results / "robustness.json").read_text())["tables"]
    assert tables["hybrid"][0]["speed_error_mps"] == 0.04
    assert list(tables) == ["hybrid", "wbc-drive"]  # the order of the page kept
    assert [r["case"] for r in tables["wbc-drive"]] == ["nominal", "latency 20 ms"]
    assert tables["wbc-drive"][0]["success_rate"] == 0.2  # not measured again: kept
    assert tables["wbc-drive"][1]["cot_elec"] == 0.25  # measured again: replaced
    page = report.render(results)
    assert "| case | episodes | success | falls | speed error m/s |" in page
    assert "| latency 20 ms | 5 | 100% | 0% | 0.250 |" in page


def test_a_candidate_policy_is_judged_beside_the_shipped_hybrid(tmp_path):
    """Issue 37's 'the page shows both': with rows of ``hybrid-recipe`` in the protocols that
    judge the hybrid, the page adds its targets table, each row beside the shipped hybrid's
    value and judged on the candidate's own; rows it was not measured for are left out, and
    the shipped hybrid's table stays as it was."""
    results = tmp_path / "results"

    def flights(forwards: float) -> list[dict]:
        return [{"controller": "15 cm / 0.26 m", "stairs ascent": forwards}]

    def flat(name: str, cot: float, rmse: float) -> dict:
        return {
            "controller": name,
            "success_rate": 1.0,
            "cot_elec": cot,
            "tracking_rmse_lin_mps": rmse,
        }

    tables = {
        "stairs-geometry": {"hybrid": flights(0.25), "hybrid-recipe": flights(0.95)},
        "compare-flat": {
            "flat": [
                flat("hybrid", 0.25, 0.04),
                flat("hybrid-recipe", 0.2, 0.12),
                flat("no-energy", 0.5, 0.1),
                flat("wbc-drive", 0.2, 0.05),
                flat("legged", 1.0, 0.1),
            ]
        },
    }
    page = report.render(_write_tables(results, tables))
    assert "### The recipe's candidate: hybrid-recipe" in page
    assert "| target | wanted | shipped hybrid | hybrid-recipe | |" in page
    steep = "| ascent forwards, steep 15 cm / 0.26 m, randomized | >= 90 % |"
    assert f"{steep} 25% | **missed** |" in page  # the shipped hybrid's own table
    assert f"{steep} 25% | 95% | met |" in page
    assert "| CoT elec the policy / wbc-drive, flat 1.0 m/s | <= 1.50 | 1.25 | 1.00 | met |" in page
    assert (
        "| tracking RMSE the policy, flat 1.0 m/s | <= 0.10 m/s | 0.04 | 0.12 | **missed** |"
        in (page)
    )
    assert "| CoT elec hybrid / wbc-drive, flat 1.0 m/s | <= 1.50 | 1.25 | met |" in page
    assert "descent, randomized" not in page  # no stairs-randomized rows of either


@pytest.mark.slow
def test_the_protocols_measure_a_candidate_policy_where_its_folder_exists(tmp_path, monkeypatch):
    """A ``hybrid-recipe`` folder under the policies makes the geometry protocol measure it
    beside the shipped hybrid (a table each); without it, the hybrid alone."""
    import shutil

    from atros_wbc.evaluation import make_controller

    policies = tmp_path / "policies"
    shutil.copytree(report.POLICIES_DIR / "hybrid", policies / "hybrid")
    monkeypatch.setattr(report, "POLICIES_DIR", policies)
    monkeypatch.setattr(report, "GEOMETRIES", ((0.15, 0.26),))
    assert report.candidates() == ()
    assert list(report.PROTOCOLS["stairs-geometry"].run(1, None)) == ["hybrid"]
    shutil.copytree(policies / "hybrid", policies / "hybrid-recipe")
    assert report.candidates() == ("hybrid-recipe",)
    tables = report.PROTOCOLS["stairs-geometry"].run(1, None)
    assert list(tables) == ["hybrid", "hybrid-recipe"]
    assert tables["hybrid"] == tables["hybrid-recipe"]  # the same policy, the same seeds
    assert make_controller("hybrid-recipe", policies) is not None


def test_a_shipped_policys_training_seeds_are_measured_where_their_folders_exist(
    tmp_path, monkeypatch
):
    """``assets/policies/<variant>-seed<k>`` folders (a recipe's ``--seed k``) are controllers
    of their own: valid names, measured by the compare protocols beside the shipped policy, and
    grouped under it in the ablation section as its seeds."""
    import shutil

    from atros_wbc.evaluation import EvaluationError, make_controller, seed_policies

    policies = tmp_path / "policies"
    shutil.copytree(report.POLICIES_DIR / "hybrid", policies / "hybrid")
    for name in ("hybrid-seed10", "hybrid-seed2", "no-energy-seed1", "legged-seed0", "x-seed1"):
        shutil.copytree(policies / "hybrid", policies / name)
    (policies / "legged-seed3").mkdir()  # no policy.json: not a policy
    assert seed_policies(policies) == ("hybrid-seed2", "hybrid-seed10", "no-energy-seed1")
    assert make_controller("hybrid-seed2", policies) is not None
    for bad in ("legged-seed0", "wbc-drive-seed1", "hybrid-seedx"):
        with pytest.raises(EvaluationError, match="unknown controller"):
            make_controller(bad, policies)
    monkeypatch.setattr(report, "POLICIES_DIR", policies)
    assert report.extra_policies() == ("hybrid-seed2", "hybrid-seed10", "no-energy-seed1")
    rows = report.PROTOCOLS["compare-flat"].run(1, ("hybrid", "hybrid-seed2"))["flat"]
    assert [r["controller"] for r in rows] == ["hybrid", "hybrid-seed2"]
    # the same policy on the same seeds: the same episode
    assert rows[0]["cot_elec"] == pytest.approx(rows[1]["cot_elec"])
    page = "\n".join(report._ablation({"compare-flat": {"tables": {"flat": rows}}}))
    assert "| flat 1.0 m/s | hybrid | mean | 100% |" in page
    assert "| flat 1.0 m/s | hybrid | hybrid-seed2 | 100% |" in page


def test_cot_against_speed_merges_a_variants_seeds_into_one_line_with_their_spread(monkeypatch):
    """The CoT figure's rows: a variant with further training seeds is one line, the mean of
    the seeds' means and their standard deviation; a variant with one seed keeps its rows
    (spread over episodes); the protocol measures the seed folders present."""

    def row(name: str, speed: float, elec: float, std: float = 0.01) -> dict:
        return {"controller": name, "speed_mps": speed, "success_rate": 1.0, "falls": 0,
                "cot_elec": elec, "cot_elec_std": std, "cot_mech": elec / 4,
                "cot_mech_std": std / 4, "mean_speed_mps": speed,
                "mean_speed_mps_std": 0.0}  # fmt: skip

    rows = [row("hybrid", 1.0, 0.2), row("hybrid-seed1", 1.0, 0.3), row("legged", 1.0, 0.9)]
    merged = report.seeds_merged(rows)
    assert [r["controller"] for r in merged] == ["hybrid (2 seeds)", "legged"]
    assert merged[0]["cot_elec"] == pytest.approx(0.25)
    assert merged[0]["cot_elec_std"] == pytest.approx(0.05)  # over the seeds, not episodes
    assert merged[1] == rows[2]
    # a seed that missed a speed: the variant is still one line there, the present seed's mean
    rows += [row("hybrid", 2.0, 0.4), row("hybrid-seed1", 0.5, 0.1)]
    at = {(r["controller"], r["speed_mps"]): r for r in report.seeds_merged(rows)}
    assert at["hybrid (2 seeds)", 2.0]["cot_elec"] == pytest.approx(0.4)
    assert at["hybrid (2 seeds)", 0.5]["cot_elec"] == pytest.approx(0.1)
    monkeypatch.setattr(report, "seed_policies", lambda folder: ("hybrid-seed1",))
    assert report.cot_controllers() == (*report.COT_CONTROLLERS, "hybrid-seed1")


def test_the_physics_correction_table_leaves_out_policies_replaced_since(tmp_path):
    """A learned controller whose shipped policy is not the one measured before the correction
    (and its ``+safety`` row) leaves the before/now table, with a line naming what ran then;
    a policy that is the same stays."""
    previous, policies = tmp_path / "before", tmp_path / "policies"
    previous.mkdir()
    then = {"hybrid": {"run": "old", "checkpoint": "model_1.pt", "terrain": "flat"},
            "legged": {"checkpoint": "model_2.pt", "terrain": "grass"}}  # fmt: skip
    (previous / "policies.json").write_text(json.dumps({"commit": "abc", "training": then}))
    for name, training in (("hybrid", {**then["hybrid"], "checkpoint": "model_9.pt"}),
                           ("legged", then["legged"])):  # fmt: skip
        (policies / name).mkdir(parents=True)
        (policies / name / "policy.json").write_text(json.dumps({"training": training}))

    def rows(cot: float) -> dict:
        names = ("hybrid", "hybrid+safety", "legged", "wbc-drive")
        return {"flat": [{"controller": n, "mean_speed_mps": 1.0, "cot_mech": cot,
                          "cot_elec": cot} for n in names]}  # fmt: skip

    (previous / "compare-flat.json").write_text(json.dumps({"tables": rows(0.5)}))
    assert report.replaced_policies(previous, policies) == {"hybrid": then["hybrid"]}
    lines = report._moved({"compare-flat": {"tables": rows(0.4)}}, previous, policies)
    controllers = [line.split(" | ")[2] for line in lines if line.startswith("| compare-flat")]
    assert controllers == ["legged", "wbc-drive"]
    assert (
        lines[-1]
        == "Left out, their policies replaced since: `hybrid` (then old `model_1.pt` on `flat`)."
    )


@pytest.mark.slow
def test_stairs_neighbours_measures_each_shipped_policys_neighbours(tmp_path):
    """Not the hybrid's alone: the no-energy's committed checkpoints either side of the one it
    ships are exported and measured on the three stair courses (one episode each here)."""
    training = json.loads((report.POLICIES_DIR / "no-energy" / "policy.json").read_text())
    shipped = int(training["training"]["checkpoint"].split("_")[1].split(".")[0])
    path = report.run_protocol(
        "stairs-neighbours", episodes=1, results_dir=tmp_path, controllers=("no-energy",)
    )
    rows = json.loads(path.read_text())["tables"]["no-energy"]
    labels = [r["controller"] for r in rows]
    run = training["training"]["run"]
    assert labels == [
        f"{run} {shipped - 25}",
        f"{run} {shipped} (shipped)",
        f"{run} {shipped + 25}",
    ]
    for row in rows:
        for course, score in report.STAIR_SCORE.items():
            assert 0.0 <= row[f"{course} {score}"] <= 1.0
            assert row[f"{course} falls"] in (0.0, 1.0)


def test_the_page_says_which_learned_policy_no_recipe_trained(tmp_path, monkeypatch):
    """A learned controller's recipe and budget come from its policy folder and its run's
    committed run.json; one that no recipe trained is named under the ablation table with its
    budget and last terrain, a recipe's run is not."""
    import shutil

    for name in ("hybrid", "legged"):
        (tmp_path / name).mkdir()
        for f in ("policy.json", "learning_curve.csv"):
            shutil.copy(report.POLICIES_DIR / "hybrid" / f, tmp_path / name / f)
    meta = json.loads((tmp_path / "legged" / "policy.json").read_text())
    meta["training"] = {"checkpoint": "model_249.pt", "iterations": 250, "terrain": "grass"}
    (tmp_path / "legged" / "policy.json").write_text(json.dumps(meta))
    monkeypatch.setattr(report, "POLICIES_DIR", tmp_path)
    last = (tmp_path / "hybrid" / "learning_curve.csv").read_text().splitlines()[-1]
    header = (tmp_path / "hybrid" / "learning_curve.csv").read_text().splitlines()[0]
    steps = float(last.split(",")[header.split(",").index("env_steps")])
    assert report.provenance("hybrid") == ("hybrid, polish", steps)
    assert report.provenance("legged") == ("none", steps)
    (note,) = report._no_recipe_note(["hybrid", "legged", "wbc-drive"])
    assert note.startswith("`legged` is not yet a recipe's run")
    assert f"{steps / 1e6:.1f} M environment steps" in note and "`grass`" in note
