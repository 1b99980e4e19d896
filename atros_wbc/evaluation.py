"""Controllers side by side on the evaluation scenarios: the engine of ``experiments/compare.py``.

Every controller (exported policies through :class:`~atros_wbc.policy.runtime.PolicyRuntime`,
the policy behind the QP safety filter, the whole-body controller in its modes) runs the
same scenario world (:class:`~atros_wbc.sim.world.ScenarioWorld`) in the single-robot simulator
(:mod:`atros_wbc.sim.single`): torque mode with the motor law applied at the physics rate, as the
motor drivers do, every physics step recorded in the shared trajectory-log schema.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from atros_wbc.control import Controller
from atros_wbc.recorder import TrajectoryRecorder
from atros_wbc.robot.constants import ASSETS_DIR
from atros_wbc.robot.state import quat_rotate_inverse, yaw_of
from atros_wbc.robot.views import base_pos, base_quat
from atros_wbc.sim.scenarios import SCENARIO_NAMES, StairGeometry, make_scenario
from atros_wbc.sim.single import SingleRobotSim, run_closed_loop
from atros_wbc.sim.world import ScenarioWorld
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
    "wbc-hybrid-perceived",
)
CANDIDATES: tuple[str, ...] = ("hybrid-recipe",)
"""Learned policies measured beside the shipped ones, not in the defaults: ``hybrid-recipe`` is
the name a recipe's selected checkpoint takes while it is a candidate
(``assets/policies/hybrid-recipe``), until it meets every target and replaces the shipped
``hybrid``; meanwhile the results page shows both. Named explicitly (``--controllers
hybrid-recipe``) where its folder exists."""
SHIPPED_POLICIES: tuple[str, ...] = ("hybrid", "no-energy", "legged")
"""The learned controllers of :data:`CONTROLLERS` (``hybrid+safety`` is ``hybrid`` filtered)."""
LEARNED_POLICIES: tuple[str, ...] = (*SHIPPED_POLICIES, *CANDIDATES)
"""Every fixed-name controller that is a policy folder under ``assets/policies`` of the same
name; a shipped policy's further training seeds are too (:func:`seed_policies`)."""
SEED_POLICY = re.compile(
    r"^(?P<variant>" + "|".join(SHIPPED_POLICIES) + r")-seed(?P<seed>[1-9]\d*)$"
)
"""Name of a shipped policy's further training seed: ``<variant>-seed<k>``, k >= 1 (its recipe
``--seed k``, ``recipes.with_seed``), a folder of that name under ``assets/policies``."""


def seed_policies(policies_dir: Path = POLICIES_DIR) -> tuple[str, ...]:
    """The training-seed policies present (:data:`SEED_POLICY` folders with a ``policy.json``),
    by variant in :data:`SHIPPED_POLICIES` order, then seed."""
    found = [
        (SHIPPED_POLICIES.index(m["variant"]), int(m["seed"]), p.name)
        for p in Path(policies_dir).glob("*-seed*")
        if (m := SEED_POLICY.match(p.name)) and (p / "policy.json").is_file()
    ]
    return tuple(name for *_, name in sorted(found))


def policy_variant(name: str) -> str:
    """The variant a learned controller's name stands for (``legged-seed2`` -> ``legged``)."""
    found = SEED_POLICY.match(name)
    return found["variant"] if found else name


TERRAIN_INPUT: dict[str, str] = {
    "wbc-drive": "exact map",
    "wbc-hybrid": "exact map",
    "wbc-hybrid-perceived": "perceived map",
}
"""What each controller knows of the ground: the exact map (privileged), a perceived map
(:mod:`atros_wbc.baseline.perception`: an elevation map built from simulated range
measurements of it) or nothing (``"blind"``, every controller not listed: the learned policies
and ``wbc-step``)."""
PRIVILEGED_TERRAIN: tuple[str, ...] = tuple(
    name for name, seen in TERRAIN_INPUT.items() if seen == "exact map"
)
"""Controllers that read the scenario's exact terrain height query (``set_terrain``, before
each episode): privileged knowledge of the ground that the others do not have (``wbc-drive``:
the contact normals; ``wbc-hybrid``: the normals and the step planner)."""
MAX_TILT_DEG = 60.0
MIN_BASE_HEIGHT = 0.12  # m over the terrain


class EvaluationError(ValueError):
    """Bad evaluation input (unknown name, missing policy files)."""


def _check_names(names: Iterable[str]) -> None:
    """One line naming the first unknown controller name and the valid ones."""
    valid = (*CONTROLLERS, *CANDIDATES)
    unknown = [c for c in names if c not in valid and not SEED_POLICY.match(c)]
    if unknown:
        raise EvaluationError(
            f"unknown controller {unknown[0]!r}; valid: {', '.join(valid)}, and a shipped "
            "policy's training seed <name>-seed<k>"
        )


def make_controller(name: str, policies_dir: Path = POLICIES_DIR) -> Controller:
    """A fresh controller by name (see :data:`CONTROLLERS`, :data:`CANDIDATES` and
    :data:`SEED_POLICY`)."""
    _check_names([name])
    if name == "hybrid+safety" or name in LEARNED_POLICIES or SEED_POLICY.match(name):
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

    if name == "wbc-hybrid-perceived":
        from atros_wbc.baseline.perception import PerceivedMapController

        return PerceivedMapController(WholeBodyController(WbcConfig(mode="hybrid")))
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
    phase_time: dict[str, float] | None = None  # s per step-planner phase (wbc hybrid modes)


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
    scenario = world.scenario
    rng = np.random.default_rng(seed)
    sim = SingleRobotSim(world.model, world.layout)
    sim.reset(world.initial_qpos(rng))
    data = sim.data
    steps = round((duration or scenario.duration) / sim.dt)
    recorder = TrajectoryRecorder()
    set_terrain = getattr(controller, "set_terrain", None)
    if set_terrain is not None:  # privileged terrain input (PRIVILEGED_TERRAIN), before reset
        set_terrain(scenario.terrain.height_at)
    fell = reached = False
    interventions = 0

    def command_at(sim: SingleRobotSim) -> np.ndarray:
        yaw = yaw_of(base_quat(sim.data.qpos))
        if command_source is None:
            return scenario.command(np.array([sim.data.time]), yaw[None])[0]
        return np.asarray(command_source(sim.data.time, float(yaw)), dtype=float)

    def after_step(k: int, acted: bool) -> bool:
        nonlocal fell, reached, interventions
        if acted:  # checked at the control rate, as the training environment does
            report = getattr(controller, "last_report", None)
            interventions += int(bool(getattr(report, "intervened", False)))
            fell = _fell(world, data, data.sensordata)
            reached = base_pos(data.qpos)[0] >= scenario.goal_x
            if fell or reached:
                return True
        return on_step is not None and bool(on_step(data))

    run_closed_loop(sim, controller, steps, command_at, recorder, after_step=after_step)
    meta = {
        "mass": world.mass,
        "controller": controller_name,
        "scenario": scenario.name,
        "seed": seed,
    }
    return EpisodeResult(
        controller=controller_name,
        scenario=scenario.name,
        seed=seed,
        success=bool(reached and not fell),
        fell=bool(fell),
        duration_s=float(data.time),
        log=recorder.log(meta),
        interventions=interventions,
        phase_time=dict(phases) if (phases := getattr(controller, "phase_time", None)) else None,
    )


def _fell(world: ScenarioWorld, data: mujoco.MjData, sens: np.ndarray) -> bool:
    pos = base_pos(data.qpos)
    up = quat_rotate_inverse(base_quat(data.qpos), np.array([0.0, 0.0, 1.0]))
    tilted = up[2] < np.cos(np.radians(MAX_TILT_DEG))
    ground = world.scenario.terrain.height_at(pos[0], pos[1])
    low = pos[2] - ground < MIN_BASE_HEIGHT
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
    _check_names(controllers)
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
