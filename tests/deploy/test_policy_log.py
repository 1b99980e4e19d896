"""The deploy summary measures the policy phase only: not the stand-up, not the damping."""

from __future__ import annotations

import numpy as np

from atros_wbc.deploy.loop import DeployLoop, LoopConfig
from atros_wbc.deploy.sim import SimClock, SimRobot, SimRobotConfig
from atros_wbc.energy import summarize
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.robot import constants as C


def test_the_policy_log_ends_where_the_damping_begins():
    sim = SimRobot(SimRobotConfig(seed=3))
    config = LoopConfig(duration_s=1.0)
    policy = PolicyRuntime(C.ASSETS_DIR / "policies" / "hybrid")
    loop = DeployLoop(sim, policy, lambda t: np.array([0.5, 0.0, 0.0]), config, SimClock(sim),
                      {"mass": sim.mass})  # fmt: skip
    result = loop.run()
    assert result.reason == "completed", result.detail
    log = result.policy_log()
    assert log.time[0] >= result.policy_start
    assert log.time[-1] < result.damping_time
    assert result.damping_time - result.policy_start >= config.duration_s
    phases = result.phase[np.isin(result.tick_times, log.time)]
    assert phases.size and set(phases) == {"policy"}
    # the old window (policy start to the log's end) held the 0.5 s of damping too
    tail = result.log.slice_time(result.policy_start, result.log.time[-1])
    assert tail.time[-1] - log.time[-1] > 0.9 * config.damping_s
    assert summarize(log)["duration_s"] < config.duration_s + 0.05
