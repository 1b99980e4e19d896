"""Controllers side by side on the evaluation scenarios: the engine of ``experiments/compare.py``.

Every controller (exported policies through :class:`~atros_wbc.policy.runtime.PolicyRuntime`,
the policy behind the QP safety filter, the whole-body controller in its modes) runs the
same MuJoCo scenario in torque mode with the motor law applied at the physics rate, as the motor
drivers do, and every run is recorded in the shared trajectory-log schema.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from atros_wbc.control import Controller
from atros_wbc.robot.constants import (
    ASSETS_DIR,
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    LEG_IDS,
    WHEEL_IDS,
)
from atros_wbc.robot.model import compile_model, load_robot_spec, standing_qpos
from atros_wbc.robot.state import quat_rotate_inverse, yaw_of
from atros_wbc.sim.runs import robot_state
from atros_wbc.sim.scenarios import (
    SCENARIO_NAMES,
    START_OFFSET_RAD,
    Scenario,
    StairGeometry,
    make_scenario,
)
from atros_wbc.sim.scene import add_terrain
from atros_wbc.sim.sensors import SensorLayout, add_env_sensors
from atros_wbc.trajectory import TrajectoryLog

POLICIES_DIR = ASSETS_DIR / "policies"
CONTROLLERS: tuple[str, ...] = (
    "hybrid",
    "hybrid+safety",
    "no-energy",
    "legged",
    "wbc-drive",
    "wbc-step",
    "wbc-hybrid",
)
PRIVILEGED_TERRAIN: tuple[str, ...] = ("wbc-hybrid",)
"""Controllers given the scenario's terrain height query (``set_terrain``) before each episode:
privileged knowledge of the ground that the others do not have."""
MAX_TILT_DEG = 60.0
MIN_BASE_HEIGHT = 0.12  # m over the terrain


class EvaluationError(ValueError):
    """Bad evaluation input (unknown name, missing policy files)."""


def make_controller(name: str, policies_dir: Path = POLICIES_DIR) -> Controller:
    """A fresh controller by name (see :data:`CONTROLLERS`)."""
    if name not in CONTROLLERS:
        raise EvaluationError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    if name in ("hybrid", "hybrid+safety", "no-energy", "legged"):
        from atros_wbc.policy.runtime import PolicyLoadError, PolicyRuntime

        policy_dir = Path(policies_dir) / name.split("+")[0]
        try:
            runtime = PolicyRuntime(policy_dir)
        except PolicyLoadError as exc:
            raise EvaluationError(str(exc)) from exc
        if name != "hybrid+safety":
            return runtime
        from atros_wbc.baseline.safety import SafeActionController

        return SafeActionController(runtime)
    from atros_wbc.baseline.wbc import WbcConfig, WholeBodyController

    return WholeBodyController(WbcConfig(mode=name.split("-")[1]))


@dataclass(frozen=True)
class EpisodeResult:
    controller: str
    scenario: str
    seed: int
    success: bool  # reached the goal without a fall
    fell: bool
    duration_s: float
    log: TrajectoryLog
    interventions: int = 0  # safety-filter interventions (policy + safety only)


class ScenarioWorld:
    """A scenario's MuJoCo model (torque mode, the whole course as one height field and its
    box geoms)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        spec = load_robot_spec()
        geoms = add_terrain(spec, scenario.terrain, name="ground")
        geoms[0].rgba = [0.55, 0.62, 0.5, 1.0]
        spec.worldbody.add_light(
            pos=[0, 0, 5], dir=[0.3, 0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        )
        profile = scenario.contact_profile
        for geom in geoms:
            geom.priority = 1
            geom.friction = [float(np.mean(profile.friction)), 0.005, 0.0001]
            geom.solref = list(profile.solref)
        add_env_sensors(spec)
        self.model = compile_model(spec, "torque")
        self.layout = SensorLayout.from_model(self.model)
        self.mass = float(mujoco.mj_getTotalmass(self.model))  # the ground is on world
        wheel_dofs = FLOATING_BASE_NV + WHEEL_IDS
        self.model.dof_frictionloss[wheel_dofs] = profile.wheel_friction_loss(self.mass)

    def initial_qpos(self, rng: np.random.Generator) -> np.ndarray:
        qpos = standing_qpos(self.model)
        qpos[0:2] = self.scenario.start_xy
        yaw = self.scenario.start_yaw + rng.uniform(-START_OFFSET_RAD, START_OFFSET_RAD)
        qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        noise = rng.uniform(-START_OFFSET_RAD, START_OFFSET_RAD, len(LEG_IDS))
        qpos[7 + LEG_IDS] = DEFAULT_JOINT_POS[LEG_IDS] + noise
        qpos[2] += self.scenario.start_height + 0.005
        return qpos


def run_episode(
    controller_name: str,
    controller: Controller,
    world: ScenarioWorld,
    seed: int,
    duration: float | None = None,
    command_source: Callable[[float, float], np.ndarray] | None = None,
    on_step: Callable[[mujoco.MjData], bool] | None = None,
) -> EpisodeResult:
    """Run one episode; stops at the goal, at a fall, or after ``duration`` (scenario's).

    Hooks for interactive use (``experiments/play.py``'s viewer), both None by default:
    ``command_source(t, yaw)`` replaces the scenario's command, ``(vx [m/s], vy [m/s], yaw rate
    [rad/s])`` in the base frame from the time [s] and the base's world yaw [rad];
    ``on_step(data)`` is called after every physics step and ends the episode by returning True.
    """
    scenario, model = world.scenario, world.model
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    data.qpos[:] = world.initial_qpos(rng)
    mujoco.mj_forward(model, data)
    set_terrain = getattr(controller, "set_terrain", None)
    if set_terrain is not None:  # privileged terrain input (PRIVILEGED_TERRAIN)
        set_terrain(scenario.terrain.height_at)
    controller.reset(robot_state(model, data))
    dt = model.opt.timestep
    every = max(1, round(controller.control_dt / dt))
    steps = round((duration or scenario.duration) / dt)
    sl = world.layout
    rec = {k: [] for k in ("time", "pos", "quat", "vel", "omega", "q", "dq", "tau", "cmd", "wc")}
    fell = reached = False
    interventions = 0
    command = scenario.command(np.zeros(1))[0]
    motor = None
    for k in range(steps):
        if k % every == 0:
            if command_source is None:
                command = scenario.command(np.array([data.time]), yaw_of(data.qpos[3:7])[None])[0]
            else:
                yaw = float(yaw_of(data.qpos[3:7]))
                command = np.asarray(command_source(data.time, yaw), dtype=float)
            motor = controller.act(robot_state(model, data), command)
            report = getattr(controller, "last_report", None)
            interventions += int(bool(getattr(report, "intervened", False)))
        data.ctrl[:] = motor.torque(data.qpos[7:], data.qvel[6:])
        mujoco.mj_step(model, data)
        sens = data.sensordata
        rec["time"].append(data.time)
        rec["pos"].append(data.qpos[0:3].copy())
        rec["quat"].append(data.qpos[3:7].copy())
        rec["vel"].append(data.qvel[0:3].copy())
        rec["omega"].append(data.qvel[3:6].copy())
        rec["q"].append(data.qpos[7:].copy())
        rec["dq"].append(data.qvel[6:].copy())
        rec["tau"].append(data.actuator_force.copy())
        rec["cmd"].append(command.copy())
        rec["wc"].append(sl.wheels_touching(sens))
        if k % every == 0:
            fell = _fell(world, data, sens)
            reached = data.qpos[0] >= scenario.goal_x
            if fell or reached:
                break
        if on_step is not None and on_step(data):
            break
    log = TrajectoryLog(
        time=np.array(rec["time"]),
        base_pos=np.array(rec["pos"]),
        base_quat=np.array(rec["quat"]),
        base_lin_vel=np.array(rec["vel"]),
        base_ang_vel=np.array(rec["omega"]),
        q=np.array(rec["q"]),
        dq=np.array(rec["dq"]),
        tau=np.array(rec["tau"]),
        command=np.array(rec["cmd"]),
        wheel_contact=np.array(rec["wc"]),
        meta={
            "mass": world.mass,
            "controller": controller_name,
            "scenario": scenario.name,
            "seed": seed,
        },
    )
    return EpisodeResult(
        controller=controller_name,
        scenario=scenario.name,
        seed=seed,
        success=bool(reached and not fell),
        fell=bool(fell),
        duration_s=float(data.time),
        log=log,
        interventions=interventions,
    )


def _fell(world: ScenarioWorld, data: mujoco.MjData, sens: np.ndarray) -> bool:
    up = quat_rotate_inverse(data.qpos[3:7], np.array([0.0, 0.0, 1.0]))
    tilted = up[2] < np.cos(np.radians(MAX_TILT_DEG))
    ground = world.scenario.terrain.height_at(data.qpos[0], data.qpos[1])
    low = data.qpos[2] - ground < MIN_BASE_HEIGHT
    trunk = sens[world.layout.collision][0] > 0
    return bool(tilted or low or trunk or not np.all(np.isfinite(data.qpos)))


def evaluate(
    scenario_name: str,
    controllers: list[str],
    episodes: int,
    seed: int = 0,
    duration: float | None = None,
    speed: float | None = None,
    policies_dir: Path = POLICIES_DIR,
    progress: Callable[[str], None] | None = None,
    stairs: StairGeometry | None = None,
) -> list[EpisodeResult]:
    """All ``controllers`` x ``episodes`` seeded episodes of one scenario (``stairs``: the
    flight of a stair scenario, its default if None)."""
    if scenario_name not in SCENARIO_NAMES:
        raise EvaluationError(
            f"unknown terrain {scenario_name!r}; valid: {', '.join(SCENARIO_NAMES)}"
        )
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise EvaluationError(f"unknown controller {unknown[0]!r}; valid: {', '.join(CONTROLLERS)}")
    instances = {name: make_controller(name, policies_dir) for name in controllers}
    results = []
    worlds: dict[int, ScenarioWorld] = {}
    for episode in range(episodes):
        episode_seed = seed + episode
        try:
            scenario = make_scenario(scenario_name, seed=episode_seed, speed=speed, stairs=stairs)
        except ValueError as exc:
            raise EvaluationError(str(exc)) from exc
        key = episode_seed if scenario_name == "grass" else 0  # only grass varies by seed
        if key not in worlds:
            worlds[key] = ScenarioWorld(scenario)
        for name, controller in instances.items():
            result = run_episode(name, controller, worlds[key], episode_seed, duration)
            results.append(result)
            if progress is not None:
                progress(f"{name} episode {episode + 1}/{episodes}: success={result.success}")
    return results
