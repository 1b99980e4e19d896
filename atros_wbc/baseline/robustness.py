"""Robustness of the whole-body controller's ``hybrid`` mode on the box-riser stairs.

Each case changes one thing of the nominal evaluation (``atros_wbc.evaluation``: MuJoCo, the
motor law at the physics rate, the scenario's seeded starts) and leaves the controller's model
as it is (the Pinocchio model from the shared MJCF, 0.6 pyramid friction, no delay model):

* ``payload +3 kg``: 3 kg added to the trunk at its centre of mass (inertia scaled with it);
* ``friction 0.6``: ground friction 0.6 instead of the scenario's contact profile;
* ``latency 20 ms``: every torque command reaches the motors 4 physics steps (20 ms) late;
* ``riser 12 cm`` / ``riser 14 cm``: the flight's risers (treads 0.30 m).

The same perturbations as the policy's robustness table (payload, friction, latency), on the
stairs instead of flat ground, plus the riser heights. Run::

    python -m atros_wbc.baseline.robustness --episodes 10 [--out results.json]
"""

from __future__ import annotations

import json
import sys
from collections import deque
from pathlib import Path

import numpy as np

from atros_wbc.compare import segments_completed
from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.evaluation import ScenarioWorld, make_controller, run_episode
from atros_wbc.sim.scenarios import StairGeometry, make_scenario

CASES: dict[str, dict] = {
    "nominal": {},
    "payload +3 kg": {"payload_kg": 3.0},
    "friction 0.6": {"friction": 0.6},
    "latency 20 ms": {"delay_steps": 4},
    "riser 12 cm": {"riser": 0.12},
    "riser 14 cm": {"riser": 0.14},
}
"""Robustness cases: name -> the one change (keys ``payload_kg``, ``friction``,
``delay_steps``, ``riser``)."""


class DelayedController:
    """Wraps a controller so that its command reaches the motors ``steps`` calls late (the
    first command is repeated until the pipeline is full)."""

    def __init__(self, inner, steps: int) -> None:
        self.inner = inner
        self.steps = int(steps)
        self.control_dt = inner.control_dt
        self._queue: deque[MotorCommand] = deque()

    def set_terrain(self, height) -> None:
        if hasattr(self.inner, "set_terrain"):
            self.inner.set_terrain(height)

    def reset(self, state: RobotState) -> None:
        self.inner.reset(state)
        self._queue.clear()

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        self._queue.append(self.inner.act(state, command))
        if len(self._queue) > self.steps:
            return self._queue.popleft()
        return self._queue[0]


def perturbed_world(scenario_name: str, seed: int, case: dict) -> ScenarioWorld:
    """The scenario's world with ``case``'s payload and ground friction applied."""
    stairs = StairGeometry(riser=case["riser"]) if "riser" in case else None
    world = ScenarioWorld(make_scenario(scenario_name, seed=seed, stairs=stairs))
    model = world.model
    if "payload_kg" in case:
        world.add_payload(case["payload_kg"])
    if "friction" in case:
        ground = model.geom_bodyid == 0  # the terrain: height field and boxes on the world
        model.geom_friction[ground, 0] = case["friction"]
    return world


def evaluate_case(
    scenario_name: str, case: dict, episodes: int, seed: int = 0, duration: float | None = None
) -> dict[str, float]:
    """``wbc-hybrid`` on ``scenario_name`` under ``case``: the share of ``episodes`` seeded
    episodes that fell, completed the ascent and the descent (where the course has them), the
    mean time to the end of the ascent [s] over those that completed it, and the steps."""
    rows = []
    for k in range(episodes):
        world = perturbed_world(scenario_name, seed + k, case)
        controller = make_controller("wbc-hybrid")
        if case.get("delay_steps"):
            controller = DelayedController(controller, case["delay_steps"])
        result = run_episode("wbc-hybrid", controller, world, seed + k, duration)
        seg = segments_completed(result.log, world.scenario.segments, result.success)
        rows.append({"fell": float(result.fell), "success": float(result.success), **seg})
    out: dict[str, float] = {"episodes": float(episodes)}
    for key in rows[0]:
        values = np.array([r[key] for r in rows], dtype=float)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    from atros_wbc.cli import ArgumentParser, positive_int

    parser = ArgumentParser(description="wbc-hybrid robustness on the stairs")
    parser.add_argument("--episodes", type=positive_int, default=10)
    parser.add_argument("--scenario", default="stairs")
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    names = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        print(f"error: unknown case {unknown[0]!r}; valid: {', '.join(CASES)}", file=sys.stderr)
        return 2
    table = {}
    for name in names:
        table[name] = evaluate_case(args.scenario, CASES[name], args.episodes)
        row = {"ascent/completed": np.nan, "descent/completed": np.nan} | table[name]
        print(
            f"{name:16s} fell {row['fell']:.0%}  ascent {row['ascent/completed']:.0%}"
            f"  t_ascent {row.get('ascent/time_to_end_s', np.nan):.1f} s"
            f"  descent {row['descent/completed']:.0%}",
            flush=True,
        )
    if args.out is not None:
        args.out.write_text(json.dumps({"scenario": args.scenario, "cases": table}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
