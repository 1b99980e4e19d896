"""Training entry point (used by ``experiments/train.py``): builds the environment and the runner
for a variant, resumes from a run directory, and writes ``run.json`` with everything needed
to rebuild the same run."""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from atros_wbc.policy.action_noise import (
    ActionStd,
    action_std_vector,
    check_action_std,
    named_actions,
)
from atros_wbc.policy.config import VARIANTS, env_overrides, train_config
from atros_wbc.policy.runner import PRPNRunner, latest_checkpoint, load_env_state
from atros_wbc.sim import make_env
from atros_wbc.sim.config import (
    PHYSICS_BACKENDS,
    CommandConfig,
    RandomizationConfig,
    RewardConfig,
    with_overrides,
)


def _tuples(value: Any) -> Any:
    """``value`` with its lists, nested ones too, made tuples (the config's form of a range)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value


@dataclass
class RunSettings:
    """What defines a training run; stored in ``run.json`` and reused by ``--resume``."""

    variant: str = "hybrid"
    num_envs: int = 512
    terrain: str = "flat"
    seed: int = 0
    num_threads: int = 2
    """Threads of the physics pool (``mujoco.rollout``) during the rollout."""
    learner_threads: int = 1
    """torch intra-op threads of the PPO and estimator update (``PRPNPPO.learner_threads``);
    the rollout runs on one. Results differ from another count by float32 rounding (reduction
    order), so a resumed run keeps its count; 1 in every run before the setting (their
    ``run.json`` has no such field). More than 1 needs ``OMP_WAIT_POLICY=PASSIVE`` before torch
    starts (``experiments/train.py`` sets it): spin-waiting OpenMP threads made the update
    4-25x slower whenever another process held a core (docs/benchmarks.md)."""
    save_interval: int = 25
    num_steps_per_env: int = 24
    heading_fraction: float = 0.0
    """Share of the moving commands that hold a random heading (``CommandConfig``); 0 in the
    runs before the stair stage (their ``run.json`` has no such field)."""
    estimator_learning_rate: float = 1e-3
    """Adam learning rate of the PRPN estimator (encoder, target encoder, prototypes); 1e-3 in
    every run before stair stage D (their ``run.json`` has no such field)."""
    max_init_level: int = 2
    """Terrain curriculum: environments start at levels ``0..max_init_level`` (the
    environment's default 2 in every run before stair stage D). A run continued from a
    curriculum policy can start near the levels it had reached instead of climbing back."""
    promote_distance: float | None = None
    """Terrain curriculum: distance from the spawn point [m] that promotes an environment
    (``CurriculumConfig.promote_distance``); None = half a tile, as in every run before stair
    stage F (their ``run.json`` has no such field)."""
    riser_start_share: float = 0.0
    """Share of the resets on stair-up tiles that start at rest against a riser
    (``CurriculumConfig.riser_start_share``); 0 in every run before box stair stage 9 (their
    ``run.json`` has no such field)."""
    symmetry: bool = False
    """Left-right mirror augmentation of every PPO mini-batch (:mod:`atros_wbc.policy.symmetry`):
    off in every run before the mirrored turning stage (their ``run.json`` has no such field)."""
    mirror_loss_coef: float = 0.0
    """With ``symmetry``: weight of rsl-rl's mirror loss, the mean squared difference between
    the actor's action means on mirrored observations and its mirrored means on the originals
    (action units squared); 0 = augmentation only."""

    desired_kl: float = 0.01
    """PPO's adaptive learning-rate schedule: the KL divergence per update it steers the step
    size to (rsl-rl ``desired_kl``); 0.01 in every run before box stair stage 6 (their
    ``run.json`` has no such field). A smaller value moves the policy less per iteration, so
    the checkpoints saved side by side differ less (a fine-tune to select in)."""

    command_overrides: dict[str, Any] = field(default_factory=dict)
    """Command settings over the variant's (:class:`~atros_wbc.sim.config.CommandConfig`
    fields), e.g. ``{"stair_speed": (0.3, 0.8)}``; empty in every run before box stair stage 2."""

    backend: str = "native"
    """Physics backend of the environment (``make_env``): ``native`` (``mujoco.rollout``, every
    run before the Warp backend; their ``run.json`` has no such field) or ``warp``."""
    device: str = "cpu"
    """Torch device of the networks and, with ``backend="warp"``, the Warp device of the
    physics (``"cuda:0"``, or ``"cpu"``); the native backend runs on ``"cpu"``."""

    reward_overrides: dict[str, Any] = field(default_factory=dict)
    """Reward settings over the variant's (:class:`~atros_wbc.sim.config.RewardConfig` fields;
    ``weights`` merged term by term), e.g. ``{"tracking_sigma": 0.1}`` or ``{"weights":
    {"joint_torques": -1e-4}}``: a fine-tuning stage that charges what the last one did not.
    Empty (the variant's rewards) in every run before stair stage H."""

    randomization_overrides: dict[str, Any] = field(default_factory=dict)
    """Domain randomization settings over the defaults
    (:class:`~atros_wbc.sim.config.RandomizationConfig` fields), e.g. ``{"leg_friction_nm":
    (0.05, 0.4)}``; empty in every run before the from-scratch recipe."""

    def __post_init__(self) -> None:
        with_overrides(RewardConfig(), self.reward_overrides, path="reward_overrides.")
        self.randomization_overrides = {
            k: _tuples(v) for k, v in self.randomization_overrides.items()
        }
        with_overrides(
            RandomizationConfig(), self.randomization_overrides, path="randomization_overrides."
        )
        # JSON (run.json) gives lists where the config holds tuples: one form for comparisons
        self.command_overrides = {k: _tuples(v) for k, v in self.command_overrides.items()}
        with_overrides(CommandConfig(), self.command_overrides, path="command_overrides.")
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; valid: {', '.join(VARIANTS)}")
        if not 0.0 <= self.heading_fraction <= 1.0:
            raise ValueError(f"heading_fraction must be in [0, 1], got {self.heading_fraction}")
        if not (isinstance(self.max_init_level, int) and self.max_init_level >= 0):
            raise ValueError(f"max_init_level must be an integer >= 0, got {self.max_init_level}")
        if not (self.mirror_loss_coef >= 0.0 and math.isfinite(self.mirror_loss_coef)):
            raise ValueError(f"mirror_loss_coef must be >= 0, got {self.mirror_loss_coef}")
        if self.mirror_loss_coef and not self.symmetry:
            raise ValueError("mirror_loss_coef needs symmetry=True (the mirror of the batch)")
        if self.backend not in PHYSICS_BACKENDS:
            valid = ", ".join(PHYSICS_BACKENDS)
            raise ValueError(f"unknown backend {self.backend!r}; valid: {valid}")
        if self.backend == "native" and self.device != "cpu":
            raise ValueError(f"the native backend runs on the cpu, not {self.device!r}")
        lr = self.estimator_learning_rate
        if not (lr > 0.0 and math.isfinite(lr)):
            raise ValueError(f"estimator_learning_rate must be a positive number, got {lr}")
        if not (self.desired_kl > 0.0 and math.isfinite(self.desired_kl)):
            raise ValueError(f"desired_kl must be a positive number, got {self.desired_kl}")
        if not (isinstance(self.learner_threads, int) and self.learner_threads >= 1):
            raise ValueError(f"learner_threads must be an integer >= 1, got {self.learner_threads}")


def run_rewards(settings: RunSettings) -> RewardConfig:
    """The reward configuration a run trains on: the run's ``reward_overrides``, then its
    variant's weights over them (``policy.config.env_overrides``; ``with_overrides`` merges
    the weights). A variant's weights are what the variant is (``no-energy``'s energy terms at
    0, ``legged``'s stepping terms and no charge for lifted wheels), so a recipe's overrides,
    written for the hybrid, do not undo them in its ablations."""
    run = with_overrides(RewardConfig(), settings.reward_overrides)
    return with_overrides(run, env_overrides(settings.variant).get("rewards", {}))


def build_runner(settings: RunSettings, run_dir: Path | None) -> PRPNRunner:
    """Environment + runner for ``settings`` (logs and checkpoints in ``run_dir`` if given)."""
    torch.manual_seed(settings.seed)
    overrides = env_overrides(settings.variant)
    overrides["curriculum"] = {
        "max_init_level": settings.max_init_level,
        "promote_distance": settings.promote_distance,
        "riser_start_share": settings.riser_start_share,
    }
    if settings.reward_overrides:
        overrides["rewards"] = run_rewards(settings)
    if settings.randomization_overrides:
        overrides["randomization"] = {
            **overrides.get("randomization", {}),
            **settings.randomization_overrides,
        }
    if settings.heading_fraction or settings.command_overrides:
        commands = {**overrides.get("commands", {}), **settings.command_overrides}
        if settings.heading_fraction:
            commands["heading_fraction"] = settings.heading_fraction
        overrides["commands"] = commands
    env = make_env(
        settings.num_envs,
        terrain=settings.terrain,
        seed=settings.seed,
        num_threads=settings.num_threads,
        backend=settings.backend,
        device=settings.device,
        **overrides,
    )
    cfg = train_config(
        settings.variant,
        save_interval=settings.save_interval,
        num_steps_per_env=settings.num_steps_per_env,
        run_name=f"{settings.variant}-{settings.terrain}",
    )
    cfg["algorithm"]["estimator_learning_rate"] = settings.estimator_learning_rate
    cfg["algorithm"]["desired_kl"] = settings.desired_kl
    cfg["algorithm"]["learner_threads"] = settings.learner_threads
    if settings.symmetry:
        cfg["algorithm"]["symmetry_cfg"] = {
            "data_augmentation_func": "atros_wbc.policy.symmetry:augment",
            "use_data_augmentation": True,
            "use_mirror_loss": settings.mirror_loss_coef > 0.0,
            "mirror_loss_coeff": settings.mirror_loss_coef,
        }
    metadata = {"variant": settings.variant, "terrain": settings.terrain}
    log_dir = str(run_dir) if run_dir is not None else None
    return PRPNRunner(env, cfg, log_dir=log_dir, device=settings.device, metadata=metadata)


LEARNER_THREADS_BEFORE = 1
"""``learner_threads`` of a run whose ``run.json`` predates the setting (one torch thread)."""


def saved_settings(record: dict[str, Any]) -> RunSettings:
    """The settings of a ``run.json`` record's ``"settings"``: a field the record lacks takes
    the value the run trained with (``learner_threads``: :data:`LEARNER_THREADS_BEFORE`; the
    other fields' defaults are the values before they existed)."""
    return RunSettings(**{"learner_threads": LEARNER_THREADS_BEFORE, **record})


def openmp_spin_waits() -> bool:
    """Whether torch's OpenMP threads may spin-wait between parallel regions in this process:
    ``OMP_WAIT_POLICY`` is not ``PASSIVE`` (libgomp reads it once, when torch is imported)."""
    return os.environ.get("OMP_WAIT_POLICY", "").strip().upper() != "PASSIVE"


def native_settings(record: dict[str, Any], **fields: Any) -> RunSettings:
    """The settings of a run's ``run.json`` record (``record["settings"]``) on the native
    backend on the CPU, ``fields`` overridden: the same policy on either physics backend, so a
    run trained on a GPU exports, and matches its recipe stage, on any machine."""
    return RunSettings(**{**record, "backend": "native", "device": "cpu", **fields})


def used_run_dir(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run's results (settings, curve or checkpoints), which a new
    run there would overwrite or mix with its own."""
    run_dir = Path(run_dir)
    return any((run_dir / name).exists() for name in ("run.json", "learning_curve.csv")) or any(
        run_dir.glob("model_*.pt")
    )


def set_action_std(runner: PRPNRunner, std: ActionStd) -> None:
    """Set the runner's actor's action noise std (action units): every action's to a number,
    or per action group (``robot.constants.ACTION_GROUPS``) to a mapping's values (the other
    actions keep theirs)."""
    check_action_std(std)
    param = runner.alg.actor.distribution.std_param
    ids = named_actions(std)
    with torch.no_grad():
        param[ids] = torch.as_tensor(action_std_vector(std)[ids], dtype=param.dtype)


def train(
    settings: RunSettings,
    iterations: int,
    run_dir: Path,
    resume: bool = False,
    init_from: Path | None = None,
    action_std: ActionStd | None = None,
    init_env: bool = False,
    time_budget_s: float | None = None,
) -> PRPNRunner:
    """Train ``settings`` until ``iterations`` iterations are done, in ``run_dir``.

    With ``resume`` the settings come from ``run_dir/run.json`` and training continues from the
    latest checkpoint there (bit-identical; from a policy-only checkpoint with every episode
    restarted, which ``run.json``'s ``continuations`` records: :meth:`PRPNRunner.load`).
    ``init_from``: start a new run from a checkpoint's networks and
    optimizer state (e.g. a flat-ground policy continued on grass), iteration count restarting.
    ``action_std``: set the policy's action noise (every action's std, in action units, or
    per action group from a mapping such as ``{"front_legs": 0.05}``) at the
    start of a new run, e.g. to explore again after ``init_from`` a policy whose noise has
    shrunk (PPO learns it on from there). ``init_env``: with ``init_from``, the environment
    starts in the checkpoint's state too (terrain levels, command curriculum; same terrain and
    number of environments): a fine-tune of a curriculum policy that keeps its curricula.
    ``time_budget_s``: stop before an iteration that would end more than this many seconds
    [s] after the runner was built (the time per iteration measured on the run), saving the
    last finished iteration's checkpoint; None trains all ``iterations``.
    """
    if action_std is not None:
        check_action_std(action_std)
    if init_env and init_from is None:
        raise ValueError("init_env takes the environment state of init_from: give a checkpoint")
    if resume and action_std is not None:
        raise ValueError("action_std starts a new run; a resumed run keeps its learned noise")
    run_dir = Path(run_dir)
    settings_file = run_dir / "run.json"
    if not resume and used_run_dir(run_dir):
        raise FileExistsError(
            f"{run_dir} holds a training run already: --resume it, or give a new --run-dir"
        )
    if resume:
        if not settings_file.exists():
            raise FileNotFoundError(f"cannot resume: {settings_file} not found")
        settings = saved_settings(json.loads(settings_file.read_text())["settings"])
    run_dir.mkdir(parents=True, exist_ok=True)
    # one intra-op thread for the rollout: the physics pool has the cores then; the update
    # switches to ``learner_threads`` (PRPNPPO.update) and back
    torch.set_num_threads(1)
    if settings.learner_threads > 1 and openmp_spin_waits():
        warnings.warn(
            f"learner_threads={settings.learner_threads} with OMP_WAIT_POLICY unset or not "
            "PASSIVE: OpenMP's spin-waiting made the update 4-25x slower whenever another "
            "process held a core; set OMP_WAIT_POLICY=PASSIVE before torch is imported "
            "(experiments/train.py does)",
            RuntimeWarning,
            stacklevel=2,
        )
    runner = build_runner(settings, run_dir)
    if resume:
        checkpoint = latest_checkpoint(run_dir)
        runner.load(str(checkpoint))
        print(f"resumed {checkpoint} at iteration {runner.current_learning_iteration}", flush=True)
        if runner.continued is not None:
            # a policy-only checkpoint: the run is no longer one uninterrupted run; say where
            record = json.loads(settings_file.read_text())
            entry = {**runner.continued, "at": time.strftime("%Y-%m-%d %H:%M:%S")}
            record.setdefault("continuations", []).append(entry)
            settings_file.write_text(json.dumps(record, indent=2))
    else:
        if init_from is not None:
            runner.load(str(init_from), restore_env=False)
            runner.current_learning_iteration = 0
            if init_env:
                load_env_state(runner, init_from)
            print(f"initialized from {init_from}", flush=True)
        if action_std is not None:
            set_action_std(runner, action_std)
        record = {
            "settings": vars(settings),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "init_from": str(init_from) if init_from else None,
            "action_std": action_std,
            "init_env": init_env,
        }
        settings_file.write_text(json.dumps(record, indent=2))
    if time_budget_s is None:
        runner.learn_until(iterations)
    else:
        learn_within(runner, iterations, time.monotonic() + time_budget_s, settings.save_interval)
    return runner


def learn_within(runner: PRPNRunner, iterations: int, deadline: float, save_interval: int) -> None:
    """Train until ``iterations`` are done or the next iteration would end after ``deadline``
    (``time.monotonic()`` seconds). Trains in chunks that end on the save interval (each
    chunk's end writes a checkpoint, as rsl-rl does at the end of ``learn``), the first chunk
    one iteration long (kernel compilation and the first rollout); a chunk is only as long as
    the time left allows at the latest chunk's time per iteration."""
    per_iteration = None
    while runner.current_learning_iteration < iterations:
        done = runner.current_learning_iteration
        left = deadline - time.monotonic()
        if per_iteration is None:
            chunk = 1
        else:
            chunk = min(int(left // per_iteration), save_interval - done % save_interval)
        chunk = min(chunk, iterations - done)
        if chunk < 1 or left <= 0:
            break
        start = time.monotonic()
        runner.learn_until(done + chunk)
        per_iteration = (time.monotonic() - start) / chunk
        print(f"time budget: {max(deadline - time.monotonic(), 0.0):.0f} s left", flush=True)
