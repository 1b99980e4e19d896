"""The training card's evaluation table."""

import json

import pytest

from atros_wbc.policy.card import (
    CHECKPOINTS_DIR,
    evaluation_section,
    read_curve,
    repo_relative,
    staged_curve,
)
from atros_wbc.report import POLICIES_DIR


def _row(success: float, **extra: float) -> dict[str, float]:
    return {
        "success_rate": success,
        "fall_rate": 0.05,
        "speed_error_mps": 0.1234,
        "yaw_rate_error_radps": 0.05,
        "estimator_velocity_rmse_mps": 0.07,
        "zero_predictor_rmse_mps": 0.5,
        **extra,
    }


def test_stair_rows_report_the_ascent_and_other_rows_a_dash():
    evals = {
        "flat 1.0 m/s": _row(1.0, flat_completed=1.0),
        "stairs 0.5 m/s": _row(0.35, ascent_completed=0.95, descent_completed=0.9),
    }
    lines = evaluation_section(evals, episodes=20, seed=100)
    header = next(line for line in lines if line.startswith("| scenario"))
    columns = [c.strip() for c in header.strip("|").split("|")]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    cells = {r[0]: r for r in rows if r[0] in evals}
    assert columns[:4] == ["scenario", "success", "ascent", "falls"]
    assert cells["stairs 0.5 m/s"][1:4] == ["35%", "95%", "5%"]
    assert cells["flat 1.0 m/s"][1:4] == ["100%", "-", "5%"]
    assert all(len(c) == len(columns) for c in cells.values())
    assert "seeds 100-119" in lines[0]


def test_the_card_names_the_recipe_stage_and_its_command():
    import json
    from dataclasses import asdict

    from atros_wbc.policy.card import CHECKPOINTS_DIR, recipe_line
    from atros_wbc.policy.recipes import HYBRID

    polish = HYBRID.stages[1]
    record = {"settings": json.loads(json.dumps(asdict(polish.settings)))}  # as run.json has it
    line = recipe_line(record)
    assert f"`hybrid`, stage `{polish.name}`" in line
    assert "python experiments/train.py --recipe hybrid --run-dir runs/hybrid" in line
    record["settings"]["seed"] = 12345  # settings no recipe holds
    assert "none of" in recipe_line(record)
    # a stage of the lineage the shipped policy came from points to the training log
    lineage = json.loads((CHECKPOINTS_DIR / "hybrid-boxstairs13" / "run.json").read_text())
    assert "docs/training-log.md" in recipe_line(lineage)


def test_refreshing_the_evaluation_keeps_what_follows_its_table(tmp_path):
    """The shipped hybrid's card has its selection section after the evaluation table:
    replacing the evaluation rewrites the table and leaves that section, the training record
    and everything else, as they were."""
    import json
    import shutil

    from atros_wbc.policy.card import replace_evaluation
    from atros_wbc.robot.constants import ASSETS_DIR

    policy = tmp_path / "hybrid"
    shutil.copytree(ASSETS_DIR / "policies" / "hybrid", policy)
    before = (policy / "training_card.md").read_text()
    evals = json.loads((policy / "evaluation.json").read_text())
    first = next(iter(evals))
    evals[first] = {**evals[first], "success_rate": 0.5}
    replace_evaluation(policy, evals, 20, 100)
    after = (policy / "training_card.md").read_text()
    changed = [
        (a, b) for a, b in zip(before.splitlines(), after.splitlines(), strict=True) if a != b
    ]
    assert len(changed) == 1 and changed[0][1].startswith(f"| {first} | 50% |")
    assert "**Chose 825: it and its two screened neighbours meet every target" in after
    assert json.loads((policy / "evaluation.json").read_text())[first]["success_rate"] == 0.5


def test_a_cards_selection_section_is_the_shipping_rules_on_its_screen(tmp_path, monkeypatch):
    """``export.py --card --screen FILE``: the card's selection section is written by the rule
    from the screen's rows (every row with its misses, the choice, the screen's command), and
    a checkpoint the rule does not choose is refused with exit code 2 before anything is
    written."""
    import json
    import sys

    from atros_wbc.policy import card
    from atros_wbc.robot.constants import ASSETS_DIR

    root = ASSETS_DIR.parent
    sys.path.insert(0, str(root / "experiments"))
    import export as export_cli

    shipped = json.loads((ASSETS_DIR / "policies/hybrid/evaluation.json").read_text())
    monkeypatch.setattr(card, "card_evaluation", lambda *args: shipped)  # no episodes here
    run = root / "checkpoints/hybrid-recipe-polish-j"
    screen = run / "screen.json"
    refused = tmp_path / "refused"
    assert export_cli.main([str(run), str(refused), "--checkpoint", "model_800.pt", "--card",
                            "--screen", str(screen)]) == 2  # fmt: skip
    assert not refused.exists()
    out = tmp_path / "hybrid"
    argv = [str(run), str(out), "--checkpoint", "model_825.pt", "--card", "--screen", str(screen)]
    assert export_cli.main(argv) == 0
    text = (out / "training_card.md").read_text()
    assert "**Chose 825: it and its two screened neighbours meet every target" in text
    assert "| 900 | 98% | 98% | 2% | 68% |" in text and "stairs_backward ascent, targets_n" in text
    assert (
        "--courses stairs,stairs_backward,stairs_down,steep,flat,targets,targets_nominal," in text
    )
    assert f"--card --screen {screen}`." in text
    assert export_cli.main([str(run), str(out), "--screen", str(screen)]) == 2  # needs --card


@pytest.mark.parametrize("policy", ["hybrid", "no-energy"])
def test_a_shipped_cards_curve_rebuilds_from_the_committed_runs(policy):
    """A fresh clone holds no ``runs/``: the shipped curve comes back from ``checkpoints/``
    alone, each stage's ``init_from`` into a recipe stage folder found through the committed
    snapshot that names it (``snapshot_of``)."""
    meta = json.loads((POLICIES_DIR / policy / "policy.json").read_text())["training"]
    iteration = int(meta["checkpoint"].removeprefix("model_").removesuffix(".pt"))
    stages, rows = staged_curve(CHECKPOINTS_DIR / meta["run"], iteration)
    assert len(stages) == 2  # the recipe's train stage, then the shipped run's
    shipped = read_curve(POLICIES_DIR / policy / "learning_curve.csv")
    assert len(rows) == len(shipped) > meta["iterations"]
    for ours, theirs in zip(rows, shipped, strict=True):
        assert ours == pytest.approx(theirs, nan_ok=True)


def test_run_folders_recorded_on_another_machine_are_read_from_runs_on():
    assert repo_relative("/home/x/atros/runs/hybrid-j/01-train") == "runs/hybrid-j/01-train"
    assert repo_relative("runs/legged/01-train") == "runs/legged/01-train"
