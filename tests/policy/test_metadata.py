"""The policy.json contract: the schema covers every field a loader reads, every shipped
policy and every export follows it, and docs/policy.md describes every field."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from atros_wbc.policy import metadata as M
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.robot import constants as C
from tests.conftest import standing_state

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted((ROOT / "assets" / "policies").glob("*/policy.json"))


class Recording(dict):
    """A dict that records the key paths read from it (nested dicts and lists of dicts too)."""

    def __init__(self, data: dict, log: set, prefix: tuple = ()) -> None:
        super().__init__(data)
        self._log, self._prefix = log, prefix

    def _wrap(self, key, value):
        path = (*self._prefix, key)
        self._log.add(path)
        if isinstance(value, dict):
            return Recording(value, self._log, path)
        if isinstance(value, list) and value and isinstance(value[0], dict):
            return [Recording(v, self._log, path) for v in value]
        return value

    def __getitem__(self, key):
        return self._wrap(key, super().__getitem__(key))

    def get(self, key, default=None):
        return self._wrap(key, super().get(key, default))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.parent.name)
def test_every_field_the_runtime_reads_is_in_the_schema(path, monkeypatch):
    log: set = set()
    real = M.read_metadata

    def recorded(meta_path):
        return Recording(real(meta_path), log)

    monkeypatch.setattr("atros_wbc.policy.runtime.read_metadata", recorded)
    runtime = PolicyRuntime(path.parent)
    for _ in range(3):
        runtime.act(standing_state(), np.array([0.5, 0.0, 0.0]))
    known = M.schema_paths()
    assert log, "the runtime read nothing through the recorder"
    assert log - known == set()
    assert ("observation", "terms", "dim") in log


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.parent.name)
def test_the_shipped_policies_follow_the_schema_and_state_their_world(path):
    meta = M.read_metadata(path)  # raises on any violation
    assert meta["format_version"] == M.FORMAT_VERSION
    ranges = np.asarray(meta["command"]["ranges"])
    assert ranges.shape == (3, 2) and np.all(ranges[:, 0] < 0) and np.all(ranges[:, 1] > 0)
    assert meta["motor"]["rate_hz"] == pytest.approx(1.0 / meta["physics_dt"])
    assert meta["motor"]["delay_s"] == pytest.approx([0.0, 0.02])
    assert meta["world"]["wheel_frictionloss_Nm"] > 0.0
    braked = meta["variant"] == "legged"
    assert meta["action"]["ignored"] == [braked and bool(w) for w in C.WHEEL_MASK]


def test_every_schema_field_is_described_in_docs_policy_md():
    """An independent runner is written from the schema and docs/policy.md: each field has a
    line there (its name in backticks)."""
    doc = (ROOT / "docs" / "policy.md").read_text()
    section = doc[doc.index("## policy.json") :]
    missing = [
        ".".join(p)
        for p in sorted(M.schema_paths())
        if not re.search(rf"`{re.escape(p[-1])}`", section)
    ]
    assert missing == []


def test_an_export_writes_what_the_schema_accepts(tmp_path):
    from atros_wbc.policy.export import policy_metadata
    from atros_wbc.sim.config import EnvConfig

    meta = {**policy_metadata(EnvConfig(wheels_braked=True), "legged"), "onnx_sha256": "0" * 64}
    M.validate_metadata(meta)
    assert meta["motor"]["kd"][3] == 5.0 and meta["action"]["ignored"][3]
    json.dumps(meta)  # plain JSON
    with pytest.raises(M.PolicyLoadError, match="onnx_sha256"):
        M.validate_metadata({**meta, "onnx_sha256": "not-a-digest"})
