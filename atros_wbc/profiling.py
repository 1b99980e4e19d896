"""Wall-time profile of named code sections, off unless a :class:`Profile` is active.

Code marks its sections with ``with section("name"):``; a method of an object built elsewhere
(a third-party class, a module outside the change) is timed by wrapping it on that instance at
runtime (:func:`wrap_method`). While no profile is active (the default) :func:`section` returns
one shared object whose ``__enter__`` and ``__exit__`` do nothing: a function call and two method
calls per marker, no clock read, no state touched, so a marked run computes exactly what an
unmarked one does.

While a profile is active (:func:`profiling`), each section's *exclusive* wall time is summed
under its name: the time inside it less the time inside the sections nested in it, so a
section nested in another is never counted twice, and the exclusive times of the sections
entered inside a measured block add up to at most the block's wall time (the rest, code outside
every section, is :func:`shares`' ``"other"``). A name may occur at several places and nest in
itself; its times add. One thread: sections are entered and left by the thread that activated
the profile (native worker threads, e.g. ``mujoco.rollout``'s, are timed by the Python call
that waits for them).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


class _Off:
    """The marker of every section while no profile is active: does nothing."""

    __slots__ = ()

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


_OFF = _Off()


class Profile:
    """Exclusive wall time [s] (:attr:`seconds`) and entry count (:attr:`calls`) per section
    name, summed while the profile is active."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.clock = clock
        self._open: list[_Section] = []  # the sections entered and not yet left, innermost last

    def reset(self) -> None:
        """Forget every time and count (sections still open keep timing from their entry)."""
        self.seconds.clear()
        self.calls.clear()


class _Section:
    """One entry of a section into an active profile."""

    __slots__ = ("children", "name", "profile", "start")

    def __init__(self, profile: Profile, name: str) -> None:
        self.profile = profile
        self.name = name
        self.children = 0.0  # s spent in the sections nested in this entry
        self.start = 0.0

    def __enter__(self) -> None:
        self.profile._open.append(self)
        self.start = self.profile.clock()

    def __exit__(self, *exc: object) -> None:
        profile = self.profile
        elapsed = profile.clock() - self.start
        profile._open.pop()
        name = self.name
        profile.seconds[name] = profile.seconds.get(name, 0.0) + (elapsed - self.children)
        profile.calls[name] = profile.calls.get(name, 0) + 1
        if profile._open:
            profile._open[-1].children += elapsed


_active: Profile | None = None


def section(name: str) -> _Off | _Section:
    """A context manager that times its block as section ``name`` into the active profile; a
    shared no-op while none is active."""
    profile = _active
    if profile is None:
        return _OFF
    return _Section(profile, name)


def active() -> Profile | None:
    """The profile being collected, or None."""
    return _active


@contextmanager
def profiling(profile: Profile | None = None) -> Iterator[Profile]:
    """Collect ``profile`` (a new one by default) for the duration of the block; one profile
    at a time (``RuntimeError`` if one is active already)."""
    global _active
    if _active is not None:
        raise RuntimeError("a profile is already being collected")
    profile = Profile() if profile is None else profile
    _active = profile
    try:
        yield profile
    finally:
        _active = None


def timed(func: Callable[..., Any], name: str) -> Callable[..., Any]:
    """``func`` with every call timed as section ``name`` (a no-op wrapper while no profile
    is active)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with section(name):
            return func(*args, **kwargs)

    return wrapper


def wrap_method(obj: object, attr: str, name: str) -> Callable[[], None]:
    """Time every call of ``obj.attr`` (a bound method or any callable attribute) as section
    ``name``, by setting the wrapper on the instance ``obj`` (its class and other instances are
    untouched). Returns the function that undoes it."""
    had_own = attr in vars(obj)
    original = getattr(obj, attr)
    setattr(obj, attr, timed(original, name))

    def undo() -> None:
        if had_own:
            setattr(obj, attr, original)
        else:
            delattr(obj, attr)

    return undo


def shares(seconds: dict[str, float], total_s: float) -> dict[str, tuple[float, float]]:
    """``name -> (seconds, share of total_s)`` for the sections of ``seconds`` (exclusive times
    [s] measured inside a block of wall time ``total_s`` [s]) and ``"other"``: the block's time
    outside every section, ``total_s`` less their sum. The shares add up to 1 (to rounding)."""
    if not total_s > 0.0:
        raise ValueError(f"total_s must be positive, got {total_s}")
    if "other" in seconds:
        raise ValueError('"other" is the time outside every section; no section may be named so')
    rows = {name: (value, value / total_s) for name, value in seconds.items()}
    other = total_s - sum(seconds.values())
    rows["other"] = (other, other / total_s)
    return rows


__all__ = ["Profile", "active", "profiling", "section", "shares", "timed", "wrap_method"]
