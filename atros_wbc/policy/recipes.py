"""Training recipes: named sequences of stages, each a complete :class:`RunSettings`, run end
to end by one command (``experiments/train.py --recipe NAME --run-dir DIR``).

A stage trains for ``iterations`` iterations in its own folder ``DIR/<k>-<name>`` (checkpoints,
learning curve, ``run.json``) and hands its last checkpoint to the next stage (``--init-from``;
``init_env`` also hands over the environment state: curriculum levels). A stage that finished
writes ``stage.json``; running the recipe again skips it, resumes a stage that was killed
(bit-identical, from its last checkpoint) and starts the ones not begun. Nothing outside ``DIR``
is read or written, and a folder that holds another recipe's stage is refused.

:data:`RECIPES` holds the shipped lineage's settings, transcribed from the ``run.json`` of each
run in ``checkpoints/`` (iterations: the checkpoint the next stage started from). Those runs
trained before the box stairs (``docs/training-log.md``), so the recipe rebuilt today trains the
same stages on today's world; the last stages are the ones on box stairs.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from atros_wbc.policy.runner import latest_checkpoint
from atros_wbc.policy.train import RunSettings, train

STAGE_RECORD = "stage.json"
"""Written into a stage's folder when the stage is complete."""


@dataclass(frozen=True)
class Stage:
    """One training run of a recipe."""

    name: str
    settings: RunSettings
    iterations: int
    """Iterations of the run; its last checkpoint starts the next stage."""
    action_std: float | dict[str, float] | None = None
    """Initial action noise std of the stage (explore again after the previous stage)."""
    init_env: bool = False
    """Start in the previous stage's environment state (same terrain and number of envs)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"stage {self.name!r}: iterations must be >= 1, got {self.iterations}")


@dataclass(frozen=True)
class Recipe:
    """Stages run in order, each from the last checkpoint of the one before."""

    name: str
    stages: tuple[Stage, ...]
    description: str = ""

    def __post_init__(self) -> None:
        names = [s.name for s in self.stages]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"recipe {self.name!r} needs stages with distinct names, got {names}")
        if self.stages[0].init_env:
            raise ValueError(f"recipe {self.name!r}: the first stage has no environment to take")

    @property
    def command(self) -> str:
        """The command that reproduces the recipe from scratch."""
        return f"python experiments/train.py --recipe {self.name} --run-dir runs/{self.name}"

    def stage_dirs(self, run_dir: Path) -> list[Path]:
        return [Path(run_dir) / f"{k + 1:02d}-{s.name}" for k, s in enumerate(self.stages)]


class RecipeError(ValueError):
    """A run folder that does not belong to this recipe."""


def run_recipe(recipe: Recipe, run_dir: Path, iterations_scale: float = 1.0) -> Path:
    """Run (or continue) every stage of ``recipe`` in ``run_dir``; returns the last stage's
    last checkpoint. ``iterations_scale``: not for real runs (tests): each stage's iterations
    times this, at least 1."""
    previous: Path | None = None
    for stage, stage_dir in zip(recipe.stages, recipe.stage_dirs(run_dir), strict=True):
        iterations = max(1, round(stage.iterations * iterations_scale))
        record = stage_dir / STAGE_RECORD
        if record.exists():
            previous = stage_dir / json.loads(record.read_text())["final_checkpoint"]
            continue
        settings_file = stage_dir / "run.json"
        if settings_file.exists():
            saved = json.loads(settings_file.read_text())["settings"]
            if RunSettings(**saved) != stage.settings:
                raise RecipeError(
                    f"{stage_dir} holds a run with other settings than stage {stage.name!r} of "
                    f"recipe {recipe.name!r}; use another --run-dir"
                )
            has_checkpoint = any(stage_dir.glob("model_*.pt"))
            if not has_checkpoint:
                raise RecipeError(
                    f"{stage_dir} was begun but holds no checkpoint to resume from: remove it "
                    "to start the stage again"
                )
        else:
            has_checkpoint = False
        print(f"recipe {recipe.name}: stage {stage_dir.name} ({iterations} iterations)", flush=True)
        if has_checkpoint:
            train(stage.settings, iterations, stage_dir, resume=True)
        else:
            train(
                stage.settings,
                iterations,
                stage_dir,
                init_from=previous,
                action_std=stage.action_std,
                init_env=stage.init_env,
            )
        previous = latest_checkpoint(stage_dir)
        stage_record = {
            "recipe": recipe.name,
            "stage": stage.name,
            "iterations": iterations,
            "final_checkpoint": previous.name,
            "settings": asdict(stage.settings),
        }
        record.write_text(json.dumps(stage_record, indent=2))
    assert previous is not None
    return previous


# ---------------------------------------------------------------------------------------------
# The recipes
# ---------------------------------------------------------------------------------------------
_STAIRS = RunSettings(
    variant="hybrid",
    num_envs=256,
    terrain="curriculum-stairs",
    heading_fraction=0.75,
    estimator_learning_rate=1e-4,
    max_init_level=6,
    symmetry=True,
    mirror_loss_coef=1.0,
)

_FINE = replace(
    _STAIRS, promote_distance=2.5, reward_overrides={"weights": {"tracking_lin_vel_fine": 0.5}}
)
"""Stair stage I's settings: the narrow tracking kernel beside the wide one."""

_BOX2 = replace(
    _FINE,
    max_init_level=3,
    seed=6,
    command_overrides={"stair_speed": (0.3, 0.8)},
    reward_overrides={"weights": {"tracking_lin_vel_fine": 0.5, "riser_lift": 1.0}},
)
"""Box stair stage 2: on step tiles, commands square to the risers at 0.3-0.8 m/s forwards or
backwards (the ranges elsewhere reach 2 m/s at any heading), and riser_lift doubled."""

_BOX3 = replace(
    _BOX2,
    seed=7,
    reward_overrides={
        "weights": {
            "tracking_lin_vel_fine": 0.5,
            "riser_lift": 1.0,
            "electrical_legs": -1e-3,
            "electrical_wheels": -1e-3,
        }
    },
)
"""Box stair stage 3: stage 2's settings with the motors' electrical power charged (1e-3 per W,
legs and wheels: about 4 % of the tracking reward for the 40 W by which stage 2's checkpoint 550
still exceeded the drive-mode WBC's 55 W on flat ground at 1 m/s)."""

_BOX4 = replace(
    _BOX3,
    seed=8,
    reward_overrides={
        "weights": {
            "tracking_lin_vel_fine": 0.5,
            "riser_lift": 1.0,
            "riser_lift_trailing": 1.0,
            "electrical_legs": -1e-3,
            "electrical_wheels": -1e-3,
        }
    },
)
"""Box stair stage 4: stage 3's settings plus ``riser_lift_trailing`` 1.0 (the trailing pair's
riser lift paid twice: stage 3 lifted the front pair forwards and left the rear pair against
the risers), the curriculum levels handed over from stage 3."""

_BOX11 = replace(
    _BOX4,
    riser_start_share=0.25,
    reward_overrides={"weights": {**_BOX4.reward_overrides["weights"], "wheel_spread": -20.0}},
)
"""Box stair stage 11: stage 4's settings plus riser starts (a quarter of the stair-up resets
start at rest against a riser, where stage 4's policy stalled) and ``wheel_spread`` -20 (the
stretched stall posture charged), the curriculum levels handed over from stage 4."""

_BOX13 = replace(
    _BOX11,
    terrain="curriculum-stairs-flat",
    seed=9,
    max_init_level=5,
    desired_kl=0.005,
)
"""Box stair stage 13: stage 11's rewards on the grid with twice the flat columns (stage 11
lost flat-ground tracking), with half the policy step (PPO's target KL 0.005) and the action
noise restarted at std 0.3 (stage 11 ended near 0.65): a smaller exploration noise makes the
trained noisy policy closer to the deterministic one that is deployed."""

HYBRID = Recipe(
    name="hybrid",
    description=(
        "The shipped hybrid's lineage (checkpoints/hybrid-flat ... hybrid-stairs11), then the "
        "stages on box stairs (hybrid-boxstairs1 ... -boxstairs4, -boxstairs11, -boxstairs13)."
    ),
    stages=(
        Stage("flat", RunSettings(num_envs=512, terrain="flat"), 301),
        Stage("grass", RunSettings(num_envs=256, terrain="grass", save_interval=10), 391),
        Stage("curriculum", RunSettings(num_envs=256, terrain="curriculum", save_interval=10), 341),
        Stage("curriculum2", RunSettings(num_envs=256, terrain="curriculum"), 1376),
        Stage("stairs", RunSettings(num_envs=256, terrain="curriculum-stairs"), 601, 0.8),
        Stage("stairs2", RunSettings(num_envs=256, terrain="curriculum-stairs"), 201, 0.8),
        Stage(
            "stairs3",
            RunSettings(num_envs=256, terrain="curriculum-stairs", heading_fraction=0.75),
            1101,
        ),
        Stage("stairs5", _STAIRS, 426),
        Stage("stairs6", replace(_STAIRS, promote_distance=2.5), 701),
        Stage("stairs11", replace(_FINE, seed=4, save_interval=5), 51, init_env=True),
        Stage("boxstairs1", replace(_FINE, max_init_level=3, seed=5), 651),
        Stage("boxstairs2", _BOX2, 676),
        Stage("boxstairs3", _BOX3, 576),
        Stage("boxstairs4", _BOX4, 401, init_env=True),
        Stage("boxstairs11", _BOX11, 401, init_env=True),
        Stage("boxstairs13", _BOX13, 226, action_std=0.3),
    ),
)

NO_ENERGY = Recipe(
    name="no-energy",
    description="hybrid without energy terms on flat ground (checkpoints/noenergy-flat).",
    stages=(Stage("flat", RunSettings(variant="no-energy", num_envs=512, terrain="flat"), 300),),
)

LEGGED = Recipe(
    name="legged",
    description="wheels braked, stepping rewards (checkpoints/legged-flat, legged-grass).",
    stages=(
        Stage("flat", RunSettings(variant="legged", num_envs=256, terrain="flat"), 901),
        Stage("grass", RunSettings(variant="legged", num_envs=256, terrain="grass"), 250),
    ),
)

TINY = Recipe(
    name="tiny",
    description="Two 2-iteration stages on 8 environments: the test suite's end-to-end recipe.",
    stages=(
        Stage(
            "flat", RunSettings(num_envs=8, terrain="flat", save_interval=1, num_steps_per_env=8), 2
        ),
        Stage(
            "stairs",
            RunSettings(num_envs=8, terrain="stairs_up", save_interval=1, num_steps_per_env=8),
            2,
            action_std=0.8,
        ),
    ),
)

RECIPES: dict[str, Recipe] = {r.name: r for r in (HYBRID, NO_ENERGY, LEGGED, TINY)}
"""Every recipe by name."""

__all__ = ["RECIPES", "Recipe", "RecipeError", "Stage", "run_recipe"]
