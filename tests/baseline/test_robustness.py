"""The whole-body controller's robustness cases: the policy's flat cases are their one source."""

from __future__ import annotations

import pytest

from atros_wbc.baseline import robustness
from atros_wbc.policy.evaluate import ROBUSTNESS_CASES


def test_flat_cases_are_the_policys_with_their_ranges_held():
    assert list(robustness.FLAT_CASES) == list(ROBUSTNESS_CASES)
    assert robustness.FLAT_CASES["latency 20 ms"] == {"delay_steps": 4}
    assert robustness.FLAT_CASES["motor strength 0.8"] == {"motor_strength": 0.8}
    pushes = "pushes 0.5 m/s every 4 s"
    assert robustness.FLAT_CASES[pushes] == ROBUSTNESS_CASES[pushes]  # plain values stay
    with pytest.raises(ValueError, match="is a range"):
        robustness._held({"friction": (0.4, 0.6)})


def test_an_unknown_case_is_one_line_and_exit_2(capsys):
    assert robustness.main(["--scenario", "flat", "--cases", "ice"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown case 'ice'" in err[0] and "latency 20 ms" in err[0]
