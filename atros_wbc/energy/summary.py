"""One flat dict of metrics per log, whole run and per named course segment.

Segments are named world-x intervals ``[x0, x1)`` [m] of the base position (the scenarios'
``segments``, e.g. ``approach``, ``ascent``, ``landing``, ``descent`` for stairs). A sample
belongs to a segment when ``x0 <= base_pos_x < x1``; its time weight, attributed distance and
energy then count there (:mod:`atros_wbc.energy.metrics`), so segments covering the course add
up to the whole run. A segment the robot never reached has ``num_samples = 0`` and NaN metrics.
"""

from __future__ import annotations

import numpy as np

from atros_wbc.energy.metrics import (
    cost_of_transport,
    energy_per_metre,
    group_totals,
    integrate,
    joint_power,
    log_mass,
    sample_path_length,
    trapezoid_weights,
    work,
)
from atros_wbc.energy.modes import (
    DEFAULT_MIN_STEP_DURATION,
    DEFAULT_ROLLING_SPEED,
    mode_masks,
    mode_usage,
)
from atros_wbc.energy.motors import DEFAULT_MOTORS, MotorModel, battery_power
from atros_wbc.robot.constants import GRAVITY
from atros_wbc.robot.state import yaw_of
from atros_wbc.trajectory import TrajectoryLog


def heading_velocity(log: TrajectoryLog) -> np.ndarray:
    """Horizontal base velocity in the heading frame (world x-y rotated by ``-yaw``)
    ``(T, 2)`` [m/s]: forward and leftward speed, independent of pitch and roll; compared with
    the command's ``vx, vy``."""
    yaw = yaw_of(log.base_quat)
    c, s = np.cos(yaw), np.sin(yaw)
    vx, vy = log.base_lin_vel[:, 0], log.base_lin_vel[:, 1]
    return np.stack([c * vx + s * vy, -s * vx + c * vy], axis=1)


def segment_masks(
    log: TrajectoryLog, segments: dict[str, tuple[float, float]]
) -> dict[str, np.ndarray]:
    """Sample masks ``(T,)`` of named world-x intervals ``[x0, x1)`` [m] of ``base_pos``."""
    x = log.base_pos[:, 0]
    masks = {}
    for name, bounds in segments.items():
        if "/" in name:
            raise ValueError(f"segments[{name!r}]: a segment name may not contain '/'")
        try:
            x0, x1 = (float(b) for b in bounds)
        except (TypeError, ValueError) as err:
            raise ValueError(f"segments[{name!r}]: expected (x0, x1) in m, got {bounds!r}") from err
        if not x0 < x1:
            raise ValueError(f"segments[{name!r}]: need x0 < x1, got ({x0!r}, {x1!r})")
        masks[name] = (x >= x0) & (x < x1)
    return masks


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0.0 else float("nan")


def _metrics(
    log: TrajectoryLog,
    mask: np.ndarray,
    motors: MotorModel,
    mass: float,
    gravity: float,
    min_step_duration: float,
    rolling_speed: float,
    modes: dict[str, np.ndarray],
) -> dict[str, float]:
    """All metrics over the samples of ``mask (T,)`` (``modes``: the log's mode masks)."""
    weights = trapezoid_weights(log.time) * mask
    duration = float(weights.sum())
    distance = float(np.dot(sample_path_length(log.base_pos), mask))

    def mean(values: np.ndarray) -> float:
        return _ratio(np.dot(weights, values), duration)

    v_heading = heading_velocity(log)
    lin_err2 = np.sum((v_heading - log.command[:, :2]) ** 2, axis=1)
    yaw_err2 = (log.base_ang_vel[:, 2] - log.command[:, 2]) ** 2

    mech = work(log.time, joint_power(log.tau, log.dq), mask)
    w_abs, w_pos = group_totals(mech.absolute), group_totals(mech.positive)
    elec_joints = group_totals(integrate(log.time, motors.joint_bus_power(log.tau, log.dq), mask))
    joule = group_totals(integrate(log.time, motors.copper_loss(log.tau), mask))
    electronics = motors.electronics_power * duration
    e_elec = elec_joints["total"] + electronics

    out: dict[str, float] = {
        "num_samples": int(mask.sum()),
        "duration_s": duration,
        "distance_m": distance,
        "mean_speed_mps": _ratio(distance, duration),
        "mean_forward_speed_mps": mean(v_heading[:, 0]),
        "mean_command_vx_mps": mean(log.command[:, 0]),
        "tracking_rmse_lin_mps": float(np.sqrt(mean(lin_err2))),
        "tracking_rmse_yaw_radps": float(np.sqrt(mean(yaw_err2))),
        "work_abs_J": w_abs["total"],
        "work_abs_legs_J": w_abs["legs"],
        "work_abs_wheels_J": w_abs["wheels"],
        "work_pos_J": w_pos["total"],
        "work_pos_legs_J": w_pos["legs"],
        "work_pos_wheels_J": w_pos["wheels"],
        "energy_elec_J": e_elec,
        "energy_elec_legs_J": elec_joints["legs"],
        "energy_elec_wheels_J": elec_joints["wheels"],
        "energy_electronics_J": electronics,
        "energy_joule_J": joule["total"],
        "mean_power_mech_W": _ratio(w_pos["total"], duration),
        "mean_power_elec_W": _ratio(e_elec, duration),
        "energy_per_m_mech_Jpm": energy_per_metre(w_pos["total"], distance),
        "energy_per_m_elec_Jpm": energy_per_metre(e_elec, distance),
        "cot_mech": cost_of_transport(w_pos["total"], mass, distance, gravity),
        "cot_mech_abs": cost_of_transport(w_abs["total"], mass, distance, gravity),
        "cot_elec": cost_of_transport(e_elec, mass, distance, gravity),
        "wheel_energy_share_mech": _ratio(w_pos["wheels"], w_pos["total"]),
        "wheel_energy_share_elec": _ratio(elec_joints["wheels"], elec_joints["total"]),
    }
    out["wheel_energy_share"] = out["wheel_energy_share_elec"]
    out.update(mode_usage(log, mask, min_step_duration, rolling_speed, modes))
    p_batt = battery_power(log)
    if p_batt is not None:
        e_batt = float(np.dot(weights, p_batt))
        out["energy_battery_J"] = e_batt
        out["cot_battery"] = cost_of_transport(e_batt, mass, distance, gravity)
    return out


def summarize(
    log: TrajectoryLog,
    segments: dict[str, tuple[float, float]] | None = None,
    motors: MotorModel | None = None,
    *,
    mass: float | None = None,
    gravity: float = GRAVITY,
    min_step_duration: float = DEFAULT_MIN_STEP_DURATION,
    rolling_speed: float = DEFAULT_ROLLING_SPEED,
) -> dict[str, float]:
    """Flat dict of a log's metrics; units in the key names (``_J``, ``_m``, ``_s``, ``_mps``,
    ``_W``, ``_Jpm``; ``cot_*``, ``*_share*`` and ``*_fraction`` are dimensionless).

    Keys (see ``docs/energy.md``): ``mass_kg``, ``num_samples``, ``duration_s``, ``distance_m``
    (horizontal path length), ``mean_speed_mps`` (distance / duration),
    ``mean_forward_speed_mps`` (heading frame), ``mean_command_vx_mps``, ``tracking_rmse_lin_mps``
    (heading-frame ``vx, vy`` against the command), ``tracking_rmse_yaw_radps``; mechanical
    work ``work_abs_*`` (``|P|``) and ``work_pos_*`` (``max(P, 0)``) in total, ``_legs_``,
    ``_wheels_``; ``energy_elec_J`` (bus energy incl. electronics), ``energy_elec_legs_J``,
    ``energy_elec_wheels_J``, ``energy_electronics_J``, ``energy_joule_J``;
    ``mean_power_mech_W`` (positive work / duration), ``mean_power_elec_W``;
    ``energy_per_m_mech_Jpm``, ``energy_per_m_elec_Jpm``; ``cot_mech`` (positive work),
    ``cot_mech_abs`` (absolute work), ``cot_elec``; ``wheel_energy_share_mech`` (positive work),
    ``wheel_energy_share_elec`` (actuator bus energy, electronics excluded) and
    ``wheel_energy_share`` (= the electrical one); the mode usage of
    :func:`atros_wbc.energy.modes.mode_usage`; ``energy_battery_J`` and ``cot_battery`` when
    the log has battery data. With ``segments``, every key but ``mass_kg`` again as
    ``"<segment>/<key>"``.

    Args:
        log: the run.
        segments: named world-x intervals ``[x0, x1)`` [m] of the base position.
        motors: electrical model (default :data:`atros_wbc.energy.motors.DEFAULT_MOTORS`).
        mass: robot mass [kg]; default ``log.meta["mass"]``.
        gravity: [m/s^2].
        min_step_duration: contact changes shorter than this are chatter [s].
        rolling_speed: horizontal speed above which all-wheels-down counts as rolling [m/s].
    """
    motors = DEFAULT_MOTORS if motors is None else motors
    mass_kg = log_mass(log, mass)
    modes = mode_masks(log, min_step_duration, rolling_speed)  # once for all the segments
    args = (motors, mass_kg, gravity, min_step_duration, rolling_speed, modes)
    out: dict[str, float] = {"mass_kg": mass_kg}
    out.update(_metrics(log, np.ones(len(log), bool), *args))
    for name, mask in segment_masks(log, segments or {}).items():
        for key, value in _metrics(log, mask, *args).items():
            out[f"{name}/{key}"] = value
    return out


def segment_metrics(
    log: TrajectoryLog,
    segments: dict[str, tuple[float, float]],
    motors: MotorModel | None = None,
    **kwargs: float,
) -> dict[str, dict[str, float]]:
    """The metrics of :func:`summarize` per segment, as ``{segment: {key: value}}``
    (``kwargs``: ``mass``, ``gravity``, ``min_step_duration``, ``rolling_speed``)."""
    flat = summarize(log, segments, motors, **kwargs)
    nested: dict[str, dict[str, float]] = {name: {} for name in segments}
    for key, value in flat.items():
        name, sep, metric = key.partition("/")
        if sep:
            nested[name][metric] = value
    return nested
