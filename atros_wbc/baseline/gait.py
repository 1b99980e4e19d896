"""Reference generation for the whole-body QP: command shaping, the predefined gait of ``step``
mode and swing-wheel trajectories. World frame unless stated; wheels in model order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atros_wbc.robot.constants import NUM_LEGS


@dataclass(frozen=True)
class GaitConfig:
    """A periodic gait: leg ``i`` is in stance while ``(t / period + offset_i) mod 1 < duty``.

    The default is a trot (diagonal pairs FR+RL and FL+RR), 0.5 s period, 60 % duty factor
    (0.2 s swings separated by 0.05 s four-wheel phases), 8 cm swing height.
    """

    period: float = 0.5  # s
    duty: float = 0.6  # stance fraction of the period
    offsets: tuple[float, float, float, float] = (0.0, 0.5, 0.5, 0.0)  # FR, FL, RR, RL
    swing_height: float = 0.08  # wheel-centre lift at mid swing [m]
    touchdown_depth: float = 0.01  # the swing ends this far below the lift-off height [m]
    feedback: float = 0.15  # Raibert velocity feedback on the touchdown point [s]

    def __post_init__(self) -> None:
        if self.period <= 0:
            raise ValueError(f"GaitConfig.period must be > 0, got {self.period}")
        if not 0.0 < self.duty < 1.0:
            raise ValueError(f"GaitConfig.duty must be in (0, 1), got {self.duty}")

    @property
    def swing_time(self) -> float:
        return (1.0 - self.duty) * self.period

    @property
    def stance_time(self) -> float:
        return self.duty * self.period

    def phase(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(stance (4,) bool, swing progress (4,) in [0, 1])`` at time ``t`` [s] since start."""
        phase = np.mod(t / self.period + np.asarray(self.offsets), 1.0)
        stance = phase < self.duty
        progress = np.where(stance, 0.0, (phase - self.duty) / (1.0 - self.duty))
        return stance, progress


class CommandShaper:
    """Rate-limits the velocity command into a reference with a feed-forward acceleration.

    Args:
        max_lin_acc: bound on the reference's linear acceleration [m/s^2].
        max_yaw_acc: bound on the reference's yaw acceleration [rad/s^2].
    """

    def __init__(self, max_lin_acc: float, max_yaw_acc: float) -> None:
        self.max_lin_acc = max_lin_acc
        self.max_yaw_acc = max_yaw_acc
        self.lin_vel = np.zeros(2)
        self.lin_acc = np.zeros(2)
        self.yaw_rate = 0.0

    def reset(self) -> None:
        self.lin_vel[:] = 0.0
        self.lin_acc[:] = 0.0
        self.yaw_rate = 0.0

    def update(self, command: np.ndarray, dt: float) -> None:
        """Advance by ``dt`` [s] toward ``command = (vx, vy, yaw rate)`` (heading frame)."""
        step = self.max_lin_acc * dt  # np.clip's values; maximum/minimum and min/max cost less
        dv = np.minimum(np.maximum(command[:2] - self.lin_vel, -step), step)
        self.lin_vel += dv
        self.lin_acc[:] = dv / dt
        step = self.max_yaw_acc * dt
        dw = float(command[2] - self.yaw_rate)
        self.yaw_rate += min(max(dw, -step), step)  # a NaN stays NaN, as with np.clip


def _quintic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth step 0 -> 1 on ``s`` in [0, 1]: value, d/ds, d2/ds2 (zero rates at both ends)."""
    return (
        s**3 * (10 - 15 * s + 6 * s * s),
        30 * s * s * (1 - s) ** 2,
        60 * s * (1 - s) * (1 - 2 * s),
    )


def _bump(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``64 s^3 (1 - s)^3``: 0 at both ends, 1 at ``s = 0.5``; value, d/ds, d2/ds2."""
    u = 1.0 - s
    return (
        64 * s**3 * u**3,
        192 * s * s * u * u * (u - s),
        384 * s * u * (u * u - 3 * s * u + s * s),
    )


class SwingPlanner:
    """Wheel-centre trajectories for the swing wheels of a :class:`GaitConfig`.

    Each swing goes from the lift-off hub position to a touchdown point in ``swing_time``: a
    quintic in x-y and a bump of ``swing_height`` in z ending ``touchdown_depth`` below the
    lift-off height. The touchdown point is re-planned every tick (Raibert heuristic):
    ``p_td = p_base + R_z(yaw + yaw_rate T_st / 2) offset_i + v_ref T_st / 2 + k (v - v_ref)``,
    with ``offset_i`` the hub's nominal x-y position in the heading frame.
    """

    def __init__(self, gait: GaitConfig, nominal_offsets: np.ndarray) -> None:
        self.gait = gait
        self.offsets = np.asarray(nominal_offsets, dtype=float)  # (4, 2) heading frame [m]
        self.liftoff = np.zeros((NUM_LEGS, 3))
        self._was_stance = np.ones(NUM_LEGS, dtype=bool)
        self.pos = np.zeros((NUM_LEGS, 3))
        self.vel = np.zeros((NUM_LEGS, 3))
        self.acc = np.zeros((NUM_LEGS, 3))

    def reset(self, hub_pos: np.ndarray) -> None:
        self.liftoff[:] = hub_pos
        self._was_stance[:] = True
        self.pos[:] = hub_pos
        self.vel[:] = 0.0
        self.acc[:] = 0.0

    def update(
        self,
        stance: np.ndarray,
        progress: np.ndarray,
        hub_pos: np.ndarray,
        base_pos: np.ndarray,
        base_vel: np.ndarray,
        yaw: float,
        ref_vel_world: np.ndarray,
        ref_yaw_rate: float,
    ) -> None:
        """Fill ``pos``, ``vel``, ``acc`` (4, 3) for the swing wheels (stance rows: hub state)."""
        g = self.gait
        lifting = self._was_stance & ~stance
        self.liftoff[lifting] = hub_pos[lifting]
        self._was_stance[:] = stance
        t_st, t_sw = g.stance_time, g.swing_time
        psi = yaw + 0.5 * ref_yaw_rate * t_st
        c, s = np.cos(psi), np.sin(psi)
        off = self.offsets @ np.array([[c, s], [-s, c]])  # rows R(psi) offset_i
        target = base_pos[:2] + off + 0.5 * t_st * ref_vel_world[:2]
        target += g.feedback * (base_vel[:2] - ref_vel_world[:2])
        sigma, dsigma, ddsigma = _quintic(progress)
        bump, dbump, ddbump = _bump(progress)
        delta = target - self.liftoff[:, :2]
        self.pos[:, :2] = self.liftoff[:, :2] + delta * sigma[:, None]
        self.vel[:, :2] = delta * (dsigma / t_sw)[:, None]
        self.acc[:, :2] = delta * (ddsigma / t_sw**2)[:, None]
        z0 = self.liftoff[:, 2]
        self.pos[:, 2] = z0 + g.swing_height * bump - g.touchdown_depth * sigma
        self.vel[:, 2] = (g.swing_height * dbump - g.touchdown_depth * dsigma) / t_sw
        self.acc[:, 2] = (g.swing_height * ddbump - g.touchdown_depth * ddsigma) / t_sw**2
        self.pos[stance] = hub_pos[stance]
        self.vel[stance] = 0.0
        self.acc[stance] = 0.0
