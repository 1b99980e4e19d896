"""The ``policy.json`` contract: one JSON Schema (``policy.schema.json``, beside this file) and
the checks a schema cannot state (term sizes, finite numbers, rates). Export validates what it
writes; every loader (the runtime, the batched evaluation, deployment) validates what it reads,
so a bad file is one :class:`PolicyLoadError` line before anything moves.

Nothing here reads the training code: an independent runner needs the schema file and
``docs/policy.md`` only.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import jsonschema
import numpy as np

SCHEMA_PATH = Path(__file__).with_name("policy.schema.json")
"""The JSON Schema (draft 2020-12) of ``policy.json``."""

FORMAT_VERSION = 2
"""``format_version`` this package writes and reads."""

TERM_DIMS: dict[str, int] = {
    "command": 3,
    "base_ang_vel": 3,
    "projected_gravity": 3,
    "joint_pos": 16,
    "joint_vel": 16,
    "last_action": 16,
}
"""Size of each observation term the runtime knows how to build."""

JOINT_ARRAYS: tuple[tuple[str, str], ...] = (
    ("action", "scale"),
    ("action", "default_joint_pos"),
    ("motor", "kp"),
    ("motor", "kd"),
    ("motor", "torque_limit"),
    ("observation", "joint_pos_offset"),
    ("initial_state", "joint_pos"),
)
"""The per-joint number arrays of ``policy.json`` (one entry per ``joint_names`` entry)."""


class PolicyLoadError(RuntimeError):
    """Missing or inconsistent exported policy files."""


@functools.cache
def schema() -> dict:
    """The parsed JSON Schema."""
    return json.loads(SCHEMA_PATH.read_text())


def read_metadata(path: str | Path) -> dict:
    """``policy.json`` at ``path``, parsed and validated (:func:`validate_metadata`)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyLoadError(f"policy file not found: {path}")
    try:
        metadata = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyLoadError(f"{path} is not valid JSON: {exc}") from None
    validate_metadata(metadata, str(path))
    return metadata


def wheels_braked(metadata: dict) -> bool:
    """Whether a policy was trained with its wheels braked (the ``legged`` variant): its
    velocity-target joints (the wheels) are ``action.ignored``, held at 0 rad/s. Every
    evaluation of such a policy brakes them too."""
    action = metadata["action"]
    velocity = np.asarray(action["velocity_target"], dtype=bool)
    return bool(np.any(velocity & np.asarray(action["ignored"], dtype=bool)))


def validate_metadata(metadata: object, source: str = "policy.json") -> None:
    """Raise :class:`PolicyLoadError` (one line naming ``source`` and the field) unless
    ``metadata`` follows the schema and: the observation terms are the known ones with their
    sizes and add up to ``observation.dim``; every per-joint number is finite, gains and limits
    are not negative and legs with a position target have ``kp > 0``; ``control_dt`` is a whole
    number of ``physics_dt``; the format is :data:`FORMAT_VERSION`."""
    if isinstance(metadata, dict) and metadata.get("format_version") != FORMAT_VERSION:
        found = metadata.get("format_version")
        raise PolicyLoadError(
            f"{source}: format_version {found!r}, this runtime reads {FORMAT_VERSION}: "
            "export the policy again (experiments/export.py)"
        )
    validator = jsonschema.Draft202012Validator(schema())
    error = jsonschema.exceptions.best_match(validator.iter_errors(metadata))
    if error is not None:
        where = error.json_path.removeprefix("$.") if error.json_path != "$" else "top level"
        if error.validator in ("minItems", "maxItems"):
            message = f"has {len(error.instance)} entries, expected {error.validator_value}"
        else:
            message = error.message if len(error.message) <= 160 else error.message[:157] + "..."
        raise PolicyLoadError(f"{source}: {where}: {message}")
    obs = metadata["observation"]
    for term in obs["terms"]:
        if term["dim"] != TERM_DIMS[term["name"]]:
            raise PolicyLoadError(
                f"{source}: observation term {term['name']} has dim {term['dim']}, "
                f"expected {TERM_DIMS[term['name']]}"
            )
    total = sum(t["dim"] for t in obs["terms"])
    if total != obs["dim"]:
        raise PolicyLoadError(
            f"{source}: observation terms add up to {total}, dim says {obs['dim']}"
        )
    for group, key in JOINT_ARRAYS:
        values = np.asarray(metadata[group][key], dtype=float)
        if not np.all(np.isfinite(values)):
            raise PolicyLoadError(f"{source}: {group}.{key} is not finite")
        if group == "motor" and np.any(values < 0.0):
            raise PolicyLoadError(f"{source}: {group}.{key} has negative entries")
    position = ~np.asarray(metadata["action"]["velocity_target"], dtype=bool)
    moving = position & ~np.asarray(metadata["action"]["ignored"], dtype=bool)
    if np.any(np.asarray(metadata["motor"]["kp"], dtype=float)[moving] <= 0.0):
        raise PolicyLoadError(f"{source}: motor.kp must be > 0 on joints with a position target")
    numbers = [metadata["control_dt"], metadata["physics_dt"], metadata["motor"]["rate_hz"]]
    numbers += [v for r in metadata["command"]["ranges"] for v in r]
    if not all(math.isfinite(v) for v in numbers):
        raise PolicyLoadError(f"{source}: control_dt, physics_dt, rates and ranges must be finite")
    ratio = metadata["control_dt"] / metadata["physics_dt"]
    if abs(ratio - round(ratio)) > 1e-9:
        raise PolicyLoadError(f"{source}: control_dt is not a whole number of physics_dt")
    for lo, hi in metadata["command"]["ranges"]:
        if lo > hi:
            raise PolicyLoadError(f"{source}: command.ranges has a range [{lo}, {hi}]")


def schema_paths(node: dict | None = None, prefix: tuple[str, ...] = ()) -> set[tuple[str, ...]]:
    """Every object key path the schema names (``("motor", "kp")``; the keys of an array's
    object items continue the array's path: ``("observation", "terms", "dim")``), for tests."""
    node = schema() if node is None else node
    paths: set[tuple[str, ...]] = set()
    for key, sub in node.get("properties", {}).items():
        path = (*prefix, key)
        paths.add(path)
        if isinstance(sub, dict):
            paths |= schema_paths(sub, path)
            if isinstance(sub.get("items"), dict):
                paths |= schema_paths(sub["items"], path)
    return paths
