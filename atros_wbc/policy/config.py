"""Training configuration: the three variants and the rsl-rl-lib runner configuration.

Networks are sized for a 2-core CPU (the PPO update must not dominate the environment);
``--large`` style overrides are plain dict edits of :func:`train_config`'s output.
"""

from __future__ import annotations

import copy
from typing import Any

VARIANTS: tuple[str, ...] = ("hybrid", "legged", "no-energy")


LEGGED_STEPPING_WEIGHTS: dict[str, float] = {
    "feet_air_time": 0.5,
    "trot_contact": 0.5,
    "stance_slip": -0.25,
}
"""Reward weights the legged variant adds (docs/policy.md). With HIMLoco's terms alone a
braked-wheel robot stood and shuffled (0 % success after 751 iterations): ``feet_air_time``
pays each step's air time, ``trot_contact`` a trot's diagonal contact pattern, ``stance_slip``
charges sliding feet."""
LEGGED_OFF_WEIGHTS: dict[str, float] = {"needless_lift": 0.0}
"""Reward terms the legged variant turns off: with braked wheels no straight is rolled, so a
lifted wheel there is a step, not a needless one (the hybrid recipe's polish stage charges
it)."""
LEGGED_INITIAL_COMMANDS = ((-1.0, 1.0), (-0.3, 0.3), (-1.0, 1.0))
"""Initial command ranges of the legged variant (vx, vy m/s; yaw rate rad/s): walking is learned
at the speeds a Go2 trots; the command curriculum widens them."""


ENERGY_TERMS: tuple[str, ...] = (
    "energy_legs",
    "energy_wheels",
    "electrical_legs",
    "electrical_wheels",
)
"""The energy-aware reward terms (mechanical and electrical power); ``no-energy`` turns all off."""


def env_overrides(variant: str) -> dict[str, Any]:
    """Environment overrides (:func:`atros_wbc.sim.make_env` keywords) of a variant.

    ``hybrid``: ATRos, legs and wheels with the energy-aware reward. ``legged``: the wheels are
    braked at zero speed (their actions ignored): the legged-only gait used as the energy
    reference. ``no-energy``: hybrid without the energy terms.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; valid variants: {', '.join(VARIANTS)}")
    if variant == "legged":
        return {
            "wheels_braked": True,
            "rewards": {"weights": {**LEGGED_STEPPING_WEIGHTS, **LEGGED_OFF_WEIGHTS}},
            "commands": {"initial_ranges": LEGGED_INITIAL_COMMANDS},
        }
    if variant == "no-energy":
        return {"rewards": {"weights": dict.fromkeys(ENERGY_TERMS, 0.0)}}
    return {}


TRAIN_CONFIG: dict[str, Any] = {
    "num_steps_per_env": 24,
    "save_interval": 25,
    "check_for_nan": True,
    "logger": "tensorboard",
    "run_name": "",
    "obs_groups": {"actor": ["policy", "history"], "critic": ["critic"]},
    "algorithm": {
        "class_name": "atros_wbc.policy.algorithm:PRPNPPO",
        "learning_rate": 1e-3,
        "num_learning_epochs": 5,
        "num_mini_batches": 4,
        "schedule": "adaptive",
        "desired_kl": 0.01,
        "clip_param": 0.2,
        "gamma": 0.99,
        "lam": 0.95,
        "value_loss_coef": 1.0,
        "entropy_coef": 0.005,
        "max_grad_norm": 1.0,
        "use_clipped_value_loss": True,
        "estimator_learning_rate": 1e-3,
    },
    "actor": {
        "class_name": "atros_wbc.policy.prpn:PRPNActor",
        "hidden_dims": [256, 128, 64],
        "activation": "elu",
        "obs_normalization": True,
        "latent_dim": 16,
        "encoder_hidden_dims": [128, 64],
        "distribution_cfg": {
            "class_name": "GaussianDistribution",
            "init_std": 0.5,  # 16 actions: std 1 makes the smoothness penalties swamp tracking
            "std_type": "scalar",
            "learn_std": True,
        },
    },
    "critic": {
        "class_name": "MLPModel",
        "hidden_dims": [256, 128, 64],
        "activation": "elu",
        "obs_normalization": True,
    },
}


LEGGED_INIT_STD = 1.0
"""The legged variant explores with twice the action noise (legged_gym's 1.0): at 0.5 the
braked-wheel robot found no steps to reinforce."""


def train_config(variant: str = "hybrid", **overrides: Any) -> dict[str, Any]:
    """A fresh copy of :data:`TRAIN_CONFIG` for ``variant``, top-level keys replaced."""
    cfg = copy.deepcopy(TRAIN_CONFIG)
    if variant == "legged":
        cfg["actor"]["distribution_cfg"]["init_std"] = LEGGED_INIT_STD
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown training config keys {sorted(unknown)}; valid: {sorted(cfg)}")
    cfg.update(copy.deepcopy(overrides))
    return cfg
