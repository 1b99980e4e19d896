"""Robustness of the whole-body controller: one perturbation at a time, on the stairs and on flat.

Each case changes one thing of the nominal evaluation (``atros_wbc.evaluation``: MuJoCo, the
motor law at the physics rate, the scenario's seeded starts) and leaves the controller's model
as it is (the Pinocchio model from the shared MJCF, its friction cone 0.6, its 10 ms latency
prediction):

* ``payload +3 kg``: 3 kg added to the trunk at its centre of mass (inertia scaled with it);
* ``friction 0.6`` / ``friction 0.4``: ground friction instead of the scenario's contact profile;
* ``latency 20 ms``: every torque command reaches the motors 4 physics steps (20 ms) late;
* ``motor strength 0.8``: every motor gives 0.8 of the commanded torque;
* ``pushes 0.5 m/s every 4 s``: the base's horizontal velocity changed by a uniform draw in
  +-0.5 m/s per axis every 4 s (seeded by the episode), as the policy's evaluation pushes;
* ``riser 12 cm`` / ``riser 14 cm``: the flight's risers (treads 0.30 m).

:data:`CASES` are the stair cases (``wbc-hybrid`` on ``stairs``: payload, friction, latency and
riser heights); :data:`FLAT_CASES` the policy's robustness protocol
(``atros_wbc.policy.evaluate.ROBUSTNESS_CASES``: flat at 1.0 m/s, the same quantities at the
same values) for the whole-body controller beside the policy. Run::

    python -m atros_wbc.baseline.robustness --episodes 10 [--out results.json]
    python -m atros_wbc.baseline.robustness --scenario flat --controller wbc-drive --episodes 5
"""

from __future__ import annotations

import json
import sys
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from atros_wbc.compare import segments_completed
from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.energy.summary import summarize
from atros_wbc.evaluation import ScenarioWorld, make_controller, run_episode
from atros_wbc.policy.evaluate import ROBUSTNESS_CASES
from atros_wbc.sim.scenarios import StairGeometry, make_scenario

CASES: dict[str, dict] = {
    "nominal": {},
    "payload +3 kg": {"payload_kg": 3.0},
    "friction 0.6": {"friction": 0.6},
    "latency 20 ms": {"delay_steps": 4},
    "riser 12 cm": {"riser": 0.12},
    "riser 14 cm": {"riser": 0.14},
}
"""Stair cases: name -> the one change (keys ``payload_kg``, ``friction``, ``delay_steps``,
``riser``, ``motor_strength``, ``push_velocity`` with ``push_interval_s``)."""


def _held(case: dict) -> dict:
    """A policy robustness case (``RandomizationConfig`` ranges held at one value) as this
    module's case: each ``(v, v)`` range its value ``v``, other fields as they are."""
    out = {}
    for key, value in case.items():
        if isinstance(value, tuple):
            lo, hi = value
            if lo != hi:
                raise ValueError(f"robustness case field {key!r} is a range {value}, not a value")
            value = lo
        out[key] = value
    return out


FLAT_CASES: dict[str, dict] = {name: _held(case) for name, case in ROBUSTNESS_CASES.items()}
"""The policy's robustness cases (:data:`~atros_wbc.policy.evaluate.ROBUSTNESS_CASES`, the one
source of their names and values) for the single-robot evaluation of a controller on ``flat``
at 1.0 m/s."""


class _Wrapped:
    """A controller around ``inner`` (its control period, terrain and reset passed through)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.control_dt = inner.control_dt

    def set_terrain(self, height) -> None:
        if hasattr(self.inner, "set_terrain"):
            self.inner.set_terrain(height)

    def reset(self, state: RobotState) -> None:
        self.inner.reset(state)


class DelayedController(_Wrapped):
    """Wraps a controller so that its command reaches the motors ``steps`` calls late (the
    first command is repeated until the pipeline is full)."""

    def __init__(self, inner, steps: int) -> None:
        super().__init__(inner)
        self.steps = int(steps)
        self._queue: deque[MotorCommand] = deque()

    def reset(self, state: RobotState) -> None:
        super().reset(state)
        self._queue.clear()

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        self._queue.append(self.inner.act(state, command))
        if len(self._queue) > self.steps:
            return self._queue.popleft()
        return self._queue[0]


class WeakMotors(_Wrapped):
    """Wraps a torque controller so that the motors give ``strength`` of what it commands (the
    feed-forward torque scaled; the whole-body controller sends only that)."""

    def __init__(self, inner, strength: float) -> None:
        super().__init__(inner)
        self.strength = float(strength)

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        cmd = self.inner.act(state, command)
        return MotorCommand(cmd.q, cmd.dq, cmd.kp * self.strength, cmd.kd * self.strength,
                            cmd.tau * self.strength)  # fmt: skip


def perturbed_world(scenario_name: str, seed: int, case: dict) -> ScenarioWorld:
    """The scenario's world with ``case``'s riser height, payload and ground friction."""
    stairs = StairGeometry(riser=case["riser"]) if "riser" in case else None
    world = ScenarioWorld(make_scenario(scenario_name, seed=seed, stairs=stairs))
    model = world.model
    if "payload_kg" in case:
        world.add_payload(case["payload_kg"])
    if "friction" in case:
        ground = model.geom_bodyid == 0  # the terrain: height field and boxes on the world
        model.geom_friction[ground, 0] = case["friction"]
    return world


def pusher(case: dict, seed: int, dt: float):
    """``on_step(data)`` for :func:`~atros_wbc.evaluation.run_episode` that pushes the base
    every ``push_interval_s`` (a horizontal velocity change, uniform in +-``push_velocity`` per
    axis, seeded by ``seed``); None without pushes."""
    if not case.get("push_velocity"):
        return None
    rng = np.random.default_rng(seed + 10_000)
    period = round(case["push_interval_s"] / dt)
    count = [0]

    def on_step(data: mujoco.MjData) -> bool:
        count[0] += 1
        if count[0] % period == 0:
            data.qvel[0:2] += rng.uniform(-case["push_velocity"], case["push_velocity"], 2)
        return False

    return on_step


def evaluate_case(
    scenario_name: str,
    case: dict,
    episodes: int,
    seed: int = 0,
    duration: float | None = None,
    controller: str = "wbc-hybrid",
) -> dict[str, float]:
    """``controller`` on ``scenario_name`` under ``case``: the share of ``episodes`` seeded
    episodes that fell and that succeeded, of those that completed the ascent and the descent
    (where the course has them), the mean time to the end of the ascent [s] over those that
    completed it, and the means of the electrical and mechanical cost of transport and of the
    speed [m/s] (``atros_wbc.energy.summary``)."""
    rows = []
    for k in range(episodes):
        world = perturbed_world(scenario_name, seed + k, case)
        ctl = make_controller(controller)
        if case.get("delay_steps"):
            ctl = DelayedController(ctl, case["delay_steps"])
        if case.get("motor_strength"):
            ctl = WeakMotors(ctl, case["motor_strength"])
        push = pusher(case, seed + k, world.model.opt.timestep)
        result = run_episode(controller, ctl, world, seed + k, duration, on_step=push)
        seg = segments_completed(result.log, world.scenario.segments, result.success)
        metrics = summarize(result.log, segments=world.scenario.segments)
        keys = ("cot_elec", "cot_mech", "mean_speed_mps")
        rows.append(
            {
                "fell": float(result.fell),
                "success": float(result.success),
                **{k_: float(metrics[k_]) for k_ in keys},
                **seg,
            }
        )
    out: dict[str, float] = {"episodes": float(episodes)}
    for key in rows[0]:
        values = np.array([r.get(key, np.nan) for r in rows], dtype=float)
        finite = values[np.isfinite(values)]
        out[key] = float(finite.mean()) if finite.size else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    from atros_wbc.cli import ArgumentParser, positive_int

    parser = ArgumentParser(description="whole-body controller robustness")
    parser.add_argument("--episodes", type=positive_int, default=10)
    parser.add_argument("--scenario", default="stairs")
    parser.add_argument("--controller", default="wbc-hybrid")
    parser.add_argument("--cases", default=None, help="comma-separated; default: the scenario's")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    table_cases = FLAT_CASES if args.scenario == "flat" else CASES
    known = {**CASES, **FLAT_CASES}
    names = list(table_cases) if args.cases is None else [
        c.strip() for c in args.cases.split(",") if c.strip()
    ]  # fmt: skip
    unknown = [c for c in names if c not in known]
    if unknown:
        print(f"error: unknown case {unknown[0]!r}; valid: {', '.join(known)}", file=sys.stderr)
        return 2
    table = {}
    for name in names:
        table[name] = evaluate_case(
            args.scenario, known[name], args.episodes, controller=args.controller
        )
        row = {"ascent/completed": np.nan, "descent/completed": np.nan} | table[name]
        print(
            f"{name:26s} success {row['success']:.0%}  fell {row['fell']:.0%}"
            f"  ascent {row['ascent/completed']:.0%}"
            f"  t_ascent {row.get('ascent/time_to_end_s', np.nan):.1f} s"
            f"  descent {row['descent/completed']:.0%}"
            f"  CoT elec {row['cot_elec']:.2f}  speed {row['mean_speed_mps']:.2f} m/s",
            flush=True,
        )
    if args.out is not None:
        payload = {"scenario": args.scenario, "controller": args.controller, "cases": table}
        args.out.write_text(json.dumps(payload, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
