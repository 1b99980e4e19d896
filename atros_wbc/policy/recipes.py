"""Training recipes: named sequences of stages, each a complete :class:`RunSettings`, run end
to end by one command (``experiments/train.py --recipe NAME --run-dir DIR``).

A stage trains for ``iterations`` iterations in its own folder ``DIR/<k>-<name>`` (checkpoints,
learning curve, ``run.json``) and hands its last checkpoint to the next stage (``--init-from``;
``init_env`` also hands over the environment state: curriculum levels). A stage that finished
writes ``stage.json``; running the recipe again skips it, resumes a stage that was killed
(bit-identical, from its last checkpoint) and starts the ones not begun. Nothing outside ``DIR``
is read or written, and a folder that holds another recipe's stage is refused.

:data:`RECIPES` holds the ``hybrid`` recipe, trained from scratch in two stages on the stair
grid, and its ablations as variants of it with exactly one difference each (:func:`variant_of`):
``no-energy`` (the energy terms off) and ``legged`` (wheels braked, the stepping rewards), same
stages, budget, randomization and seeds. The lineage of 16 patched stages that the policy shipped
before it came from is told in ``docs/training-log.md`` (each run's ``run.json`` is in
``checkpoints/``).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from atros_wbc.policy.runner import (
    checkpoint_iteration,
    latest_checkpoint,
    strip_checkpoint,
    truncate_curve,
)
from atros_wbc.policy.train import RunSettings, saved_settings, train, used_run_dir
from atros_wbc.sim.config import DRIVE_TRAIN_ERRORS, CommandConfig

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
    seed: int = 0
    """Training seed index (:func:`with_seed`): 0 for the recipe as written."""

    def __post_init__(self) -> None:
        names = [s.name for s in self.stages]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"recipe {self.name!r} needs stages with distinct names, got {names}")
        if self.stages[0].init_env:
            raise ValueError(f"recipe {self.name!r}: the first stage has no environment to take")

    @property
    def run_name(self) -> str:
        """Its run folder's and policy's name: ``<name>``, or ``<name>-seed<k>`` for seed k."""
        return f"{self.name}-seed{self.seed}" if self.seed else self.name

    @property
    def command(self) -> str:
        """The command that reproduces the recipe from scratch."""
        seed = f" --seed {self.seed}" if self.seed else ""
        return (
            f"python experiments/train.py --recipe {self.name}{seed} --run-dir runs/{self.run_name}"
        )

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


def snapshot_stage(
    stage_dir: Path, out_dir: Path, iterations: Sequence[int] | None = None
) -> list[Path]:
    """Keep a stage's progress in a small folder that can be committed (``checkpoints/``): its
    ``run.json`` (``snapshot_of`` naming ``stage_dir``), its learning curve up to the folder's
    latest checkpoint and the policy-only copies (:func:`~atros_wbc.policy.runner.strip_checkpoint`,
    curricula kept) of its checkpoints ``model_<iteration>.pt`` (default: the latest; e.g. a
    shipped checkpoint and its neighbours). A folder of an earlier snapshot of the same run
    takes the newer checkpoints beside its own; one of another run, or one that holds one of
    them already, is refused before anything is written. Returns the written checkpoints."""
    stage_dir, out_dir = Path(stage_dir), Path(out_dir)
    if iterations is None:
        sources = [latest_checkpoint(stage_dir)]
    else:
        sources = [stage_dir / f"model_{i}.pt" for i in sorted(set(iterations))]
    if not sources:
        raise ValueError("no iterations to keep")
    for source in sources:
        if not source.exists():
            raise FileNotFoundError(f"no checkpoint {source}")
    record = json.loads((stage_dir / "run.json").read_text())
    out_record = out_dir / "run.json"
    kept: list[str] = []
    if out_record.exists():
        theirs = json.loads(out_record.read_text())
        if (theirs.get("settings"), theirs.get("started")) != (
            record["settings"],
            record.get("started"),
        ):
            raise RecipeError(f"{out_dir} holds another run's snapshot; give another folder")
        kept = theirs.get("snapshot_of", [])
    elif used_run_dir(out_dir):
        raise RecipeError(f"{out_dir} holds a run that is no snapshot of {stage_dir}")
    targets = [out_dir / source.name for source in sources]
    for target in targets:
        if target.exists():
            raise FileExistsError(f"{target} exists already")
    out_dir.mkdir(parents=True, exist_ok=True)
    for source, target in zip(sources, targets, strict=True):
        strip_checkpoint(source, target)
    # the stage folder it keeps: a later stage's init_from points there (card.locate_run)
    record["snapshot_of"] = sorted({*kept, stage_dir.as_posix()})
    out_record.write_text(json.dumps(record, indent=2))
    curve = stage_dir / "learning_curve.csv"
    if curve.exists():
        shutil.copyfile(curve, out_dir / curve.name)
        # up to the folder's latest checkpoint (an older one kept later cuts no rows off)
        truncate_curve(out_dir / curve.name, checkpoint_iteration(latest_checkpoint(out_dir)) + 1)
    return targets


def continue_stage(recipe: Recipe, run_dir: Path, snapshot: Path) -> Path:
    """Put a stage's snapshot (:func:`snapshot_stage`) into its folder of ``run_dir``, so that
    :func:`run_recipe` continues the stage from the snapshot's latest checkpoint (policy-only:
    every episode restarted, recorded in ``run.json``), e.g. on a fresh clone. The stage is the
    one whose settings the snapshot's ``run.json`` holds; the stages before it must be done in
    ``run_dir`` and its own folder unused. Returns the stage folder."""
    snapshot = Path(snapshot)
    record_file = snapshot / "run.json"
    if not record_file.exists():
        raise FileNotFoundError(f"no run.json in {snapshot}: not a stage snapshot")
    record = json.loads(record_file.read_text())
    settings = saved_settings(record["settings"])
    dirs = recipe.stage_dirs(run_dir)
    index = next((k for k, s in enumerate(recipe.stages) if s.settings == settings), None)
    if index is None:
        raise RecipeError(f"{snapshot} holds no stage of recipe {recipe.run_name!r}")
    for stage, earlier in zip(recipe.stages[:index], dirs[:index], strict=True):
        if not (earlier / STAGE_RECORD).exists():
            raise RecipeError(
                f"stage {stage.name!r} before {recipe.stages[index].name!r} is not done in "
                f"{run_dir}: continue that one first"
            )
    stage_dir = dirs[index]
    if used_run_dir(stage_dir):
        raise RecipeError(f"{stage_dir} holds a run already; give another --run-dir")
    checkpoint = latest_checkpoint(snapshot)
    stage_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(checkpoint, stage_dir / checkpoint.name)
    for name in ("learning_curve.csv", "run.json"):  # run.json last: it marks the stage begun
        if (snapshot / name).exists():
            shutil.copyfile(snapshot / name, stage_dir / name)
    return stage_dir


# ---------------------------------------------------------------------------------------------
# The recipes
# ---------------------------------------------------------------------------------------------
HYBRID_COMMANDS: dict = {
    "stair_speed": (0.3, 0.8),
    "stair_heading_noise": 0.5,
    "stair_forward_share": 0.7,
    "spin_fraction": 0.15,
    "lateral_fraction": 0.35,
    "drive_fraction": 0.3,
    "curriculum": False,
    "initial_ranges": CommandConfig().final_ranges,
}
"""The recipe's command sampling over :class:`~atros_wbc.sim.config.CommandConfig`: the final
ranges (vx +-2 m/s, vy +-0.8 m/s, yaw rate +-1.5 rad/s) from the first iteration; on stair and
curb tiles |vx| 0.3-0.8 m/s, 70 % of them forwards (the harder way up: the first run climbed 13
cm flights backwards in 80-100 % of the screening episodes from iteration 2,500 on and forwards
in 0-80 %, swinging between checkpoints), with a heading held square to the risers +-0.5 rad (an
approach at up to 29 deg); everywhere 15 % of the moving commands turn in place (on step tiles
too: turning on a tread or a landing), 35 % move sideways only (vx = 0, no yaw rate, |vy|
0.2-0.8 m/s; not on step tiles, where stair commands replace them) and 30 % drive with no
sideways part (vy = 0: a joystick's usual command and the tracking grid's; of the draws over all
three ranges 81 % carry a sideways part of 0.15 m/s or more, a steering command to the stepping
terms, so the fifth run met a turn while driving without one in about a tenth of its moving
commands; its weakest screened yaw ratio, a 1 rad/s turn at 1 m/s, was 0.70 at iteration 2,500),
the others as drawn from the ranges, 30 % of them holding a random heading. Sideways draws of
their own, since with vy drawn beside vx and a turn the recipe's third run tracked 0.00-0.02 of
a lateral command up to iteration 1,925 while its turns in place reached 0.69; 35 % of them,
since at 15 % (of the moving commands on the grid's 45 % of tiles without steps) the fourth run
tracked 0.00-0.02 up to 2,075 too. No command curriculum: in the recipe's first run it never
widened the initial ranges (vx +-1.5, vy +-0.5, yaw rate +-1.0) in 4,300 iterations, since on
the stair grid a share of the episodes end early and the pooled tracking stayed below its
threshold, so only the last stage would have seen the tracking targets' 2 m/s and 1.5 rad/s."""

HYBRID_REWARDS: dict = {
    "weights": {
        "tracking_lin_vel_fine": 0.5,
        "tracking_ang_vel": 0.75,
        "tracking_lat_vel": 1.0,
        "riser_lift": 1.0,
        "riser_lift_trailing": 1.0,
        "wheel_spread": -20.0,
        "wheel_lateral_slip": -0.1,
        "steering_trot": 0.5,
        "steering_steps": 5.0,
        "steering_stride": 20.0,
        "tracking_ang_vel_fine": 0.5,
    },
    "step_posture_scale": 0.1,
    "steer_spin_max_speed": 2.5,
}
"""The recipe's rewards over the variant's (``docs/policy.md``): the narrow speed kernel beside the
wide one, and under turn commands the yaw rate's narrow kernel beside its wide one
(``tracking_ang_vel_fine`` 0.5, |yaw rate| >= 0.3 rad/s: with the narrow speed kernel alone a
turn while driving, which skid steering slows a little, costs more in the speed kernels than it
earns in the wide yaw kernel; paid under every command it paid for holding the yaw still, and
the sixth run's first start turned at 0.00-0.02 of a 1 rad/s command at 500 and 750 iterations,
where the fifth run turned at 0.32 and 0.63) and, under sideways commands, the lateral speed's
own kernel (``tracking_lat_vel`` 1.0: in the joint kernel a robot that never moves sideways
keeps 37 % under a pure 0.5 m/s sideways command) and each step's stride to the commanded side
(``steering_stride`` 20: a 2 Hz trot's eight touchdowns a second at 0.1 m earn 0.32 per second,
a quarter of what tracking a 0.5 m/s sideways command adds to both kernels; the recipe's third
and fourth runs, with the air time paid alone, tracked 0.00-0.02 of a sideways command); yaw
tracking at 0.75 (HIMLoco's Go2W weight; 0.5 before) and the wheels' sideways slip charged at a
fifth of before, since skid steering slips by design (a turn in place at 1 rad/s drags each
wheel 0.19 m/s along its axle); every wheel's lift at a riser paid, the trailing pair's twice,
and legs stretched apart charged (the lineage's stall posture); a trot's contact pattern paid
under lateral commands and turns (every turn, below) (``steering_trot``: the recipe's first run
tracked 0-1 % of a lateral command after 23 M samples, its rolling policy never found the steps
a sideways motion needs) and, under the same commands, each step's air time at touchdown
(``steering_steps`` 5, times the 0.02 s step and the air time: a trot at 2 Hz, eight touchdowns
of 0.25 s a second, earns 0.2 per second, a first 0.1 s lift 0.01; the second run, with the trot
pattern alone, earned 0.005 per second from it after 750 iterations and tracked no lateral
command); the posture penalties at a tenth on stair and curb tiles (``step_posture_scale``: a
climb pitches, lifts and rocks the trunk by design; the first run's stair-up columns stalled at
10 cm risers from iteration 3,000 to 4,300, where it was stopped). Every turn of 0.3 rad/s or
more is a steering command to the stepping terms, at any forward speed (``steer_spin_max_speed``
2.5 m/s, above the vx range; 0.3 m/s, turns in place only, before): in the fifth run 81 % of the
turns while driving carried a sideways part and were paid for steps, and it turned with lifted
wheels from about iteration 500 (weakest screened yaw ratio 0.32); with the drive commands'
turns unpaid, the sixth run's second start turned at 0.00 of a 1 rad/s command at 500 and 600
(``docs/training-log.md``). Its steps came onto the straight (a wheel off the ground driving
straight 92 % of the time at 2,000, ``screen.py --courses roll``), as the fifth run's did until
about 2,900; neither charging them (``needless_lift`` -0.5, the eighth run) nor 15 % straight
commands of its own (``CommandConfig.straight_fraction``, the ninth run) kept the straight
rolling early (45 % at 750, 64 % at 500), and neither run turned by then (weakest yaw ratio
-0.02 and 0.01)."""

HYBRID_POLISH_REWARDS: dict = {
    **HYBRID_REWARDS,
    "weights": {
        **HYBRID_REWARDS["weights"],
        "needless_lift": -1.0,
        "tracking_ang_vel_driving": 2.0,
    },
    "steer_spin_max_speed": 0.3,
    "turn_drive_min_speed": 0.5,
}
"""The polish stage's rewards: the train stage's, with turns while driving no longer paid for
steps (``steer_spin_max_speed`` 0.3 m/s: turns in place only), wheels lifted under a straight
command charged (``needless_lift`` -1 per wheel and second) and a turn at speed paid its narrow
yaw kernel once more (``tracking_ang_vel_driving`` 2.0 at |vx| >= 0.5 m/s). The stepping terms
under every turn teach the turns and the sideways steps (the train stage), and once learnt the
steps spread onto the straight: the seventh run's train stage drove straight with a wheel off
the ground 86-87 % of the time from about iteration 4,300 (CoT elec at 1 m/s 0.37-0.40 against
0.20-0.27 where it rolled), and a polish stage on the train stage's rewards still did at its
iteration 300 (78 %, 0.43); with these, 9 % at 100 and 0 % from 200 on (0.23-0.26), the turns
kept. Without the extra kernel the polish's weakest turn was a gentle one at speed on the
nominal model (the earlier candidate on report seeds: 0.73 of 0.5 rad/s at 1.5 m/s); the kernel
alone, at 0.5 or 2.0, did not lift such turns into the band (polish runs H and I), the kernel
with commands that turn at speed (:data:`HYBRID_POLISH_COMMANDS`) did (run J,
``docs/training-log.md``)."""

HYBRID_POLISH_COMMANDS: dict = {
    **HYBRID_COMMANDS,
    "drive_fraction": 0.25,
    "lateral_fraction": 0.3,
    "turn_drive_fraction": 0.15,
    "turn_drive_min_speed": 0.5,
}
"""The polish stage's commands: the train stage's, with 15 % of the moving commands turning at
speed (|vx| 0.5-2 m/s, |yaw rate| 0.3-1.5 rad/s, no sideways part), a third each from the
drive, the sideways and the free draws (0.3 -> 0.25, 0.35 -> 0.3, 0.2 -> 0.15). Drawn from the
ranges, a turn at 1 m/s or more is a few per cent of the commands on a grid of 55 % stair
tiles, and paying it more did not teach it (``HYBRID_POLISH_REWARDS``)."""

_TRAIN = RunSettings(
    variant="hybrid",
    num_envs=256,
    terrain="curriculum-stairs-flat",
    seed=0,
    heading_fraction=0.3,
    promote_distance=2.5,
    riser_start_share=0.25,
    symmetry=True,
    mirror_loss_coef=1.0,
    learner_threads=2,
    command_overrides=HYBRID_COMMANDS,
    reward_overrides=HYBRID_REWARDS,
    randomization_overrides=DRIVE_TRAIN_ERRORS,
)
"""The recipe's main stage: from scratch on the stair grid (55 % stairs, flat, grass, slopes),
curriculum levels promoted after 2.5 m, a quarter of the stair-up resets at rest against a
riser, every PPO mini-batch mirrored left-right with the mirror loss; the update on two torch
threads (the physics pool's cores are idle then: 0.83x the iteration, docs/benchmarks.md)."""

HYBRID = Recipe(
    name="hybrid",
    description=(
        "From scratch: 5,500 iterations on the stair grid, then 1,000 more with a third less "
        "action noise, half the policy step, steps paid under turns in place only, wheels "
        "lifted on the straight charged and turns at speed commanded and paid (39.9 M samples)."
    ),
    stages=(
        Stage("train", _TRAIN, 5500),
        Stage(
            "polish",
            replace(
                _TRAIN,
                seed=1,
                desired_kl=0.005,
                estimator_learning_rate=1e-4,
                reward_overrides=HYBRID_POLISH_REWARDS,
                command_overrides=HYBRID_POLISH_COMMANDS,
            ),
            1000,
            action_std=0.3,
            init_env=True,
        ),
    ),
)


def variant_of(recipe: Recipe, variant: str) -> Recipe:
    """``recipe`` with every stage trained as ``variant`` (``policy.config.VARIANTS``): the
    one difference of an ablation; stages, budget, randomization and seeds unchanged."""
    stages = tuple(replace(s, settings=replace(s.settings, variant=variant)) for s in recipe.stages)
    description = f"{recipe.name} recipe as the {variant!r} variant: {recipe.description}"
    return Recipe(name=variant, stages=stages, description=description)


SEED_STRIDE = 100
"""Seed offset per training seed index (:func:`with_seed`): above every stage's own seed, so
the seeds of two indices never meet."""


def with_seed(recipe: Recipe, seed: int) -> Recipe:
    """``recipe`` trained on training seed index ``seed`` (0: the recipe itself): every stage's
    seed shifted by ``seed * SEED_STRIDE`` (the physics, the randomization, the commands and
    the networks' initialization follow it), the stages, budget and settings otherwise the
    same; its run and policy are named ``<name>-seed<seed>`` (the report's per-seed rows)."""
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if seed == 0:
        return recipe
    if recipe.seed:
        raise ValueError(f"recipe {recipe.name!r} is seeded already (seed {recipe.seed})")
    if any(not 0 <= s.settings.seed < SEED_STRIDE for s in recipe.stages):
        raise ValueError(f"recipe {recipe.name!r}: stage seeds must lie in [0, {SEED_STRIDE})")
    stages = tuple(
        replace(s, settings=replace(s.settings, seed=s.settings.seed + seed * SEED_STRIDE))
        for s in recipe.stages
    )
    return replace(recipe, stages=stages, seed=seed)


NO_ENERGY = variant_of(HYBRID, "no-energy")
LEGGED = variant_of(HYBRID, "legged")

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


def samples(recipe: Recipe) -> int:
    """Environment steps the recipe trains on in all (every stage's iterations x envs x steps)."""
    return sum(
        s.iterations * s.settings.num_envs * s.settings.num_steps_per_env for s in recipe.stages
    )


__all__ = [
    "RECIPES",
    "SEED_STRIDE",
    "Recipe",
    "RecipeError",
    "Stage",
    "run_recipe",
    "samples",
    "variant_of",
    "with_seed",
]
