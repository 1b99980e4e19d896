"""One motor law, stable in every path: each shipped policy rolls (or walks) the same way, at the
same speed and electrical energy, in the training simulator (the motor law inside MuJoCo's PD
actuators, 200 Hz), the evaluation's single-robot simulator (the motor law per physics step,
200 Hz) and at the deploy simulator's 1 kHz."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from atros_wbc.deploy.sim2sim import _with_command
from atros_wbc.energy.motors import DEFAULT_MOTORS
from atros_wbc.policy.runtime import PolicyRuntime
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot import constants as C
from atros_wbc.sim import make_env
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.sim.single import SingleRobotSim, run_closed_loop
from atros_wbc.sim.world import ScenarioWorld

POLICIES = C.ASSETS_DIR / "policies"
COMMAND = np.array([1.0, 0.0, 0.0])  # m/s, rad/s
DURATION_S, SETTLE_S = 4.0, 1.0  # measured over [SETTLE_S, DURATION_S]


def _single_robot(policy: str, physics_dt: float) -> tuple[float, float]:
    """(forward speed [m/s], electrical power [W]) on the evaluation's flat world."""
    world = ScenarioWorld(make_scenario("flat"))
    world.model.opt.timestep = physics_dt
    sim = SingleRobotSim(world.model, world.layout)
    sim.reset(world.initial_qpos(np.random.default_rng(0)))
    rec = TrajectoryRecorder()
    steps = round(DURATION_S / physics_dt)
    run_closed_loop(sim, PolicyRuntime(POLICIES / policy), steps, lambda s: COMMAND, rec)
    log = rec.log({"mass": world.mass})
    late = log.time >= SETTLE_S
    span = log.time[late][-1] - log.time[late][0]
    speed = np.linalg.norm(log.base_pos[late][-1, :2] - log.base_pos[late][0, :2]) / span
    power = DEFAULT_MOTORS.bus_power(log.tau[late], log.dq[late]).mean()
    return float(speed), float(power)


def _training(policy: str) -> tuple[float, float]:
    """The same in the training environment (one env, randomization and noise off)."""
    runtime = PolicyRuntime(POLICIES / policy)
    env = make_env(
        1,
        terrain="flat",
        seed=0,
        num_threads=1,
        episode_length_s=DURATION_S + 1.0,
        wheels_braked=bool(runtime.ignored.any()),
        randomization={"enabled": False},
        observations={"noise": False},
        commands={"resample_interval_s": 1e6, "curriculum": False, "standing_fraction": 0.0},
        curriculum={"enabled": False},
    )
    try:
        obs = env.get_observations()
        x, power = [], []
        for k in range(round(DURATION_S / env.dt)):
            env.commands[0] = COMMAND  # as the sim-to-sim check's rollout: held every step
            frame = _with_command(obs["policy"], env)
            history = obs["history"].numpy().astype(np.float32)
            history = history.reshape(1, runtime.history_length, -1)
            history[0, -1] = frame
            feed = {"obs": frame[None], "history": history.reshape(1, -1)}
            actions, _, _ = runtime.session.run(None, feed)
            obs, _, done, _ = env.step(torch.from_numpy(actions))
            assert not bool(done[0])
            if (k + 1) * env.dt >= SETTLE_S:
                x.append(env.state.base_pos[0, :2].copy())
                power.append(env.state.elec_power[0].sum())
        distance = np.linalg.norm(x[-1] - x[0])
        return float(distance / ((len(x) - 1) * env.dt)), float(np.mean(power[1:]))
    finally:
        env.close()


def measure(policy: str) -> dict[str, tuple[float, float]]:
    return {
        "training": _training(policy),
        "evaluation 200 Hz": _single_robot(policy, C.PHYSICS_DT),
        "deploy 1 kHz": _single_robot(policy, 0.001),
    }


SPEED_TOLERANCE_MPS = 0.05
POWER_TOLERANCE = 0.15  # relative: the runs start from different poses and gait phases


@pytest.mark.parametrize("policy", ["hybrid", "no-energy", "legged"])
def test_every_path_gives_the_same_speed_and_electrical_power(policy):
    """Measured at the commit that made the law implicit: within 0.045 m/s and 11 % of each
    other for all three policies; the legged policy's braked wheels (wheel kd 5) drew about 4x
    the power at 200 Hz when the torque was applied explicitly."""
    runs = measure(policy)
    speeds = {name: v for name, (v, _) in runs.items()}
    powers = {name: p for name, (_, p) in runs.items()}
    assert max(speeds.values()) - min(speeds.values()) < SPEED_TOLERANCE_MPS, runs
    assert max(powers.values()) / min(powers.values()) < 1.0 + POWER_TOLERANCE, runs
    assert min(speeds.values()) > 0.8  # all of them move at about the command
