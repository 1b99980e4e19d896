"""The software stack results depend on: the pinned physics and the versions that measured a
result.

The physics (:data:`PHYSICS`: MuJoCo, and MuJoCo Warp with the Warp it runs on) is pinned with
``==`` in ``pyproject.toml``, the one place that names the tested versions; everything else is
resolved from ``constraints.txt`` by ``scripts/setup.sh``. Every result file names the versions
it was measured under (:func:`stack_versions`), and :func:`physics_mismatches` says, one line per
package, where the installed physics is not the pinned set.
"""

from __future__ import annotations

import platform
import re
from importlib import metadata

DISTRIBUTION = "atros-wbc"
PHYSICS: tuple[str, ...] = ("mujoco", "mujoco-warp", "warp-lang")
"""Distributions whose version changes the simulated physics (``mujoco-warp`` and ``warp-lang``
only with the optional ``warp`` extra)."""
MEASURED_WITH: tuple[str, ...] = ("mujoco", "torch", "onnxruntime", "numpy", "rsl-rl-lib")
"""Distributions named beside every measured result (:func:`stack_versions`)."""

_PIN = re.compile(r"^\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s;,]+)")


def installed(name: str) -> str | None:
    """Installed version of distribution ``name``, or ``None`` when it is not installed (a local
    build label such as ``+cpu`` is dropped: it names the build, not the release)."""
    try:
        return metadata.version(name).split("+")[0]
    except metadata.PackageNotFoundError:
        return None


def pinned_physics() -> dict[str, str]:
    """``{distribution: version}`` of the physics pins in this package's requirements (the
    ``==`` pins of :data:`PHYSICS` in ``pyproject.toml``, extras included)."""
    pins: dict[str, str] = {}
    for requirement in metadata.requires(DISTRIBUTION) or ():
        match = _PIN.match(requirement)
        if match and match.group(1).lower() in PHYSICS:
            pins[match.group(1).lower()] = match.group(2)
    return pins


def physics_mismatches() -> list[str]:
    """One line per pinned physics package installed at another version (``mujoco`` must be
    installed; the Warp packages are optional but, when installed, must match)."""
    lines = []
    for name, want in pinned_physics().items():
        have = installed(name)
        if have is None and name != "mujoco":
            continue
        if have != want:
            have = have or "not installed"
            lines.append(f"{name} {have} is installed; the pinned set has {want}")
    return lines


def stack_versions() -> dict[str, str]:
    """Versions of :data:`MEASURED_WITH` (and MuJoCo Warp where installed) and Python: what a
    result file records as the stack that measured it."""
    names = (*MEASURED_WITH, *(n for n in PHYSICS[1:] if installed(n) is not None))
    versions = {name: installed(name) or "not installed" for name in names}
    versions["python"] = platform.python_version()
    return versions


def version_differences(recorded: dict[str, str], running: dict[str, str]) -> list[str]:
    """``"name A (recorded) vs B (running)"`` for each of :data:`MEASURED_WITH` that differs
    (Python's patch release and packages absent from ``recorded`` are not compared)."""
    return [
        f"{name} {recorded[name]} (measured) vs {running.get(name, 'not installed')} (running)"
        for name in MEASURED_WITH
        if name in recorded and recorded[name] != running.get(name, "not installed")
    ]
