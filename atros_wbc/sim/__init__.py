"""MuJoCo simulation of the Go2W: scenes, terrains, scenarios, batched stepping and the VecEnv."""

from __future__ import annotations

from typing import Any

from atros_wbc.sim.config import EnvConfig, with_overrides
from atros_wbc.sim.scene import add_flat_ground, add_heightfield, flat_scene


def make_env(
    num_envs: int = 1024,
    terrain: str = "curriculum",
    seed: int = 0,
    device: str = "cpu",
    backend: str = "native",
    **overrides: Any,
):
    """Create the batched Go2W environment (an rsl-rl-lib ``VecEnv``).

    ``terrain``: ``"curriculum"`` (the difficulty grid of all types), ``"flat"`` (a plane, the
    fastest), or one terrain type (a grid of that type only). ``overrides``: any
    :class:`~atros_wbc.sim.config.EnvConfig` field, e.g. ``scenario="stairs"``,
    ``episode_length_s=10``, ``rewards={"weights": {"energy_legs": 0.0}}``.

    ``backend``: ``"native"`` (``mujoco.rollout`` on the CPU threads, the default) or
    ``"warp"`` (MuJoCo Warp, the optional ``warp`` extra; ``device`` is then the Warp device,
    ``"cuda:0"`` or ``"cpu"``, and the torch device of the returned tensors). Both give the
    same observation groups, rewards, resets, randomization and curriculum
    (``docs/simulator.md``, "Backends").
    """
    from atros_wbc.sim.env import Go2WEnv

    base = {"num_envs": num_envs, "terrain": terrain, "seed": seed}
    cfg = with_overrides(EnvConfig(), {**base, **overrides})
    return Go2WEnv(cfg, device=device, backend=backend)


__all__ = ["EnvConfig", "add_flat_ground", "add_heightfield", "flat_scene", "make_env"]
