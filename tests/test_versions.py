"""The installed physics is the pinned set, and the pins agree with constraints.txt."""

from __future__ import annotations

import re

from atros_wbc import versions
from atros_wbc.robot.constants import ASSETS_DIR

CONSTRAINTS = ASSETS_DIR.parent / "constraints.txt"


def test_the_installed_physics_is_the_pinned_set():
    """Fails with one line per package naming the installed and the pinned version."""
    pins = versions.pinned_physics()
    assert set(pins) == set(versions.PHYSICS), pins
    mismatches = versions.physics_mismatches()
    assert not mismatches, "\n".join(mismatches)


def test_constraints_file_pins_the_same_physics_as_the_package():
    text = CONSTRAINTS.read_text()
    pinned = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)$", text, flags=re.MULTILINE))
    pinned = {name.lower(): version for name, version in pinned.items()}
    for name, version in versions.pinned_physics().items():
        assert pinned.get(name) == version, (
            f"constraints.txt: {name} {pinned.get(name)}, not {version}"
        )
    assert "torch" in pinned, "constraints.txt pins torch (setup.sh installs it first)"


def test_a_mismatch_names_both_versions(monkeypatch):
    monkeypatch.setattr(versions, "installed", lambda name: {"mujoco": "4.2.0"}.get(name))
    lines = versions.physics_mismatches()
    want = versions.pinned_physics()["mujoco"]
    assert lines == [f"mujoco 4.2.0 is installed; the pinned set has {want}"]


def test_stack_versions_and_their_differences():
    running = versions.stack_versions()
    assert set(versions.MEASURED_WITH) <= set(running)
    assert running["mujoco"] == versions.pinned_physics()["mujoco"]
    assert versions.version_differences(running, running) == []
    older = {**running, "mujoco": "4.0.1"}
    assert versions.version_differences(older, running) == [
        f"mujoco 4.0.1 (measured) vs {running['mujoco']} (running)"
    ]
