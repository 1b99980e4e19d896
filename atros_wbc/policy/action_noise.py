"""Action noise std [action units] given for every action or per action group.

``ActionStd`` is a number (every action) or a mapping of :data:`ACTION_GROUPS` names
(``front_legs``, ``rear_legs``, ``wheels``) to numbers (the actions of the groups named; the
others unchanged, or noise-free where a vector is built). Used by the training's initial noise
(``train(action_std=...)``) and by the evaluation's deadlock probe (``evaluate_policy(
action_noise=...)``).
"""

from __future__ import annotations

import math

import numpy as np

from atros_wbc.robot.constants import ACTION_GROUPS, NUM_JOINTS

ActionStd = float | dict[str, float]


def check_action_std(std: ActionStd, name: str = "action_std", allow_zero: bool = False) -> None:
    """``ValueError`` naming ``name`` unless ``std`` is a finite number > 0 (``>= 0`` with
    ``allow_zero``) or a non-empty mapping of :data:`ACTION_GROUPS` names to such numbers."""
    grouped = isinstance(std, dict)
    unknown = sorted(set(std) - set(ACTION_GROUPS)) if grouped else []
    if grouped and (unknown or not std):
        valid = ", ".join(ACTION_GROUPS)
        raise ValueError(f"{name} groups must be among {valid}, got {unknown}")
    bound = ">= 0" if allow_zero else "> 0"
    for value in std.values() if grouped else [std]:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
            raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")


def named_actions(std: ActionStd) -> list[int]:
    """Action indices (model order) that ``std`` sets: all of them for a number, the named
    groups' for a mapping."""
    if not isinstance(std, dict):
        return list(range(NUM_JOINTS))
    return sorted(i for group in std for i in ACTION_GROUPS[group])


def action_std_vector(std: ActionStd) -> np.ndarray:
    """``(16,)`` std per action (model order): ``std`` everywhere, or each named group's value
    on its actions and 0 on the others."""
    if not isinstance(std, dict):
        return np.full(NUM_JOINTS, float(std))
    vector = np.zeros(NUM_JOINTS)
    for group, value in std.items():
        vector[list(ACTION_GROUPS[group])] = value
    return vector
