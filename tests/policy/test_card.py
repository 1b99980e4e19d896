"""The training card's evaluation table."""

from atros_wbc.policy.card import evaluation_section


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

    from atros_wbc.policy.card import CHECKPOINTS_DIR, recipe_line

    record = json.loads((CHECKPOINTS_DIR / "hybrid-boxstairs1" / "run.json").read_text())
    line = recipe_line(record)
    assert "`hybrid`, stage `boxstairs1`" in line
    assert "python experiments/train.py --recipe hybrid --run-dir runs/hybrid" in line
    record["settings"]["seed"] = 12345  # settings no recipe holds
    assert "none of" in recipe_line(record)
