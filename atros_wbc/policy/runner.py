"""Training runner: rsl-rl-lib's OnPolicyRunner with complete, atomic checkpoints and a compact
progress display.

A checkpoint (``model_<iteration>.pt``) holds the algorithm (actor with the PRPN encoder,
critic, optimizers, estimator extras), the environment's full state (simulation, curriculum,
randomization, commands, RNG) and the torch RNG, so ``--resume`` continues exactly where an
uninterrupted run would be. Files are written to a temporary name and renamed.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import pickle
import re
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from atros_wbc.sim.terrain_grid import column_types
from atros_wbc.sim.terrain_tiles import TERRAIN_MIXES, grid_config

CURVE_FIELDS = (
    "iteration",
    "env_steps",
    "wall_time_s",
    "mean_reward",
    "mean_episode_length_s",
    "terrain_level",
    "command_progress",
    "lin_vel_error_mps",
    "estimator_velocity_loss",
    "estimator_policy_kl",
    "steps_per_s",
    "learning_rate",
    "action_std",
)


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not match the model/environment."""


class CompactLogger(Logger):
    """rsl-rl's logger (TensorBoard) with a one-line console display and a CSV learning curve."""

    curve_path: Path | None = None
    control_dt: float = 0.02
    total_iterations: int = 0

    def log(
        self,
        it: int,
        start_it: int,
        total_it: int,
        collect_time: float,
        learn_time: float,
        loss_dict: dict,
        learning_rate: float,
        action_std: torch.Tensor,
        **kwargs,
    ) -> None:
        extras = _mean_extras(self.ep_extras)
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(
                it,
                start_it,
                total_it,
                collect_time,
                learn_time,
                loss_dict,
                learning_rate,
                action_std,
                **kwargs,
            )
        steps = self.cfg["num_steps_per_env"] * self.num_envs
        row = {
            "iteration": it,
            "env_steps": self.tot_timesteps,
            "wall_time_s": round(self.tot_time, 2),
            "mean_reward": _mean(self.rewbuffer),
            "mean_episode_length_s": _mean(self.lenbuffer) * self.control_dt,
            "terrain_level": extras.get("/curriculum/terrain_level", float("nan")),
            "command_progress": extras.get("/curriculum/command_progress", float("nan")),
            "lin_vel_error_mps": extras.get("/tracking/lin_vel_error", float("nan")),
            "estimator_velocity_loss": loss_dict.get("estimator_velocity", float("nan")),
            "estimator_policy_kl": loss_dict.get("estimator_policy_kl", float("nan")),
            "steps_per_s": steps / max(collect_time + learn_time, 1e-9),
            "learning_rate": learning_rate,
            "action_std": float(action_std.detach().mean()),
        }
        if self.curve_path is not None:
            fields = _curve_header(self.curve_path)
            with self.curve_path.open("a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=fields or CURVE_FIELDS, extrasaction="ignore")
                if not fields:
                    writer.writeheader()
                writer.writerow(row)
        done = it + 1
        eta = (self.total_iterations - done) * (collect_time + learn_time)
        print(
            f"it {done:>5}/{self.total_iterations} | reward {row['mean_reward']:7.2f} | "
            f"ep {row['mean_episode_length_s']:5.1f} s | level {row['terrain_level']:4.2f} | "
            f"vel err {row['lin_vel_error_mps']:.2f} m/s | est {row['estimator_velocity_loss']:.3f}"
            f" | {row['steps_per_s']:6.0f} steps/s | eta {time.strftime('%H:%M:%S', time.gmtime(eta))}",  # noqa: E501
            flush=True,
        )


def _curve_header(path: Path) -> list[str]:
    """Columns of an existing learning curve (a run resumed from before a column was added
    keeps its header), or ``[]`` for a new one."""
    if not path.exists() or path.stat().st_size == 0:
        return []
    with path.open(newline="") as f:
        return next(csv.reader(f), [])


def truncate_curve(path: Path, next_iteration: int) -> None:
    """Drop the learning-curve rows of iterations >= ``next_iteration`` (kept: header and the
    rows up to the checkpoint a run resumes from) and torn rows (a kill mid-write: fewer
    fields than the header, or an iteration that is no number)."""
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    width = len(rows[0]) if rows else 0
    kept = rows[:1] + [
        r for r in rows[1:] if len(r) == width and r[0].isdigit() and int(r[0]) < next_iteration
    ]
    if len(kept) < len(rows):
        tmp = path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            csv.writer(f).writerows(kept)
        os.replace(tmp, path)


def _mean(values) -> float:
    return statistics.mean(values) if len(values) else float("nan")


def _mean_extras(ep_extras: list[dict]) -> dict[str, float]:
    sums: dict[str, list[float]] = {}
    for info in ep_extras:
        for key, value in info.items():
            sums.setdefault(key, []).append(float(torch.as_tensor(value, dtype=torch.float).mean()))
    return {k: statistics.mean(v) for k, v in sums.items()}


class PRPNRunner(OnPolicyRunner):
    """OnPolicyRunner + full checkpoints (:meth:`save`, :meth:`load`) and :class:`CompactLogger`."""

    def __init__(
        self,
        env,
        train_cfg: dict,
        log_dir: str | None,
        device: str = "cpu",
        metadata: dict | None = None,
    ) -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        logger = CompactLogger(
            log_dir=log_dir,
            cfg=self.cfg,
            env_cfg=env.cfg,
            num_envs=env.num_envs,
            is_distributed=False,
            gpu_world_size=1,
            gpu_global_rank=0,
            device=device,
        )
        logger.git_status_repos = []
        logger.control_dt = env.dt
        logger.curve_path = Path(log_dir) / "learning_curve.csv" if log_dir else None
        self.logger = logger
        self.metadata = metadata or {}
        self.continued: dict | None = None
        """Set by :meth:`load` from a policy-only checkpoint: what restarted."""
        self._restarted = False  # every episode restarted by load: the next learn staggers

    def layout(self) -> dict[str, int]:
        """Sizes the checkpoint must agree with: observation groups and actions."""
        obs = self.env.get_observations()
        sizes = {f"obs/{k}": int(v.shape[-1]) for k, v in obs.items()}
        sizes["actions"] = int(self.env.num_actions)
        return sizes

    def learn_until(self, total_iterations: int) -> None:
        """Train until ``total_iterations`` iterations are done (continuing a resumed run)."""
        self.logger.total_iterations = total_iterations
        remaining = total_iterations - self.current_learning_iteration
        if remaining > 0:
            # a fresh run (or one whose episodes all restarted) staggers the episodes so that
            # time-outs do not all fall together
            stagger = self.current_learning_iteration == 0 or self._restarted
            self._restarted = False  # once: a later chunk of the same run goes on as it is
            self.learn(remaining, init_at_random_ep_len=stagger)

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        super().learn(num_learning_iterations, init_at_random_ep_len)
        self.current_learning_iteration += 1  # rsl-rl leaves it at the last finished iteration

    def save(self, path: str, infos: dict | None = None) -> None:
        state = self.alg.save()
        state["iter"] = self.current_learning_iteration
        state["infos"] = infos
        state["layout"] = self.layout()
        state["metadata"] = self.metadata
        state["env_state"] = self.env.state_dict()
        state["torch_rng"] = torch.get_rng_state()
        log = self.logger
        state["logger"] = {
            "tot_timesteps": log.tot_timesteps,
            "tot_time": log.tot_time,
            # the episode statistics a resumed run goes on averaging (rsl-rl's Logger)
            "rewbuffer": list(log.rewbuffer),
            "lenbuffer": list(log.lenbuffer),
            "cur_reward_sum": log.cur_reward_sum.clone(),
            "cur_episode_length": log.cur_episode_length.clone(),
        }
        tmp = f"{path}.tmp"
        torch.save(state, tmp)
        os.replace(tmp, path)

    def load(
        self,
        path: str,
        load_cfg: dict | None = None,
        strict: bool = True,
        map_location: str | None = None,
        restore_env: bool = True,
    ) -> dict:
        """Load a checkpoint; the next iteration continues after the saved one."""
        try:
            # tensors onto this runner's device (a run trained on a GPU loads on a CPU too)
            state = torch.load(path, weights_only=False, map_location=map_location or self.device)
        except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
            raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc
        check_layout(state.get("layout", {}), self.layout(), path)
        saved_variant = state.get("metadata", {}).get("variant")
        variant = self.metadata.get("variant")
        if saved_variant and variant and saved_variant != variant:
            raise CheckpointError(
                f"checkpoint {path} is of variant {saved_variant!r}, this run is {variant!r}"
            )
        try:
            self.alg.load(state, load_cfg, strict)
        except RuntimeError as exc:  # state_dict size mismatches
            raise CheckpointError(f"checkpoint {path} does not match the model: {exc}") from exc
        self.current_learning_iteration = state["iter"] + 1
        if restore_env and self.logger.curve_path is not None:
            # a resume: rows logged after the checkpoint belong to the lost continuation
            truncate_curve(self.logger.curve_path, self.current_learning_iteration)
        self.continued = None
        if restore_env and "env_state" not in state:
            self.continued = self._continue_without_env(state, path)
        self._restarted = self.continued is not None
        if restore_env and "env_state" in state:
            self.env.load_state_dict(state["env_state"])
        if restore_env and "torch_rng" in state:
            torch.set_rng_state(state["torch_rng"])
        if restore_env and "logger" in state:
            saved, log = state["logger"], self.logger
            log.tot_timesteps = saved["tot_timesteps"]
            log.tot_time = saved["tot_time"]
            if "rewbuffer" in saved:  # checkpoints before 2026-12-17 lack the episode statistics
                log.rewbuffer.extend(saved["rewbuffer"])
                log.lenbuffer.extend(saved["lenbuffer"])
                if self.continued is None:  # the sums of episodes that go on
                    log.cur_reward_sum.copy_(saved["cur_reward_sum"])
                    log.cur_episode_length.copy_(saved["cur_episode_length"])
        return state.get("infos")

    def _continue_without_env(self, state: dict, path: str) -> dict:
        """Continue from a policy-only checkpoint (:func:`strip_checkpoint`): the networks,
        optimizer, iteration count, torch RNG and logger totals are the checkpoint's, the
        environment restarts every episode (staggered, as a fresh run's) and takes the saved
        curricula (terrain level and column per environment, command progress) where the
        checkpoint holds them. Not bit-identical to the uninterrupted run; returns what was
        restarted (recorded in ``run.json``)."""
        curricula = state.get("curricula")
        kept = curricula is not None and getattr(self.env, "grid", None) is not None
        if curricula is not None and "rng" in curricula:
            self.env.rng.bit_generator.state = curricula["rng"]
        if kept:
            try:
                self.env.load_curriculum_state(curricula)
            except (ValueError, KeyError) as exc:
                raise CheckpointError(f"curricula of {path} do not fit: {exc}") from exc
        warnings.warn(
            f"{path} is a policy-only checkpoint (no environment state): training continues "
            f"from its networks and optimizer at iteration {state['iter'] + 1} with every "
            f"episode restarted and the curricula {'kept' if kept else 'restarted'}; not "
            "bit-identical to an uninterrupted run",
            RuntimeWarning,
            stacklevel=3,
        )
        return {
            "iteration": int(state["iter"]) + 1,
            "checkpoint": str(path),
            "environment": "restarted",
            "curricula": "kept" if kept else "restarted",
        }


def same_grid_layout(a: str, b: str) -> bool:
    """Whether training terrains ``a`` and ``b`` are grids of the same layout: levels, columns
    and column types equal (their tiles may differ, e.g. in stair flight lengths)."""
    if a not in TERRAIN_MIXES or b not in TERRAIN_MIXES:
        return False
    ca, cb = grid_config(a), grid_config(b)
    return (ca.num_levels, ca.num_cols) == (cb.num_levels, cb.num_cols) and np.array_equal(
        column_types(ca.proportions, ca.num_cols), column_types(cb.proportions, cb.num_cols)
    )


def _same_tiles(env_state: dict, env) -> bool:
    """Whether a saved environment state stood on ``env``'s very tiles: the same terrain seed
    (states saved before the seed was recorded: the same per-environment model shapes, i.e.
    box pools, the best evidence they hold)."""
    seed = env_state.get("terrain_seed")
    if seed is not None:
        return seed == env.cfg.seed
    models = env_state.get("models", {})
    return all(
        values.shape[1:] == getattr(env.sim.models[0], f).shape for f, values in models.items()
    )


def load_env_state(runner: PRPNRunner, path: str | Path) -> None:
    """Put checkpoint ``path``'s environment state (terrain levels, command curriculum, episode
    progress, randomized models, simulator state) into ``runner``'s environment: a fine-tune
    then starts where the checkpoint's policy was trained instead of restarting the curricula.
    The checkpoint must be of the same number of environments and terrain, or of another
    terrain grid of the same layout (:func:`same_grid_layout`) or another seed of the same
    grid (other tiles): then it hands over its curricula alone
    (:meth:`Go2WEnv.load_curriculum_state`)."""
    state = torch.load(path, weights_only=False)
    if "env_state" not in state:
        raise CheckpointError(f"checkpoint {path} holds no environment state (stripped)")
    saved, ours = state.get("metadata", {}).get("terrain"), runner.metadata.get("terrain")
    if saved and ours and (saved != ours or not _same_tiles(state["env_state"], runner.env)):
        if saved != ours and not same_grid_layout(saved, ours):
            raise CheckpointError(
                f"checkpoint {path} was trained on terrain {saved!r}, not {ours!r}"
            )
        try:
            runner.env.load_curriculum_state(state["env_state"])
        except (ValueError, KeyError) as exc:
            raise CheckpointError(f"curricula of {path} do not fit: {exc}") from exc
        seed = state["env_state"].get("terrain_seed")
        print(
            f"curricula of {path} (terrain {saved!r}, seed {seed}) taken onto {ours!r}, seed "
            f"{runner.env.cfg.seed}: other tiles, every robot restarted",
            flush=True,
        )
        return
    try:
        runner.env.load_state_dict(state["env_state"])
    except (ValueError, KeyError) as exc:
        raise CheckpointError(f"environment state of {path} does not fit: {exc}") from exc


def curricula_of(env_state: dict) -> dict:
    """The curricula of an environment state (:meth:`Go2WEnv.state_dict`): terrain level and
    column per environment, the command curriculum's progress and the environment's RNG
    state, a few kB, in the form :meth:`Go2WEnv.load_curriculum_state` takes."""
    return {
        "num_envs": env_state["num_envs"],
        "terrain_seed": env_state.get("terrain_seed"),
        "buffers": {k: env_state["buffers"][k] for k in ("terrain_level", "terrain_col")},
        "command_progress": env_state["command_progress"],
        "rng": env_state["rng"],  # the environment's draws go on, not from its seed again
    }


def strip_checkpoint(path: str | Path, out: str | Path) -> Path:
    """Write a copy of checkpoint ``path`` without the environment state (3.1 MB instead of
    12.8 MB for 256 environments), its curricula kept (:func:`curricula_of`): enough to
    continue the run from it (the episodes restarted: :meth:`PRPNRunner.load`; not
    bit-identical) or to start another with ``--init-from``."""
    state = torch.load(path, weights_only=False, map_location="cpu")  # portable: CPU tensors
    env_state = state.pop("env_state", None)
    if env_state is not None:
        state["curricula"] = curricula_of(env_state)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, out)
    return out


def check_layout(saved: dict[str, int], current: dict[str, int], path: str) -> None:
    """Raise :class:`CheckpointError` listing every size that differs."""
    keys = sorted(set(saved) | set(current))
    diffs = [
        f"{k}: checkpoint {saved.get(k)} vs environment {current.get(k)}"
        for k in keys
        if saved.get(k) != current.get(k)
    ]
    if diffs:
        raise CheckpointError(
            f"checkpoint {path} was trained on another observation layout; sizes differ: "
            + "; ".join(diffs)
        )


def checkpoint_iteration(path: str | Path) -> int | None:
    """The iteration of a checkpoint file ``model_<iteration>.pt`` (None for another name)."""
    m = re.fullmatch(r"model_(\d+)\.pt", Path(path).name)
    return int(m.group(1)) if m else None


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The checkpoint with the highest iteration in ``run_dir``."""
    run_dir = Path(run_dir)
    found = []
    for p in run_dir.glob("model_*.pt"):
        it = checkpoint_iteration(p)
        if it is not None:
            found.append((it, p))
    if not found:
        raise CheckpointError(f"no checkpoint (model_<iteration>.pt) in {run_dir}")
    return max(found)[1]
