"""Training cards: a Markdown page per shipped policy with its training record, learning curve
and evaluation numbers (measured by :func:`atros_wbc.policy.evaluate.evaluate_policy`)."""

from __future__ import annotations

import csv
import dataclasses
import json
import platform
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from atros_wbc.policy.evaluate import evaluate_policy
from atros_wbc.policy.metadata import read_metadata, wheels_braked
from atros_wbc.policy.runner import checkpoint_iteration
from atros_wbc.policy.selection import run_wheels_braked, selection_section
from atros_wbc.robot.constants import ASSETS_DIR
from atros_wbc.sim.scenarios import DEFAULT_SPEEDS

CHECKPOINTS_DIR = ASSETS_DIR.parent / "checkpoints"
"""The committed runs (policy-only checkpoints, curves, run.json)."""


def read_curve(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _checkpoint_iteration(checkpoint: str | Path) -> int:
    iteration = checkpoint_iteration(checkpoint)
    if iteration is None:
        raise ValueError(f"{checkpoint}: not a checkpoint name (model_<iteration>.pt)")
    return iteration


def locate_run(run_dir: Path) -> Path:
    """``run_dir`` if it holds a learning curve, else the folder of the same name under
    ``checkpoints/`` (where a run's policy-only checkpoints and curve are committed), else the
    committed snapshot of it: the folder under ``checkpoints/`` whose ``run.json`` names
    ``run_dir`` in ``snapshot_of`` (a recipe stage's folder, ``runs/<run>/01-train``, kept by
    ``experiments/snapshot.py``: what a later stage's ``init_from`` points into)."""
    committed = CHECKPOINTS_DIR / Path(run_dir).name
    for candidate in (Path(run_dir), committed):
        if (candidate / "learning_curve.csv").exists():
            return candidate
    wanted = repo_relative(run_dir)
    for record in sorted(CHECKPOINTS_DIR.glob("*/run.json")):
        sources = json.loads(record.read_text()).get("snapshot_of", [])
        if wanted in {repo_relative(s) for s in sources}:
            return record.parent
    raise FileNotFoundError(f"no learning_curve.csv in {run_dir} or {committed}")


def repo_relative(path: str | Path) -> str:
    """A run folder as a string relative to its repository: an absolute path (recorded on the
    machine that trained it) from its last ``runs`` component on, another path as given."""
    path = Path(path)
    if path.is_absolute() and "runs" in path.parts:
        parts = path.parts
        last = len(parts) - 1 - parts[::-1].index("runs")
        return Path(*parts[last:]).as_posix()
    return path.as_posix()


def staged_curve(run_dir: Path, up_to: int) -> tuple[list[str], list[dict[str, float]]]:
    """The learning curve of ``run_dir`` up to iteration ``up_to``, preceded by those of the
    runs it was initialized from (``run.json``'s ``init_from``, followed to the first stage);
    iterations, env steps and wall time run on across stages. Returns the stage labels too."""
    run_dir = locate_run(run_dir)
    rows = [r for r in read_curve(run_dir / "learning_curve.csv") if r["iteration"] <= up_to]
    stages = [f"`{run_dir.name}` ({len(rows)} iterations)"]
    init_from = json.loads((run_dir / "run.json").read_text()).get("init_from")
    if not init_from:
        return stages, rows
    parent_stages, parent = staged_curve(Path(init_from).parent, _checkpoint_iteration(init_from))
    end = parent[-1]
    for r in rows:
        r["wall_time_s"] += end["wall_time_s"]
        r["env_steps"] += end["env_steps"]
        r["iteration"] += end["iteration"] + 1
    return parent_stages + stages, parent + rows


def plot_curve(rows: list[dict[str, float]], path: Path, title: str) -> Path:
    """Reward, velocity error and episode length over training wall time."""
    hours = [r["wall_time_s"] / 3600 for r in rows]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    for ax, key, label in zip(
        axes,
        ("mean_reward", "lin_vel_error_mps", "mean_episode_length_s"),
        ("episode reward", "velocity error [m/s]", "episode length [s]"),
        strict=True,
    ):
        ax.plot(hours, [r[key] for r in rows])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("training wall time [h]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


EVALUATION_HEADING = "## Evaluation"
STAIR_ROWS = ("stairs", "stairs_backward", "stairs_down")
"""The card's stair courses (13 cm risers); their rows also report the ascent's completion."""


def card_evaluation(policy_dir: Path, episodes: int, seed: int) -> dict:
    """The card's rows: flat at 0.5, 1.0 and 1.5 m/s, the turn course and grass at 1.0 m/s, and
    the stair courses (up and down forwards, up backwards) at their default speeds; a policy
    trained with braked wheels (its metadata, :func:`~atros_wbc.policy.metadata.wheels_braked`)
    runs braked."""
    braked = wheels_braked(read_metadata(Path(policy_dir) / "policy.json"))
    evals = {
        f"flat {v} m/s": evaluate_policy(policy_dir, "flat", episodes, seed, v, braked)
        for v in (0.5, 1.0, 1.5)
    }
    evals["turn 1.0 m/s"] = evaluate_policy(policy_dir, "turn", episodes, seed, 1.0, braked)
    evals["grass 1.0 m/s"] = evaluate_policy(policy_dir, "grass", episodes, seed, 1.0, braked)
    for course in STAIR_ROWS:
        speed = DEFAULT_SPEEDS[course]
        evals[f"{course} {speed} m/s"] = evaluate_policy(
            policy_dir, course, episodes, seed, speed, braked
        )
    return evals


def evaluation_section(evals: dict, episodes: int, seed: int) -> list[str]:
    """Markdown lines of the card's evaluation table."""
    lines = [
        f"{EVALUATION_HEADING} ({episodes} seeded episodes per row, seeds {seed}-"
        f"{seed + episodes - 1}, evaluation randomization on, drive-train model errors included, "
        "pushes off)",
        "",
        "Each episode starts standing still at the default pose; command: the scenario's "
        "forward speed after a 1 s ramp, the yaw rate holding the course heading (on the turn "
        "course a heading switched +-45 deg, yaw rates to 1 rad/s); errors "
        "averaged after 2 s. The estimator columns compare the encoder's velocity prediction "
        "with the true base velocity (RMSE over all steps) and with predicting zero. "
        "Ascent: the share of episodes that climbed the whole flight (stair courses).",
        "",
        "| scenario | success | ascent | falls | speed error m/s | yaw-rate error rad/s | "
        "estimator RMSE m/s | zero-predictor RMSE m/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, e in evals.items():
        ascent = f"{e['ascent_completed']:.0%}" if "ascent_completed" in e else "-"
        lines.append(
            f"| {name} | {e['success_rate']:.0%} | {ascent} | {e['fall_rate']:.0%} | "
            f"{e['speed_error_mps']:.3f} | {e['yaw_rate_error_radps']:.3f} | "
            f"{e['estimator_velocity_rmse_mps']:.3f} | {e['zero_predictor_rmse_mps']:.3f} |"
        )
    return lines


def refresh_evaluation(policy_dir: Path, episodes: int = 20, seed: int = 100) -> Path:
    """Re-run a shipped card's evaluation (after an evaluation-protocol change) and replace
    its evaluation section and ``evaluation.json``; the training record stays."""
    policy_dir = Path(policy_dir)
    evals = card_evaluation(policy_dir, episodes, seed)
    return replace_evaluation(policy_dir, evals, episodes, seed)


def replace_evaluation(policy_dir: Path, evals: dict, episodes: int, seed: int) -> Path:
    """Write ``evals`` (as :func:`card_evaluation` returns them) into ``evaluation.json`` and
    into the card's evaluation section: its heading, text and table, nothing else (what
    follows the table, such as a selection section written by hand, stays as it is)."""
    policy_dir = Path(policy_dir)
    card = policy_dir / "training_card.md"
    text = card.read_text().splitlines()
    start = next(i for i, line in enumerate(text) if line.startswith(EVALUATION_HEADING))
    table = next(i for i in range(start + 1, len(text)) if text[i].startswith("|"))
    end = next((i for i in range(table, len(text)) if not text[i].startswith("|")), len(text))
    if end < len(text) and not text[end].strip():
        end += 1  # the blank line the section ends with
    new = [*text[:start], *evaluation_section(evals, episodes, seed), "", *text[end:]]
    card.write_text("\n".join(new).rstrip("\n") + "\n")
    (policy_dir / "evaluation.json").write_text(json.dumps(evals, indent=2))
    return card


def recipe_stage(record: dict):
    """The recipe (seeded as the run was: ``recipes.with_seed``) and the stage whose settings
    ``record`` (a ``run.json``) ran, or None when no recipe holds them."""
    from atros_wbc.policy.recipes import RECIPES, SEED_STRIDE, with_seed
    from atros_wbc.policy.train import native_settings

    settings = native_settings(record["settings"], num_threads=2)  # (threads: same results)
    for recipe in (with_seed(r, settings.seed // SEED_STRIDE) for r in RECIPES.values()):
        for stage in recipe.stages:
            if dataclasses.replace(stage.settings, num_threads=2) == settings:
                return recipe, stage
    return None


def policy_recipe(policy_dir: Path):
    """The recipe and stage (:func:`recipe_stage`) that trained the policy exported in
    ``policy_dir``, from its run's committed ``run.json`` (``checkpoints/<run>/``); None when
    the run is not committed or no recipe holds its settings."""
    run = json.loads((Path(policy_dir) / "policy.json").read_text()).get("training", {}).get("run")
    record = CHECKPOINTS_DIR / str(run) / "run.json"
    if not run or not record.is_file():
        return None
    return recipe_stage(json.loads(record.read_text()))


def recipe_line(record: dict) -> str:
    """The card's line naming the recipe stage whose settings ``record`` (a ``run.json``) ran,
    and the command that reproduces that recipe from scratch (or that none holds them)."""
    found = recipe_stage(record)
    if found is not None:
        recipe, stage = found
        return (
            f"- Recipe: `{recipe.name}`, stage `{stage.name}` "
            f"(`atros_wbc/policy/recipes.py`); from scratch: `{recipe.command}`."
        )
    return (
        "- Recipe: none of `atros_wbc/policy/recipes.py` holds this run's settings (a stage of "
        "an earlier lineage: `docs/training-log.md`)."
    )


def screen_selection(run_dir: Path, screens: list[Path], iteration: int) -> list[str]:
    """The card's selection section from the screen files ``screens`` of run ``run_dir``
    (:func:`~atros_wbc.policy.selection.selection_section`, the rolling target left out if the
    run's variant brakes its wheels); ValueError unless the shipping rule chooses checkpoint
    ``iteration``. (The files may name the run's training folder while ``run_dir`` is its
    policy-only copy under ``checkpoints/``.)"""
    records = [json.loads(Path(p).read_text()) for p in screens]
    return selection_section(records, run_wheels_braked(run_dir), iteration)


def write_card(
    run_dir: Path,
    policy_dir: Path,
    episodes: int = 20,
    seed: int = 100,
    selection: list[str] | None = None,
    screens: list[Path] | None = None,
) -> Path:
    """Evaluate the exported policy in ``policy_dir`` and write ``training_card.md`` there, with
    the run's learning curve (CSV copy and PNG), the recipe that reproduces it and
    ``selection`` (Markdown lines: how the checkpoint was chosen, its neighbours' rows) or,
    from ``screens`` (``screen.py --out`` files of the run), the section the shipping rule
    writes (:func:`~atros_wbc.policy.selection.selection_section`; ValueError before anything
    is written unless the rule chooses the exported checkpoint)."""
    run_dir, policy_dir = Path(run_dir), Path(policy_dir)
    meta = json.loads((policy_dir / "policy.json").read_text())
    record = json.loads((run_dir / "run.json").read_text())
    checkpoint_iteration = _checkpoint_iteration(meta["training"]["checkpoint"])
    if screens:
        if selection:
            raise ValueError("a card's selection comes from screens or from a file, not both")
        selection = screen_selection(run_dir, screens, checkpoint_iteration)
    stages, rows = staged_curve(run_dir, checkpoint_iteration)
    fields = list(dict.fromkeys(k for r in rows for k in r))  # stages may differ in columns
    with (policy_dir / "learning_curve.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
    variant = meta["variant"]
    plot_curve(rows, policy_dir / "learning_curve.png", f"{variant}: training")
    evals = card_evaluation(policy_dir, episodes, seed)
    last = rows[-1]
    settings = record["settings"]
    lines = [
        f"# Training card: `{variant}`",
        "",
        f"- Checkpoint: `{meta['training']['checkpoint']}` of run `{run_dir.name}`; stages: "
        f"{' then '.join(stages)}; {int(last['iteration']) + 1} PPO iterations and "
        f"{int(last['env_steps']):,} env steps in all.",
        f"- Training terrain: `{settings['terrain']}`; {settings['num_envs']} environments; seed "
        f"{settings['seed']}; initialized from: {record.get('init_from') or 'scratch'}.",
        f"- Wall time: {last['wall_time_s'] / 3600:.2f} h of training (all stages) on "
        f"{platform.machine()} ({platform.processor() or 'CPU'}), 2 cores, no GPU; other jobs "
        "shared the machine.",
        f"- Command curriculum progress at the end: {last['command_progress']:.2f} "
        f"(terrain level {last['terrain_level']:.2f}).",
        f"- Last iteration: reward {last['mean_reward']:.2f}, episode {last['mean_episode_length_s']:.1f} s, "  # noqa: E501
        f"velocity error {last['lin_vel_error_mps']:.3f} m/s (random commands).",
        recipe_line(record),
        "",
        "![learning curve](learning_curve.png)  (data: `learning_curve.csv`)",
        "",
    ]
    lines += evaluation_section(evals, episodes, seed)
    if selection:
        lines += ["", *selection]
    command = (
        f"python experiments/export.py {run_dir} {policy_dir} --checkpoint "
        f"{meta['training']['checkpoint']} --card"
    )
    if screens:
        command += " --screen " + " ".join(str(p) for p in screens)
    elif selection:
        command += " --selection SELECTION.md"
    note = " (SELECTION.md: the section above)" if selection and not screens else ""
    lines += ["", f"Produced by `{command}`{note}.", ""]
    path = policy_dir / "training_card.md"
    path.write_text("\n".join(lines))
    (policy_dir / "evaluation.json").write_text(json.dumps(evals, indent=2))
    return path
