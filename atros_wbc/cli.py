"""The command-line scripts' one argument-validation path.

:class:`ArgumentParser` reports any bad argument as one line, ``error: <prog>: <problem>``, and
exits with code 2 (argparse alone prints its usage too); the ``type=`` functions below check
numbers the same way in every script: finite, and positive or non-negative where a count, a
duration or a speed must be.
"""

from __future__ import annotations

import argparse
import json
import math
import sys


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"error: {self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def _number(text: str, kind: type) -> float | int:
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def action_std_type(allow_zero: bool = False):
    """A ``type=`` for a noise std [action units]: a number, or a JSON object of action
    groups (``atros_wbc.robot.constants.ACTION_GROUPS``) to numbers; each finite and > 0
    (``>= 0`` with ``allow_zero``)."""
    from atros_wbc.policy.action_noise import check_action_std
    from atros_wbc.robot.constants import ACTION_GROUPS

    def parse(text: str) -> float | dict[str, float]:
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = None
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = float(value)
        elif not isinstance(value, dict):
            groups = ", ".join(ACTION_GROUPS)
            raise argparse.ArgumentTypeError(
                f"{text!r} is neither a number nor a JSON object of action groups ({groups})"
            )
        try:
            check_action_std(value, "the std", allow_zero)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
        return value

    return parse


def finite_float(text: str) -> float:
    """A finite number."""
    return float(_number(text, float))


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a speed, a distance, a rate)."""
    value = finite_float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = finite_float(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"{text} must be >= 0")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (a count)."""
    value = int(_number(text, int))
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be at least 1")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (a seed, an index)."""
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} must be >= 0")
    return value
