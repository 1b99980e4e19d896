"""Command tracking of an exported policy: held velocity commands over a grid, steady response.

Every command of :func:`tracking_grid` (body frame: forward ``vx`` [m/s], lateral ``vy`` [m/s],
yaw rate ``wz`` [rad/s]) is held by ``episodes`` environments of one batched training
environment (:func:`atros_wbc.sim.make_env`) for ``duration_s``: the command is written every
policy step (after a reset the policy sees the reset's own random command for one step),
heading commands are off (``wz`` is the commanded yaw rate itself, never a heading hold), and
pushes are off. ``randomized``: the evaluation randomization
(``sim.config.EVALUATION_RANDOMIZATION``: model, contact, motors, delay, initial state and the
drive-train model errors) and the observation noise of training; nominal: neither (the episodes of a
command then differ only in their start heading, and on grass in their start point on the
tile). ``grass``: the grass training grid, every robot spawned on the level whose difficulty
is nearest the grass course's (:data:`GRASS_LEVEL`); a run of ``duration_s`` may cross into
the neighbouring levels.

Metrics, per command, over the samples after ``settle_s`` (policy steps, 50 Hz) of the
environments *standing*: whose episode did not end (a fall, or a simulator fault or leaving
the grid, which are not falls; ``standing`` counts them). Measured velocities are the trunk's,
body frame (``SimState.base_lin_vel_b``, ``base_ang_vel_b``), as the command.

* ``vx``, ``vy``, ``wz``: mean measured velocity [m/s, m/s, rad/s].
* ``ratio_vx``, ``ratio_vy``, ``ratio_wz``: that mean / the command on each commanded axis
  (1 = tracked, 0 = ignored, < 0 = the wrong way); NaN where the command is 0.
* ``cross_lin_mps``: drift on the linear axes not commanded: per environment the norm of its
  mean velocity on those axes (``|vy|`` under a forward command, ``|vx|`` under a lateral one,
  ``|(vx, vy)|`` under a pure yaw or zero command), averaged over the environments [m/s].
  ``cross_yaw_radps``: likewise ``|mean wz|`` per environment when ``wz`` is not commanded
  (the heading drift of a straight command), NaN when it is [rad/s]. A mean, not a mean of
  magnitudes: the drift a driver sees as a curve or a crab, not the gait's oscillation.
* ``lin_rmse_mps``: RMS over the samples of ``|(vx, vy) - command|`` [m/s].
* ``power_elec_W``: mean bus power of the 16 motors (``SimState.elec_power`` summed) [W].
  ``cot_elec``: electrical cost of transport, bus energy / (m g horizontal path length of the
  trunk), pooled over the environments (each with its own mass m, randomized or not); NaN for
  commands without a linear part (standing, turning in place).
* ``lifted_share``: share of the samples with at least one wheel off the ground, from the
  wheel contacts debounced as :func:`atros_wbc.energy.modes.debounce_contact` does (runs
  shorter than ``DEFAULT_MIN_STEP_DURATION`` removed): lifts (a leg stepping or holding a
  wheel up) and drops (the ground falling away under a wheel) together.
* ``falls``: environments whose episode ended in a fall (``extras["terminal"]["fell"]``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from atros_wbc.energy.modes import DEFAULT_MIN_STEP_DURATION, debounce_contact
from atros_wbc.robot.constants import BASE_BODY_NAME, CONTROL_DT, GRAVITY
from atros_wbc.sim import make_env
from atros_wbc.sim.config import EVALUATION_RANDOMIZATION
from atros_wbc.sim.scenarios import GRASS_DIFFICULTY
from atros_wbc.sim.terrain_tiles import grid_config

TRACKING_VX: tuple[float, ...] = (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0)
"""Forward commands of the grid [m/s, body frame]."""
TRACKING_VY: tuple[float, ...] = (-0.5, -0.3, 0.0, 0.3, 0.5)
"""Lateral commands of the grid [m/s, body frame, left positive]."""
TRACKING_WZ: tuple[float, ...] = (-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5)
"""Yaw-rate commands of the grid [rad/s, counter-clockwise positive]."""
TRACKING_TERRAINS: tuple[str, ...] = ("flat", "grass")
"""Grounds of :func:`command_tracking`: the plane, or the grass grid at :data:`GRASS_LEVEL`."""
DEFAULT_DURATION_S = 6.0
"""How long each command is held [s]."""
DEFAULT_SETTLE_S = 3.0
"""Start transient left out of the metrics [s] (the command is a step from standstill)."""
_GRASS_DIFFICULTIES = grid_config("grass").difficulties
GRASS_LEVEL = int(np.argmin(np.abs(_GRASS_DIFFICULTIES - GRASS_DIFFICULTY)))
"""Row of the grass grid the robots start on: the level whose difficulty is nearest the grass
course's (``GRASS_DIFFICULTY``)."""
GRASS_LEVEL_DIFFICULTY = float(_GRASS_DIFFICULTIES[GRASS_LEVEL])
"""Difficulty of that row (0 = level ground, 1 = the grid's roughest grass)."""

Command = tuple[float, float, float]


def tracking_grid() -> tuple[Command, ...]:
    """The held commands ``(vx [m/s], vy [m/s], wz [rad/s])``: each axis alone (the other two
    0) and every ``vx x wz`` pair with ``vy = 0``; each command once, in that order (forward
    axis, lateral axis, yaw axis, then the remaining pairs, ``vx``-major)."""
    axes: list[Command] = [(vx, 0.0, 0.0) for vx in TRACKING_VX]
    axes += [(0.0, vy, 0.0) for vy in TRACKING_VY]
    axes += [(0.0, 0.0, wz) for wz in TRACKING_WZ]
    pairs = [(vx, 0.0, wz) for vx in TRACKING_VX for wz in TRACKING_WZ]
    return tuple(dict.fromkeys(axes + pairs))


def command_label(command: Command) -> str:
    """``"(vx, vy, wz)"`` with one decimal: the row name of a command."""
    return "(" + ", ".join(f"{value:.1f}" for value in command) + ")"


def command_tracking(
    policy_dir: str | Path,
    terrain: str = "flat",
    randomized: bool = False,
    episodes: int = 4,
    seed: int = 0,
    duration_s: float = DEFAULT_DURATION_S,
    settle_s: float = DEFAULT_SETTLE_S,
    commands: tuple[Command, ...] | None = None,
    wheels_braked: bool = False,
) -> list[dict]:
    """Steady response of a policy to each held command (module docstring): one row per
    command of ``commands`` (:func:`tracking_grid` if None), in order, with ``controller``
    (:func:`command_label`), ``command_vx``, ``command_vy``, ``command_wz`` and the metrics.

    ``episodes`` environments per command, all commands in one batch seeded by ``seed``;
    ``wheels_braked``: the legged variant (wheel actions ignored, wheels held at 0)."""
    import torch

    from atros_wbc.policy import evaluate

    if terrain not in TRACKING_TERRAINS:
        raise ValueError(f"terrain must be one of {TRACKING_TERRAINS}, got {terrain!r}")
    if not 0.0 <= settle_s <= duration_s - CONTROL_DT:
        raise ValueError(
            f"settle_s must lie in [0, duration_s - {CONTROL_DT} s = {duration_s - CONTROL_DT}] "
            f"(one policy step to measure), got {settle_s}"
        )
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    grid = tracking_grid() if commands is None else tuple(commands)
    if not grid:
        raise ValueError("commands: need at least one command")
    session = evaluate._session(policy_dir)
    n = episodes * len(grid)
    env = make_env(
        n,
        seed=seed,
        terrain=terrain,
        episode_length_s=duration_s + 1.0,
        wheels_braked=wheels_braked,
        commands={
            "resample_interval_s": duration_s + 1.0,
            "curriculum": False,
            "heading_fraction": 0.0,
            "stair_speed": None,
        },
        curriculum={"enabled": False},
        randomization=EVALUATION_RANDOMIZATION if randomized else {"enabled": False},
        observations={"noise": randomized},
    )
    if terrain == "grass":  # every robot on one level of the grid (restarts every episode)
        env.load_curriculum_state(
            {
                "num_envs": n,
                "buffers": {
                    "terrain_level": np.full(n, GRASS_LEVEL),
                    "terrain_col": env.terrain_col.copy(),
                },
                "command_progress": 0.0,
            }
        )
    command = np.repeat(np.asarray(grid, dtype=float), episodes, axis=0)  # env k*E + e: k
    env.commands[:] = command
    env.heading_mode[:] = False
    obs = env.get_observations()  # (its frame still shows the reset's command: one step)
    ended, fell = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    velocity, power, distance, contact = [], [], [], []
    previous_xy = np.array(env.state.base_pos[:, :2])
    for step in range(round(duration_s / env.dt)):
        actions, _ = evaluate._act(session, obs)
        obs, _, done, extras = env.step(torch.from_numpy(actions))
        done = done.numpy()
        fell |= done & ~ended & extras["terminal"]["fell"]
        ended |= done
        env.commands[:] = command  # (a reset drew a new one)
        st = env.state
        xy = np.array(st.base_pos[:, :2])
        if (step + 1) * env.dt > settle_s:
            velocity.append(
                np.stack(
                    [st.base_lin_vel_b[:, 0], st.base_lin_vel_b[:, 1], st.base_ang_vel_b[:, 2]], 1
                )
            )
            power.append(np.sum(st.elec_power, axis=1))
            distance.append(np.linalg.norm(xy - previous_xy, axis=1))
            contact.append(np.array(st.wheel_contact, dtype=bool))
        previous_xy = xy
    mass = np.array([_robot_mass(model) for model in env.sim.models])
    env.close()
    return tracking_metrics(
        grid,
        episodes,
        np.stack(velocity),
        np.stack(power),
        np.stack(distance),
        np.stack(contact),
        ~ended,
        fell,
        mass,
        env.dt,
    )


def _robot_mass(model) -> float:
    """Mass [kg] of the robot's bodies in ``model`` (those under the base's root; not the
    world's or the terrain's)."""
    root = model.body_rootid[model.body(BASE_BODY_NAME).id]
    return float(model.body_mass[model.body_rootid == root].sum())


def tracking_metrics(
    commands: tuple[Command, ...],
    episodes: int,
    velocity: np.ndarray,
    power: np.ndarray,
    distance: np.ndarray,
    contact: np.ndarray,
    standing: np.ndarray,
    fell: np.ndarray,
    mass: np.ndarray,
    dt: float,
) -> list[dict]:
    """The rows of :func:`command_tracking` from its steady samples (module docstring).

    ``T`` samples of ``n = episodes * len(commands)`` environments, environment ``k * episodes
    + e`` holding command ``k``: ``velocity (T, n, 3)`` body-frame (vx, vy [m/s], wz [rad/s]),
    ``power (T, n)`` bus power of all motors [W], ``distance (T, n)`` horizontal path of the
    trunk in each sample [m], ``contact (T, n, 4)`` wheel contacts, ``standing (n,)`` the
    environments that count, ``fell (n,)`` those that fell, ``mass (n,)`` [kg], ``dt`` the
    sample period [s]."""
    velocity, power, distance = (np.asarray(a, dtype=float) for a in (velocity, power, distance))
    contact = np.asarray(contact, dtype=bool)
    standing, fell = np.asarray(standing, dtype=bool), np.asarray(fell, dtype=bool)
    samples = velocity.shape[0]
    if velocity.shape[1] != episodes * len(commands):
        raise ValueError(
            f"velocity holds {velocity.shape[1]} environments, not {episodes} x {len(commands)}"
        )
    time = dt * np.arange(samples)
    rows = []
    for k, cmd in enumerate(commands):
        envs = np.arange(k * episodes, (k + 1) * episodes)
        keep = envs[standing[envs]]
        row: dict = {
            "controller": command_label(cmd),
            "command_vx": float(cmd[0]),
            "command_vy": float(cmd[1]),
            "command_wz": float(cmd[2]),
            "falls": int(fell[envs].sum()),
            "standing": int(keep.size),
        }
        linear = bool(cmd[0] != 0.0 or cmd[1] != 0.0)
        if keep.size == 0 or samples == 0:
            nan_keys = ("vx", "vy", "wz", "ratio_vx", "ratio_vy", "ratio_wz", "cross_lin_mps",
                        "cross_yaw_radps", "lin_rmse_mps", "power_elec_W", "cot_elec",
                        "lifted_share")  # fmt: skip
            rows.append({**row, **dict.fromkeys(nan_keys, math.nan)})
            continue
        v = velocity[:, keep]  # (T, k, 3)
        per_env = v.mean(axis=0)  # (k, 3)
        measured = per_env.mean(axis=0)
        for axis, name in enumerate(("vx", "vy", "wz")):
            row[name] = float(measured[axis])
        for axis, name in enumerate(("vx", "vy", "wz")):
            row[f"ratio_{name}"] = (
                float(measured[axis] / cmd[axis]) if cmd[axis] != 0.0 else math.nan
            )
        free = [axis for axis in (0, 1) if cmd[axis] == 0.0]
        row["cross_lin_mps"] = (
            float(np.mean(np.linalg.norm(per_env[:, free], axis=1))) if free else math.nan
        )
        row["cross_yaw_radps"] = (
            float(np.mean(np.abs(per_env[:, 2]))) if cmd[2] == 0.0 else math.nan
        )
        error = v[..., :2] - np.asarray(cmd[:2], dtype=float)
        row["lin_rmse_mps"] = float(np.sqrt(np.mean(np.sum(error**2, axis=-1))))
        row["power_elec_W"] = float(power[:, keep].mean())
        energy = power[:, keep].sum() * dt  # J
        weighted = float(np.sum(mass[keep] * distance[:, keep].sum(axis=0)))  # kg m
        row["cot_elec"] = (
            float(energy / (GRAVITY * weighted)) if linear and weighted > 0.0 else math.nan
        )
        off = [
            ~debounce_contact(time, contact[:, e], DEFAULT_MIN_STEP_DURATION).all(axis=1)
            for e in keep
        ]
        row["lifted_share"] = float(np.mean(off))
        rows.append(row)
    return rows


def plot_tracking(tables: dict[str, list[dict]], path: str | Path) -> Path:
    """Heat maps of the ``vx x wz`` part of :func:`command_tracking` tables, one column per
    table: the yaw ratio (``ratio_wz``, rows ``vx``, columns ``wz != 0``) above, the forward
    ratio (``ratio_vx``, rows ``vx != 0``, columns ``wz``) below, each cell annotated; a
    NaN cell (every environment of it fell: the axis is commanded in every cell) grey.
    Writes the PNG at ``path`` (folders created)."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure

    panels = [
        ("ratio_wz", "yaw-rate ratio", TRACKING_VX, [w for w in TRACKING_WZ if w != 0.0]),
        ("ratio_vx", "forward ratio", [v for v in TRACKING_VX if v != 0.0], TRACKING_WZ),
    ]
    names = list(tables)
    fig = Figure(figsize=(4.2 * len(names) + 1.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(panels), len(names), squeeze=False)
    norm = TwoSlopeNorm(vmin=0.0, vcenter=1.0, vmax=2.0)
    cmap = colormaps["RdBu_r"].with_extremes(bad="0.8")
    image = None
    for j, table in enumerate(names):
        by = {(r["command_vx"], r["command_wz"]): r for r in tables[table] if r["command_vy"] == 0}
        for i, (key, title, rows, cols) in enumerate(panels):
            ax = axes[i, j]
            values = np.array(
                [[by.get((vx, wz), {}).get(key, math.nan) for wz in cols] for vx in rows]
            )
            image = ax.imshow(np.ma.masked_invalid(values), cmap=cmap, norm=norm, origin="lower")
            for (a, b), value in np.ndenumerate(values):
                text = f"{value:.2f}" if math.isfinite(value) else "fell"
                dark = math.isfinite(value) and abs(value - 1.0) > 0.6
                ax.text(b, a, text, ha="center", va="center", fontsize=8,
                        color="white" if dark else "black")  # fmt: skip
            ax.set_xticks(range(len(cols)), [f"{w:g}" for w in cols])
            ax.set_yticks(range(len(rows)), [f"{v:g}" for v in rows])
            ax.set_xlabel("commanded yaw rate wz [rad/s]")
            ax.set_ylabel("commanded vx [m/s]")
            ax.set_title(f"{table}: {title}", fontsize=10)
    fig.colorbar(image, ax=axes, shrink=0.6, label="measured / commanded (1 = tracked)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
