"""The Pinocchio whole-body controller (one weighted QP per tick, proxsuite dense).

Formulation (``x = [vdot (22); f (12)]``, contact forces in each wheel's (t, l, n) frame)::

    min_x  sum_k w_k || A_k x - b_k ||^2 + eps ||x||^2                      (tasks, tasks.py)
    s.t.   M_u vdot - G_u^T f = -h_u                                         (6 base rows)
           G_i vdot = -Gdot_i v - kd G_i v            rolling wheel i: t, l, n rows
           f_tl,i + mu_s s_hat_i f_n,i = 0, n row     skidding wheel i (drive-mode turns)
           f_i = 0                                    swing wheel i (step mode)
           tau_lo(dq) <= M_a vdot + h_a - G_a^T f <= tau_hi(dq)   (16 joints, motor envelope)
           |f_t|, |f_l| <= mu f_n / sqrt(2),  f_min <= f_n <= f_max   (pyramids in the cones)
    tau = M_a vdot + h_a - G_a^T f                                            (sent to motors)

The contact frames' normals are the ground's under each wheel (:mod:`~atros_wbc.baseline.terrain`:
the local plane of the height map the controller is given, ``set_terrain``; +z without one), in
``drive`` and ``hybrid`` mode; the base height row acts along their mean, and in ``drive`` mode
the base pitch follows the slope along the heading. ``step`` mode keeps +z.

Modes (chosen at construction, :class:`WbcConfig`):

* ``drive``: four wheels always in contact. Driving straight (|yaw-rate reference| <=
  ``skid_threshold``) every wheel rolls without slip (all three rows hard). Four parallel fixed
  wheels have no common instantaneous centre of rotation, so turning is **skid steering**: the
  tangential contact forces become Coulomb friction along the commanded slip, the wheel spin is
  servoed to a commanded overspin (differential for the yaw rate, with a PI on the yaw-rate
  error; common for the speed) and the x, y, yaw base tasks are released.
* ``step``: a trot (:class:`~atros_wbc.baseline.gait.GaitConfig`) with the wheels **braked**
  (spin-rate task to 0): the stance wheels act as round feet, all three rolling rows hard, the
  swing wheel centres follow lift/land trajectories to Raibert touchdown points.
* ``hybrid``: terrain-aware driving-stepping (:mod:`~atros_wbc.baseline.stairs`). It drives as
  ``drive`` does; the step planner reads the terrain (``set_terrain``: privileged, the
  scenario's height query) along each wheel's path, brakes in front of a riser, shifts the
  centre of mass into the other three wheels' support triangle (CoM rows in the base x-y task),
  swings the wheel over the edge (swing task, ``f = 0``, braked spin) while the three stance
  wheels keep their rolling rows, and drives on; drops are rolled off with the base pitch
  following the stairs.

The controller reads ``state.base_pos`` and ``state.base_lin_vel`` (ground truth in simulation;
on hardware a state estimator provides them), ``state.quat`` and ``state.gyro``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin
import proxsuite

from atros_wbc.baseline.dynamics import WheeledRobotModel
from atros_wbc.baseline.gait import CommandShaper, GaitConfig, SwingPlanner
from atros_wbc.baseline.stairs import (
    PLANNER_PHASES,
    HeightCache,
    HeightQuery,
    StepPlanner,
    StepPlannerConfig,
)
from atros_wbc.baseline.tasks import (
    NF,
    NV,
    NX,
    BaseAngularTask,
    BaseLinearTask,
    FloatingBaseDynamics,
    ForceRegularization,
    FrictionPyramid,
    HubRecentreTask,
    PostureTask,
    Reference,
    RollingContact,
    SwingWheelTask,
    TorqueLimits,
    WheelSpinTask,
)
from atros_wbc.baseline.terrain import GroundConfig, GroundEstimate
from atros_wbc.control import MotorCommand, RobotState
from atros_wbc.robot.constants import (
    DEFAULT_JOINT_POS,
    FLOATING_BASE_NV,
    GRAVITY,
    NUM_JOINTS,
    NUM_LEGS,
    PHYSICS_DT,
    TORQUE_LIMIT,
)
from atros_wbc.robot.state import mujoco_to_pinocchio

_USABLE = (
    proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED,
    proxsuite.proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED,
)
_STATUS_NAMES = {s: s.name for s in proxsuite.proxqp.QPSolverOutput.__members__.values()}

Mode = Literal["drive", "step", "hybrid"]
MODES: tuple[str, ...] = ("drive", "step", "hybrid")


@dataclass(frozen=True)
class WbcConfig:
    """Weights, gains and limits of the whole-body QP (SI units; accelerations per error unit)."""

    mode: Mode = "drive"
    control_dt: float = PHYSICS_DT  # s; the QP runs at the physics rate
    # task weights
    w_base_xy: float = 10.0
    w_height: float = 10.0
    w_roll_pitch: float = 10.0
    w_yaw: float = 5.0
    w_posture: float | None = None  # None: 0.05 in drive, 0.005 in step (legs must sweep)
    w_swing: float = 100.0
    w_wheel_spin: float = 10.0
    w_force: float = 1e-4
    w_normal_force: float = 1e-3
    regularization: float = 1e-6
    # task gains
    kv_base: float = 4.0  # 1/s on the heading-frame velocity error
    kp_height: float = 100.0
    kd_height: float = 20.0
    kp_tilt: float = 100.0
    kd_tilt: float = 20.0
    k_yaw: float = 8.0
    kp_posture: float = 50.0
    kd_posture: float = 10.0
    kp_swing: float = 400.0
    kd_swing: float = 40.0
    kd_wheel: float = 20.0
    kd_contact: float = 20.0  # Baumgarte velocity feedback of the rolling rows, 1/s
    # contact model and limits
    friction: float = 0.6  # pyramid coefficient (MuJoCo ground/tyre 0.8)
    f_min: float = 1.0  # N
    f_max: float = 400.0  # N
    # skid steering (drive mode, |yaw rate reference| > skid_threshold)
    skid_threshold: float = 0.05  # rad/s
    sliding_friction: float = 0.8  # Coulomb coefficient of a skidding wheel (the ground's)
    slip_smoothing: float = 0.02  # m/s: regularization of the slip direction
    skid_ratio: float = 1.0  # feed-forward wheel overspin per unit of side slip
    kp_skid_yaw: float = 0.2  # m/s of differential overspin per rad/s of yaw-rate error
    ki_skid_yaw: float = 0.5  # m/s per rad of integrated yaw-rate error
    max_skid_integral: float = 0.3  # m/s, anti-windup bound of the integral part
    kp_skid_speed: float = 0.5  # m/s of common overspin per m/s of forward-speed error
    kd_skid: float = 50.0  # 1/s, wheel-spin servo while skidding
    torque_limit: np.ndarray = field(default_factory=lambda: TORQUE_LIMIT.copy())
    # the QP's torque rows and the command are bounded by the motors' torque-speed envelope
    # (robot.actuation.torque_limits at the measured joint speeds, current limit torque_limit)
    # ground under the wheels (drive and hybrid modes, from the map given to set_terrain)
    terrain_normals: bool = True  # contact normals from the map's local plane (False: +z)
    ground: GroundConfig = field(default_factory=GroundConfig)
    # references
    base_height: float | None = None  # m above the contacts; None: the default pose's height
    max_lin_acc: float = 1.0  # m/s^2
    max_yaw_acc: float = 2.0  # rad/s^2
    gait: GaitConfig = field(default_factory=GaitConfig)
    planner: StepPlannerConfig = field(default_factory=StepPlannerConfig)  # hybrid mode
    kp_com: float = 64.0  # 1/s^2, CoM position gain while the hybrid mode shifts support
    kd_com: float = 16.0  # 1/s, its velocity gain
    stepping_posture_scale: float = 0.1  # posture weight factor while the hybrid mode steps
    stair_crouch: float = 0.04  # m: the base height reference is this much lower near edges
    w_recentre: float = 1.0  # hybrid mode near edges: stance hubs back under their hips
    kp_recentre: float = 16.0  # 1/s^2
    kd_recentre: float = 8.0  # 1/s
    eps_abs: float = 1e-6
    max_iter: int = 200
    # actuation latency the controller plans for: it acts on the state predicted this far ahead
    # (the measured state integrated with the last QP accelerations); None: 10 ms in drive and
    # hybrid mode (the middle of the 0-20 ms a robot's drivers add), 0 in step mode
    latency: float | None = None  # s

    @property
    def prediction(self) -> float:
        """The latency [s] the controller predicts the state over (``latency`` resolved)."""
        if self.latency is not None:
            return self.latency
        return 0.0 if self.mode == "step" else 0.01

    @property
    def posture_weight(self) -> float:
        if self.w_posture is not None:
            return self.w_posture
        return 0.005 if self.mode == "step" else 0.05

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"WbcConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.control_dt <= 0:
            raise ValueError(f"WbcConfig.control_dt must be > 0, got {self.control_dt}")
        if not 0.0 < self.friction:
            raise ValueError(f"WbcConfig.friction must be > 0, got {self.friction}")
        if self.latency is not None and not 0.0 <= self.latency <= 0.1:
            raise ValueError(f"WbcConfig.latency must be in [0, 0.1] s, got {self.latency}")


def build_formulation(cfg: WbcConfig, total_weight: float) -> tuple[list, list, list]:
    """The QP of ``cfg.mode``: (tasks, equality constraints, inequality constraints).

    ``total_weight``: the robot's weight m g [N] (the even share of the force regularization).
    """
    drive = cfg.mode == "drive"
    hybrid = cfg.mode == "hybrid"
    tasks = [
        BaseLinearTask(cfg.w_base_xy, cfg.w_height, cfg.kv_base, cfg.kp_height, cfg.kd_height),
        BaseAngularTask(cfg.w_roll_pitch, cfg.w_yaw, cfg.kp_tilt, cfg.kd_tilt, cfg.k_yaw),
        PostureTask(cfg.posture_weight, cfg.kp_posture, cfg.kd_posture),
        ForceRegularization(cfg.w_force, cfg.w_normal_force, total_weight),
    ]
    if drive:
        tasks.append(WheelSpinTask(cfg.w_wheel_spin, cfg.kd_skid, only_when_skidding=True))
    elif hybrid:  # drive's terms, a swing task, the swing wheels braked
        tasks += [
            SwingWheelTask(cfg.w_swing, cfg.kp_swing, cfg.kd_swing),
            WheelSpinTask(cfg.w_wheel_spin, cfg.kd_skid, only_when_skidding=True, brake_swing=True),
            HubRecentreTask(cfg.w_recentre, cfg.kp_recentre, cfg.kd_recentre),
        ]
    else:
        tasks += [
            SwingWheelTask(cfg.w_swing, cfg.kp_swing, cfg.kd_swing),
            WheelSpinTask(cfg.w_wheel_spin, cfg.kd_wheel),
        ]
    equalities = [
        FloatingBaseDynamics(),
        RollingContact(cfg.kd_contact, cfg.sliding_friction),
    ]
    inequalities = [
        TorqueLimits(np.asarray(cfg.torque_limit, dtype=float)),
        FrictionPyramid(cfg.friction, cfg.f_min, cfg.f_max),
    ]
    return tasks, equalities, inequalities


class _Stack:
    """Rows of several terms stacked into one preallocated matrix, with a view per term.

    A term's ``constant_rows`` (if it has one) writes its entries that never change once, here;
    ``fill`` then has every term's ``rows`` rewrite the rest in place each tick."""

    def __init__(self, terms: list, vectors: int) -> None:
        self.terms = terms
        self.dim = sum(t.dim for t in terms)
        self.M = np.zeros((self.dim, NX))
        self.vecs = [np.zeros(self.dim) for _ in range(vectors)]
        self.views = []
        start = 0
        for t in terms:
            sl = slice(start, start + t.dim)
            view = (self.M[sl], *(v[sl] for v in self.vecs))
            self.views.append(view)
            if hasattr(t, "constant_rows"):  # entries that never change: written once
                t.constant_rows(*view)
            start += t.dim

    def fill(self, robot: WheeledRobotModel, ref: Reference) -> None:
        for term, view in zip(self.terms, self.views, strict=True):
            term.rows(robot, ref, *view)


@dataclass
class WbcTiming:
    """Wall-clock time of the last tick's phases [s]."""

    model: float = 0.0  # state conversion + Pinocchio update
    assembly: float = 0.0  # references, rows, H and g
    solve: float = 0.0  # proxsuite update + solve

    @property
    def total(self) -> float:
        return self.model + self.assembly + self.solve


@dataclass
class WbcLog:
    """Per-tick record of a run (``record=True``): lists, one entry per ``act``."""

    time: list = field(default_factory=list)  # s
    residual: list = field(default_factory=list)  # (4, 3) G v: rolling, lateral, normal [m/s]
    forces: list = field(default_factory=list)  # (4, 3) contact frame [N]
    tau: list = field(default_factory=list)  # (16,) N m
    timing: list = field(default_factory=list)  # (3,) model, assembly, solve [s]
    skid: list = field(default_factory=list)  # bool
    stance: list = field(default_factory=list)  # (4,) bool, wheels the QP holds in contact
    status: list = field(default_factory=list)  # proxsuite status name of the tick's solve

    def append(self, t: float, wbc: WholeBodyController) -> None:
        self.time.append(t)
        self.residual.append(wbc.robot.G_vel.copy())
        self.forces.append(wbc.forces.copy())
        self.tau.append(wbc.tau.copy())
        self.timing.append((wbc.timing.model, wbc.timing.assembly, wbc.timing.solve))
        self.skid.append(wbc.reference.skid)
        self.stance.append(wbc.reference.stance.copy())
        self.status.append(wbc.status)

    def arrays(self) -> dict[str, np.ndarray]:
        """The record as arrays with a leading time axis."""
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class WholeBodyController:
    """Whole-body QP controller implementing :class:`~atros_wbc.control.Controller`.

    ``act`` returns a pure torque command (``kp = kd = 0``, ``tau`` = the QP torques [N m]),
    meant to be applied at the physics rate (``control_dt`` = 5 ms by default).

    Args:
        config: weights, gains, limits and the mode (:class:`WbcConfig`).
        robot: the Pinocchio model wrapper (built from the shared MJCF when ``None``).
        record: keep a per-tick :class:`WbcLog` in ``log``.

    After each ``act``: ``vdot (22,)``, ``forces (4, 3)`` (contact frame), ``tau (16,)``,
    ``reference`` (:class:`Reference`), ``status`` (proxsuite status name), ``timing`` and
    ``retries`` (cold re-solves so far).
    """

    def __init__(
        self,
        config: WbcConfig | None = None,
        robot: WheeledRobotModel | None = None,
        record: bool = False,
    ) -> None:
        self.config = cfg = WbcConfig() if config is None else config
        self.control_dt = cfg.control_dt
        self.mode = cfg.mode
        self.robot = WheeledRobotModel() if robot is None else robot
        weight = pin.computeTotalMass(self.robot.model) * GRAVITY
        tasks, eqs, ineqs = build_formulation(cfg, weight)
        self._prediction = cfg.prediction
        self.cost = _Stack(tasks, 2)  # A, b, w
        self.eq = _Stack(eqs, 1)  # A, b
        self.ineq = _Stack(ineqs, 2)  # C, l, u
        self._torque_rows = next(t for t in ineqs if isinstance(t, TorqueLimits))
        self._reg = cfg.regularization * np.eye(NX)
        self._WA = np.zeros((self.cost.dim, NX))  # weighted cost rows, H and g of _assemble
        self._H = np.zeros((NX, NX))
        self._g = np.zeros(NX)
        self.qp = proxsuite.proxqp.dense.QP(NX, self.eq.dim, self.ineq.dim)
        self.qp.settings.eps_abs = cfg.eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = cfg.max_iter
        self.qp.settings.initial_guess = (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        )
        self.qp.settings.verbose = False
        # a warm start whose active set changed can pass the residual checks at iteration 0
        # (complementarity is not in them); the duality-gap test catches that
        self.qp.settings.check_duality_gap = True
        self.qp.settings.eps_duality_gap_abs = cfg.eps_abs
        self.qp.settings.eps_duality_gap_rel = cfg.eps_abs
        self._initialized = False
        self._contacts: tuple = ()
        self.retries = 0  # cold re-solves after a failed warm-started solve
        self.shaper = CommandShaper(cfg.max_lin_acc, cfg.max_yaw_acc)
        self.reference = Reference()
        self._nominal = self._nominal_geometry()
        self.reference.height = cfg.base_height if cfg.base_height else self._nominal[0]
        self.swing = SwingPlanner(cfg.gait, self._nominal[1])
        self.planner = StepPlanner(cfg.planner)  # hybrid mode; flat ground until set_terrain
        self.phase_time = self._no_phase_time()  # hybrid mode: s per planner phase, else None
        self.terrain: HeightQuery | None = None  # the map the controller reads (set_terrain)
        self.ground = GroundEstimate(cfg.ground, cfg.control_dt)
        self._uses_ground = False  # contact normals from the map this episode
        self.reference.hub_offset[:] = self._nominal[1]
        self.com = np.zeros(3)
        self.vdot = np.zeros(NV)
        self.forces = np.zeros((NUM_LEGS, 3))
        self.tau = np.zeros(NUM_JOINTS)
        self.status = "not run"
        self.timing = WbcTiming()
        self.log: WbcLog | None = WbcLog() if record else None
        self._t0 = 0.0
        self._yaw_integral = 0.0

    def _nominal_geometry(self) -> tuple[float, np.ndarray]:
        """Base height above the contacts and hub x-y offsets (4, 2) at the default pose."""
        q = np.zeros(self.robot.model.nq)
        q[6] = 1.0
        q[7:] = DEFAULT_JOINT_POS
        self.robot.update(q, np.zeros(NV))
        offsets = self.robot.hub_pos[:, :2] - self.robot.base_pos[:2]
        return self.robot.height_above_contacts(np.ones(NUM_LEGS, dtype=bool)), offsets

    # ------------------------------------------------------------------------------------------
    def set_terrain(self, height: HeightQuery | None, cache: bool = True) -> None:
        """The ground height query ``height(x, y) -> z`` [m] (world frame) the controller reads:
        the ``hybrid`` mode's step planner probes it, the ``drive`` and ``hybrid`` modes take
        the contact normals from its local plane (``WbcConfig.terrain_normals``). In simulation
        the scenario's ``Terrain.height_at`` (privileged, exact; called by the evaluation before
        ``reset``) or a perceived map (:mod:`~atros_wbc.baseline.perception`). ``None``: flat
        ground at z = 0. ``step`` mode ignores it. With ``cache`` the controller reads it
        through a :class:`~atros_wbc.baseline.stairs.HeightCache` (1 cm samples, taken once:
        for a map that does not change); without, directly (a map that is updated as the robot
        moves)."""
        if height is None:
            self.terrain = None
        else:
            self.terrain = HeightCache(height) if cache else height
        self.planner.height = self.terrain if self.terrain is not None else StepPlanner().height

    def _no_phase_time(self) -> dict[str, float] | None:
        """Zero seconds in each step-planner phase (hybrid mode; the other modes plan none)."""
        return dict.fromkeys(PLANNER_PHASES, 0.0) if self.mode == "hybrid" else None

    def reset(self, state: RobotState) -> None:
        """Start a run from ``state``: clears the command ramp, the gait clock and warm start."""
        self._t0 = state.time
        self.phase_time = self._no_phase_time()
        self.shaper.reset()
        self._yaw_integral = 0.0
        q, v = self._pinocchio_state(state)
        self.robot.update(q, v)
        self.swing.reset(self.robot.hub_pos)
        self.planner.reset()
        cfg = self.config
        self.reference.height = cfg.base_height if cfg.base_height else self._nominal[0]
        if self.mode != "step" and isinstance(self.terrain, HeightCache):
            self.terrain.prefill(*self.robot.base_pos[:2], radius=1.5)  # not mid-run
        self.ground.reset()
        self._uses_ground = cfg.terrain_normals and self.mode != "step" and self.terrain is not None
        if self._uses_ground:  # the normals under the contact points of the flat-ground model
            self.robot.update(q, v, self._ground_normals())
        self.reference.pitch = self.ground.pitch if self.mode == "drive" else 0.0
        self._initialized = False
        self.tau[:] = 0.0
        self.vdot[:] = 0.0  # (the latency prediction starts from the state itself)
        self.status = "reset"

    def act(self, state: RobotState, command: np.ndarray) -> MotorCommand:
        """Torque command for ``state`` and ``command = (vx, vy, yaw rate)`` (heading frame)."""
        t0 = time.perf_counter()
        q, v = self._pinocchio_state(state)
        if self._prediction > 0.0 and self.status != "reset":
            q, v = self._predict(q, v, self._prediction)
        # the ground under last tick's contact points (5 ms: a few mm at the robot's speeds)
        self.robot.update(q, v, self._ground_normals() if self._uses_ground else None)
        t1 = time.perf_counter()
        self._update_reference(state.time - self._t0, np.asarray(command, dtype=float))
        H, g = self._assemble()
        t2 = time.perf_counter()
        x = self._solve(H, g)
        t3 = time.perf_counter()
        self.timing.model, self.timing.assembly, self.timing.solve = t1 - t0, t2 - t1, t3 - t2
        if x is not None:
            self.vdot[:] = x[:NV]
            self.forces[:] = x[NV:].reshape(NUM_LEGS, 3)
            self.tau[:] = self.torques(x)
        if self.log is not None:
            self.log.append(state.time, self)
        limits = self._torque_rows  # the envelope the QP's rows used this tick
        return MotorCommand(tau=np.minimum(np.maximum(self.tau, limits.tau_lo), limits.tau_hi))

    def _predict(self, q: np.ndarray, v: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
        """The state ``d`` [s] ahead: ``(q, v)`` integrated with the last tick's QP
        accelerations ``vdot`` (constant over ``d``; Pinocchio's integration on the free
        flyer and the wheels' unit circles)."""
        a = self.vdot
        return pin.integrate(self.robot.model, q, d * v + 0.5 * d * d * a), v + d * a

    def _ground_normals(self) -> np.ndarray:
        """The filtered map normals ``(4, 3)`` under the current contact points (and the
        drive mode's slope pitch, :class:`~atros_wbc.baseline.terrain.GroundEstimate`)."""
        r = self.robot
        heading = r.heading_x[:2] if self.mode == "drive" else None  # hybrid: the planner's
        return self.ground.update(self.terrain, r.contact_pos[:, :2], heading)

    # ------------------------------------------------------------------------------------------
    def torques(self, x: np.ndarray) -> np.ndarray:
        """Joint torques [N m] of a QP solution: ``tau = M_a vdot + h_a - G_a^T f``."""
        r = self.robot
        G_a = r.G.reshape(NF, NV)[:, FLOATING_BASE_NV:]
        return r.M[FLOATING_BASE_NV:] @ x[:NV] + r.h[FLOATING_BASE_NV:] - G_a.T @ x[NV:]

    def _pinocchio_state(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        if state.base_pos is None or state.base_lin_vel is None:
            raise ValueError(
                "WholeBodyController needs state.base_pos and state.base_lin_vel "
                "(ground truth in simulation, a state estimator on hardware)"
            )
        qpos = np.concatenate([state.base_pos, state.quat, state.q])
        qvel = np.concatenate([state.base_lin_vel, state.gyro, state.dq])
        return mujoco_to_pinocchio(qpos, qvel)

    def _update_reference(self, t: float, command: np.ndarray) -> None:
        ref, r, cfg = self.reference, self.robot, self.config
        if self.mode == "hybrid":
            self._hybrid_reference(t, command)
            self.phase_time[self.planner.plan.phase] += self.control_dt
            return
        self.shaper.update(command, self.control_dt)
        ref.lin_vel[:] = self.shaper.lin_vel
        ref.lin_acc[:] = self.shaper.lin_acc
        ref.yaw_rate = self.shaper.yaw_rate
        yaw, Rh = r.heading, r.Rh
        v_ref_world = Rh @ np.array([ref.lin_vel[0], ref.lin_vel[1], 0.0])
        if self.mode == "drive":
            ref.pitch = self.ground.pitch if self._uses_ground else 0.0  # along the slope
            self._skid_steering(Rh)
            return
        stance, progress = cfg.gait.phase(t)
        ref.stance[:] = stance
        self.swing.update(
            stance, progress, r.hub_pos, r.base_pos, r.base_vel, yaw, v_ref_world, ref.yaw_rate
        )
        ref.swing_pos[:] = self.swing.pos
        ref.swing_vel[:] = self.swing.vel
        ref.swing_acc[:] = self.swing.acc
        ref.wheel_rate[:] = 0.0  # braked wheels

    def _hybrid_reference(self, t: float, command: np.ndarray) -> None:
        """Hybrid-mode references from the step planner (:class:`StepPlanner`): the forward
        speed command after its braking curve goes through the command shaper; while a wheel
        shifts or swings the base x-y rows track the planned CoM path instead (feed-forward
        rate and acceleration plus ``kp_com`` feedback), skid steering is off, the swing
        wheel follows its edge trajectory and the base pitch follows the stairs."""
        ref, r, cfg = self.reference, self.robot, self.config
        self.com[:] = pin.centerOfMass(r.model, r.data, pin.POSITION, False)
        yaw, Rh = r.heading, r.Rh
        direction = 1.0 if command[0] >= 0 else -1.0
        rel_x = (r.hub_pos[:, :2] - r.base_pos[:2]) @ Rh[:2, 0]
        lead = direction * (rel_x - ref.hub_offset[:, 0])
        plan = self.planner.update(
            t,
            r.hub_pos,
            r.contact_pos,
            self.com,
            r.hub_vel,
            yaw,
            float(command[0]),
            lead,
            cfg.kp_recentre / cfg.kd_recentre,
        )
        shaped = np.array([plan.speed, command[1], command[2]])
        if plan.com_target is not None:
            shaped[:2] = 0.0
        self.shaper.update(shaped, self.control_dt)
        ref.lin_vel[:] = self.shaper.lin_vel
        ref.lin_acc[:] = self.shaper.lin_acc
        ref.yaw_rate = self.shaper.yaw_rate
        ref.pitch = plan.pitch
        if plan.com_target is not None:
            R2 = Rh[:2, :2]
            ref.lin_vel[:] = R2.T @ plan.com_vel
            ref.lin_acc[:] = R2.T @ plan.com_acc
            ref.com_error[:] = R2.T @ (plan.com_target - self.com[:2])
            ref.kp_com = cfg.kp_com
            ref.kd_com = cfg.kd_com
            ref.brake = True
            ref.posture_scale = cfg.stepping_posture_scale
        else:
            ref.brake = False
            ref.posture_scale = 1.0
            ref.com_error[:] = 0.0
            ref.kp_com = 0.0
        ref.recentre = plan.near_edge and not ref.brake
        nominal = cfg.base_height if cfg.base_height else self._nominal[0]
        target = nominal - (cfg.stair_crouch if plan.near_edge else 0.0)
        step = 0.2 * self.control_dt  # m per tick: 0.2 m/s
        ref.height += min(max(target - ref.height, -step), step)
        if plan.phase == "drive" and not plan.near_edge and plan.stance.all():
            self._skid_steering(Rh)  # drive mode's behaviour, unchanged away from edges
        else:
            ref.stance[:] = plan.stance
            ref.skid = False
            ref.planar_weight = 1.0
            self._yaw_integral = 0.0
        stance = plan.stance[:, None]
        ref.swing_pos[:] = np.where(stance, r.hub_pos, plan.swing_pos)
        ref.swing_vel[:] = np.where(stance, 0.0, plan.swing_vel)
        ref.swing_acc[:] = np.where(stance, 0.0, plan.swing_acc)
        if not ref.skid:
            ref.wheel_rate[:] = 0.0  # swing wheels braked (stance wheels: rolling rows)

    def _skid_steering(self, Rh: np.ndarray) -> None:
        """Drive-mode references: rolling when the yaw-rate reference is ~0, else skid steering.

        Four parallel fixed wheels cannot turn without side slip. While skidding every wheel
        slides: the QP models its traction as Coulomb friction along the measured slip, and the
        wheel spin is servoed to a commanded overspin ``s_t`` (the slip along t): a differential
        part ``sign(y_i) (skid_ratio |x_i| yaw_ref + PI(yaw-rate error))`` for the yaw moment and a
        common part ``-kp (v_ref - v_x)`` for the forward speed (heading frame, x_i, y_i = contact
        position relative to the base).
        """
        ref, r, cfg = self.reference, self.robot, self.config
        ref.stance[:] = True
        ref.skid = abs(ref.yaw_rate) > cfg.skid_threshold
        ref.planar_weight = 0.0 if ref.skid else 1.0
        if not ref.skid:
            self._yaw_integral = 0.0
            return
        rel_h = (r.contact_pos - r.base_pos) @ Rh[:, :2]
        err = ref.yaw_rate - r.base_omega[2]
        windup = cfg.max_skid_integral / max(cfg.ki_skid_yaw, 1e-9)
        self._yaw_integral = float(
            np.clip(self._yaw_integral + err * self.control_dt, -windup, windup)
        )
        diff = cfg.skid_ratio * np.abs(rel_h[:, 0]) * ref.yaw_rate
        diff += cfg.kp_skid_yaw * err + cfg.ki_skid_yaw * self._yaw_integral
        v_x = (Rh.T @ r.base_vel)[0]
        s_t = np.sign(rel_h[:, 1]) * diff - cfg.kp_skid_speed * (ref.lin_vel[0] - v_x)
        rel = r.contact_pos - r.base_pos
        v_ref = Rh @ np.array([ref.lin_vel[0], ref.lin_vel[1], 0.0])
        v_c = v_ref + ref.yaw_rate * np.stack([-rel[:, 1], rel[:, 0], np.zeros(NUM_LEGS)], 1)
        slip = np.stack([s_t, np.einsum("ij,ij->i", r.frame[:, 1], v_c)], axis=1)
        ref.slip_dir[:] = (
            slip / np.sqrt(np.sum(slip * slip, axis=1) + cfg.slip_smoothing**2)[:, None]
        )
        ref.wheel_rate[:] = r.wheel_rate + (r.G_vel[:, 0] - s_t) / r.radius

    def _assemble(self) -> tuple[np.ndarray, np.ndarray]:
        r, ref = self.robot, self.reference
        self.cost.fill(r, ref)
        self.eq.fill(r, ref)
        self.ineq.fill(r, ref)
        A = self.cost.M
        b, w = self.cost.vecs
        WA, H, g = self._WA, self._H, self._g  # reused buffers (the solver copies H and g)
        np.multiply(A, w[:, None], out=WA)
        np.matmul(WA.T, A, out=H)
        H += self._reg
        np.matmul(WA.T, b, out=g)
        np.negative(g, out=g)
        return H, g

    def _solve(self, H: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """Solve with the persistent QP (warm start). A contact switch rescales the matrices, so
        then the preconditioner is recomputed; a failed or unconverged (max_iter) solve is retried
        once from scratch."""
        A_eq, (b_eq,) = self.eq.M, self.eq.vecs
        C, (lo, up) = self.ineq.M, self.ineq.vecs
        contacts = (self.reference.stance.tobytes(), self.reference.skid)
        if not self._initialized:
            self.qp.init(H, g, A_eq, b_eq, C, lo, up)
            self._initialized = True
        else:
            switched = contacts != self._contacts
            self.qp.update(
                H=H, g=g, A=A_eq, b=b_eq, C=C, l=lo, u=up, update_preconditioner=switched
            )
        self._contacts = contacts
        self.qp.solve()
        x = self._usable_solution()
        if x is None or self.status != "PROXQP_SOLVED":
            # retry cold: a stale warm start can look infeasible or stall at max_iter; an
            # unconverged warm result is kept only if the cold solve does no better
            warm = (x.copy(), self.status) if x is not None else None
            settings = self.qp.settings
            settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            )
            self.qp.init(H, g, A_eq, b_eq, C, lo, up)
            self.qp.solve()
            settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self.retries += 1
            x = self._usable_solution()
            if warm is not None and (x is None or self.status != "PROXQP_SOLVED"):
                x, self.status = warm
        if x is None:
            self._initialized = False  # cold start next tick; keep the previous torques
        return x

    def _usable_solution(self) -> np.ndarray | None:
        """The solution if proxsuite solved (or ran out of iterations) with finite values."""
        status = self.qp.results.info.status
        name = _STATUS_NAMES.get(status)
        self.status = str(status) if name is None else name
        if status not in _USABLE:
            return None
        x = self.qp.results.x
        return x if np.isfinite(x).all() else None
