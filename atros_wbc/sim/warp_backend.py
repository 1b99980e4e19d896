"""The Warp backend: the batch of :mod:`atros_wbc.sim.batch` stepped by MuJoCo Warp.

:class:`WarpSim` is a :class:`~atros_wbc.sim.batch.BatchedSim` whose physics runs in
``mujoco_warp`` (one ``Model``/``Data`` pair with ``nworld = num_envs``) on a Warp device
(``"cuda:0"`` or Warp's CPU device ``"cpu"``). Everything above the physics is shared with the
native backend: :class:`~atros_wbc.sim.env.Go2WEnv` keeps its host ``MjModel`` per environment,
randomization and the ground windows keep writing into them, and the observations, rewards,
terminations and curriculum read the same :class:`~atros_wbc.sim.sim_state.SimState` rows.

The batch's arrays (:attr:`~WarpSim.state`, :attr:`~WarpSim.sensors`, the per-substep
blocks, warm starts, previous targets) are float64 torch tensors on the device with the native
layout, and :class:`~atros_wbc.sim.env.Go2WEnv` computes its state, rewards, terminations and
observations from them there (:mod:`atros_wbc.arrays`). Per policy step only the per-world
model fields that changed (resets, re-posed box pools) and the reset rows (state, and sensors
from a host forward pass) go up; the ``decimation`` physics steps run on the device, the
per-substep states and sensors gathered there (torch views of the Warp arrays).

Ground. Per-world model fields (``body_pos``, ``geom_pos``, ``geom_size``, ``geom_aabb``,
``geom_rbound``, friction, solref, masses, gains) carry each environment's box pool and
randomization as on the native backend. Height-field *data* is one array for all worlds in
MuJoCo Warp, so the device model carries the whole world height map as one static height field
(the per-environment 8 m windows of the native backend would differ between worlds); its
samples sit exactly where the windows' samples do, and it is lowered out of reach wherever the
native backend lowers the window (under stair boxes). Parked pool geoms keep collisions on
(``geom_contype`` is shared between worlds) and lie 5 m below the lowest terrain, out of reach.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import mujoco
import numpy as np

from atros_wbc.robot.actuation import torque_limits
from atros_wbc.sim.batch import BatchedSim
from atros_wbc.sim.ground import GROUND_NAME, Ground

WORLD_FIELDS: tuple[str, ...] = (
    "body_pos",
    "body_ipos",
    "body_mass",
    "body_inertia",
    "body_subtreemass",
    "body_invweight0",
    "dof_frictionloss",
    "dof_damping",
    "dof_armature",
    "dof_invweight0",
    "geom_pos",
    "geom_size",
    "geom_aabb",
    "geom_rbound",
    "geom_friction",
    "geom_solref",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_acc0",
    "actuator_forcerange",
)
"""``MjModel`` fields with a per-world copy on the device: what randomization
(:func:`~atros_wbc.sim.randomization.randomize` and the ``mj_setConst`` it runs) and the ground
windows (:class:`~atros_wbc.sim.ground.Ground`) write into the host models."""

CONTACTS_PER_WORLD = 96
"""Contact slots per world (``naconmax = CONTACTS_PER_WORLD x N``): a robot on a stair edge
makes about 20 contacts (4 wheels on two boxes, calves, hfield), so a world may have several
times that before the shared pool overflows."""
CONSTRAINTS_PER_WORLD = 512
"""Constraint rows per world (pyramidal cones: 4 rows per condim-3 contact, plus friction loss
and joint limits)."""


@dataclass(frozen=True)
class WarpOptions:
    """How the Warp backend allocates its device arrays (per world)."""

    contacts_per_world: int = CONTACTS_PER_WORLD
    constraints_per_world: int = CONSTRAINTS_PER_WORLD
    cuda_graph: bool = True
    """On a CUDA device, record one physics step as a CUDA graph at construction and replay it
    (MuJoCo Warp's own benchmark does so: one launch instead of a few hundred kernel launches
    from Python per physics step). Ignored on the CPU device."""


def require_warp():
    """Import ``warp`` and ``mujoco_warp``, or raise ``ImportError`` naming the extra."""
    try:
        import mujoco_warp
        import warp
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "the Warp backend needs the optional extra: pip install 'atros-wbc[warp]' "
            f"(mujoco-warp); import failed: {exc}"
        ) from exc
    return warp, mujoco_warp


def shared_ground_spec(spec: mujoco.MjSpec, ground: Ground) -> mujoco.MjSpec:
    """A copy of the environment's ``spec`` whose height-field window is the whole world height
    map (same sample positions, elevation scale and base), for the device model; ``spec``
    itself is not changed. A plane or a terrain without a height field returns a plain copy."""
    device_spec = spec.copy()
    if ground.is_plane:
        return device_spec
    hm = ground.terrain.heightmap
    ny, nx = hm.shape
    res = hm.resolution
    hfield = device_spec.hfield(GROUND_NAME)
    half_x, half_y = (nx - 1) * res / 2, (ny - 1) * res / 2
    hfield.nrow, hfield.ncol = ny, nx
    hfield.size = [half_x, half_y, ground._elevation, hfield.size[3]]
    hfield.userdata = ground._normalized.ravel().tolist()
    return device_spec


def make_warp_sim(
    spec: mujoco.MjSpec,
    model: mujoco.MjModel,
    ground: Ground,
    num_envs: int,
    decimation: int,
    device: str = "cpu",
    options: WarpOptions | None = None,
) -> WarpSim:
    """The Warp batch of the environment whose ``spec`` compiled to ``model`` with ``ground``.

    The device model is ``spec`` with the whole-map height field (:func:`shared_ground_spec`),
    placed at the map's centre; the ground body's horizontal position and the height-field
    geom's pose and extent stay the device's, its height (raised, or lowered under boxes)
    follows the host models."""
    from atros_wbc.robot.model import compile_model

    device_model = model
    keep: dict[str, np.ndarray] = {}
    if not ground.is_plane:
        device_spec = shared_ground_spec(spec, ground)
        device_spec.body(GROUND_NAME).pos = [*shared_ground_xy(ground), 0.0]
        device_model = compile_model(device_spec, "pd")
        body, geom = model.body(GROUND_NAME).id, model.geom(GROUND_NAME).id
        keep["body_pos"] = np.zeros(model.body_pos.shape, dtype=bool)
        keep["body_pos"][body, :2] = True
        for name in ("geom_pos", "geom_size", "geom_aabb", "geom_rbound"):
            mask = np.zeros(getattr(model, name).shape, dtype=bool)
            mask[geom] = True
            keep[name] = mask
    return WarpSim(
        model,
        num_envs,
        decimation,
        device=device,
        device_model=device_model,
        keep=keep,
        options=options,
    )


def shared_ground_xy(ground: Ground) -> np.ndarray:
    """World ``(x, y)`` [m] of the centre of the whole-map height field."""
    hm = ground.terrain.heightmap
    ny, nx = hm.shape
    res = hm.resolution
    return np.asarray(hm.origin, dtype=float) + np.array([nx - 1, ny - 1]) * res / 2


class WarpSim(BatchedSim):
    """``num_envs`` environments stepped as the worlds of one MuJoCo Warp model.

    ``model``: the host model of one environment (the native backend's, height-field window
    included); ``device_model``: the same model with the device's ground (see
    :func:`shared_ground_spec`); ``keep``: per field of :data:`WORLD_FIELDS`, a boolean mask
    of the entries (same shape as the field) whose device values are never overwritten from
    the host models (the whole-map height field's pose and extent).
    The batch's arrays (:attr:`state`, :attr:`sensors`, :attr:`substep_state`, ...) have the
    native backend's layout and meaning, as float64 tensors on the device."""

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int,
        device: str = "cpu",
        device_model: mujoco.MjModel | None = None,
        keep: dict[str, np.ndarray] | None = None,
        options: WarpOptions | None = None,
    ) -> None:
        super().__init__(model, num_envs, decimation, num_threads=1)
        wp, mjw = require_warp()
        import torch

        self._wp, self._mjw, self._torch = wp, mjw, torch
        options = options or WarpOptions()
        device_model = model if device_model is None else device_model
        _check_same_layout(model, device_model)
        self.device = device
        self._keep = {
            name: (mask, getattr(device_model, name)[mask]) for name, mask in (keep or {}).items()
        }
        # per field, the worlds whose host values go up before the next step (all, at first)
        self._dirty = {name: np.ones(num_envs, dtype=bool) for name in WORLD_FIELDS}
        self._static_geoms = _static_geoms(device_model)
        self._static_bodies = device_model.geom_bodyid[self._static_geoms]
        n = num_envs
        with wp.ScopedDevice(device):
            data = mujoco.MjData(device_model)
            mujoco.mj_forward(device_model, data)
            self._m = mjw.put_model(device_model, batch_sizes=dict.fromkeys(WORLD_FIELDS, n))
            self._d = mjw.put_data(
                device_model,
                data,
                nworld=n,
                naconmax=options.contacts_per_world * n,
                njmax=options.constraints_per_world,
            )
        cuda = wp.get_device(device).is_cuda
        ordinal = wp.get_device(device).ordinal
        self._tdevice = torch.device("cuda", ordinal) if cuda else torch.device("cpu")
        self._graph = None
        if cuda and options.cuda_graph:  # recorded, not run: the state does not advance
            with wp.ScopedDevice(device), wp.ScopedCapture() as capture:
                mjw.step(self._m, self._d)
            self._graph = capture.graph
        view = wp.to_torch
        d = self._d
        self._qpos, self._qvel, self._time = view(d.qpos), view(d.qvel), view(d.time)
        self._ctrl, self._sensordata = view(d.ctrl), view(d.sensordata)
        self._qacc_warmstart = view(d.qacc_warmstart)
        self._geom_xpos = view(d.geom_xpos)
        self._nacon, self._nefc = view(d.nacon), view(d.nefc)
        self.naconmax, self.njmax = options.contacts_per_world * n, options.constraints_per_world
        self.overflow_count = 0  # policy steps whose shared contact pool overflowed
        self._fields = {name: view(getattr(self._m, name)) for name in WORLD_FIELDS}
        # the batch's arrays (BatchedSim's layout and meaning) as float64 tensors on the device
        on = lambda a: torch.as_tensor(a, device=self._tdevice).clone()  # noqa: E731
        self.state, self.warmstart = on(self.state), on(self.warmstart)
        self.prev_ctrl, self.sensors = on(self.prev_ctrl), on(self.sensors)
        self.substep_state, self.substep_sensors = on(self.substep_state), on(self.substep_sensors)
        q0, v0 = self._q0, self._v0  # BatchedSim's offsets of qpos and qvel in a state row
        self.time, self.qpos, self.qvel = (
            self.state[:, 0],
            self.state[:, q0 : q0 + self.nq],
            self.state[:, v0 : v0 + self.nv],
        )
        self.substep_qvel = self.substep_state[:, :, v0 : v0 + self.nv]
        self._substep = torch.arange(decimation, device=self._tdevice)[None, :, None]
        self._qpos0 = torch.as_tensor(model.qpos0, device=self._tdevice)
        del self._control  # the controls are assembled on the device

    # --- host -> device ---------------------------------------------------------------------
    def models_changed(self, env_ids: np.ndarray, fields: tuple[str, ...] | None = None) -> None:
        """Mark ``fields`` (default: every one of :data:`WORLD_FIELDS`) of the host models of
        ``env_ids`` as changed: they are uploaded before the next step."""
        ids = np.atleast_1d(env_ids)
        for name in WORLD_FIELDS if fields is None else fields:
            if name in self._dirty:
                self._dirty[name][ids] = True

    def set_state(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """As :meth:`BatchedSim.set_state`: ``qpos (k, nq)``, ``qvel (k, nv)`` (host arrays)
        written into the device rows ``env_ids``, time 0, no warm start, and those rows'
        sensors from a forward pass of their host models (with their ``prev_ctrl``); their
        per-world model fields go up before the next step (a reset re-randomizes and
        recentres the ground first)."""
        torch = self._torch
        ids = np.atleast_1d(env_ids)
        index = torch.from_numpy(ids).to(self._tdevice)
        rows, sensors = self._reset_rows(ids, qpos, qvel, self.prev_ctrl[index].cpu().numpy())
        self.state[index] = torch.from_numpy(rows).to(self._tdevice)
        self.warmstart[index] = 0.0
        self.sensors[index] = torch.from_numpy(sensors).to(self._tdevice)
        self.models_changed(ids)

    def _host_rows(self, name: str, ids: np.ndarray) -> np.ndarray:
        """Field ``name`` of the host models ``ids``, stacked, with the device's own values
        where :attr:`_keep` holds them (the whole-map height field's pose and extent)."""
        host = np.stack([getattr(self.models[i], name) for i in ids])
        if name in self._keep:
            mask, value = self._keep[name]
            host[:, mask] = value
        return host

    def _upload_models(self) -> None:
        torch = self._torch
        to_device = lambda ids: torch.from_numpy(ids).to(self._tdevice)  # noqa: E731
        for name, dev in self._fields.items():
            ids = np.flatnonzero(self._dirty[name])
            if ids.size:
                host = self._host_rows(name, ids).reshape((ids.size, *dev.shape[1:]))
                dev[to_device(ids)] = torch.from_numpy(host).to(dev)
        # MuJoCo Warp poses world-welded geoms once, when the Data is made: pose the moved
        # ground geoms here (their bodies hang from the world, unrotated, as the geoms do)
        moved = np.flatnonzero(self._dirty["body_pos"] | self._dirty["geom_pos"])
        if moved.size:
            geoms = self._static_geoms
            body_pos, geom_pos = (
                self._host_rows("body_pos", moved),
                self._host_rows("geom_pos", moved),
            )
            xpos = body_pos[:, self._static_bodies] + geom_pos[:, geoms]
            index = to_device(moved)
            rows = self._geom_xpos[index]
            rows[:, torch.from_numpy(geoms)] = torch.from_numpy(xpos).to(rows)
            self._geom_xpos[index] = rows
        for dirty in self._dirty.values():
            dirty[:] = False

    # --- stepping ---------------------------------------------------------------------------
    def _apply_torque_envelope(self) -> None:
        """As :meth:`BatchedSim._apply_torque_envelope`, on the device (no host round trip)."""
        lo, hi = torque_limits(self.qvel[:, self._joint_vel])
        forcerange = self._fields["actuator_forcerange"]
        forcerange.copy_(self._torch.stack([lo, hi], dim=-1).to(forcerange))

    def step(self, ctrl, delay):
        """As :meth:`BatchedSim.step`, on the device: ``ctrl (N, nu)`` and ``delay (N,)``
        tensors on it; returns the diverged mask there. Only the changed per-world model
        fields come from the host (and one number back: the contact pool's peak)."""
        torch, wp = self._torch, self._wp
        held = self._substep < delay[:, None, None]
        control = torch.where(held, self.prev_ctrl[:, None, :], ctrl[:, None, :])
        start_time = self.time.clone()
        bad_input = ~torch.isfinite(self.state).all(dim=1)
        # never hand NaN to MuJoCo Warp (masked writes: no host round trip)
        self.state.copy_(torch.where(bad_input[:, None], 0.0, self.state))
        self.warmstart.copy_(torch.where(bad_input[:, None], 0.0, self.warmstart))
        self.qpos.copy_(torch.where(bad_input[:, None], self._qpos0, self.qpos))
        self._upload_models()
        self._apply_torque_envelope()
        self._time.copy_(self.time)
        self._qpos.copy_(self.qpos)
        self._qvel.copy_(self.qvel)
        self._qacc_warmstart.copy_(self.warmstart)
        q0, v0, nq, nv = self._q0, self._v0, self.nq, self.nv
        peak_nefc = torch.zeros_like(self._nefc)
        peak_nacon = torch.zeros_like(self._nacon)
        with wp.ScopedDevice(self.device):
            for k in range(self.decimation):
                self._ctrl.copy_(control[:, k])
                self._sync_torch()
                if self._graph is None:
                    self._mjw.step(self._m, self._d)
                else:
                    wp.capture_launch(self._graph)
                wp.synchronize_device(self.device)
                out = self.substep_state[:, k]
                out[:, 0] = self._time
                out[:, q0 : q0 + nq] = self._qpos
                out[:, v0 : v0 + nv] = self._qvel
                self.substep_sensors[:, k] = self._sensordata
                torch.maximum(peak_nefc, self._nefc, out=peak_nefc)
                torch.maximum(peak_nacon, self._nacon, out=peak_nacon)
        # constraint rows or contacts beyond the allocation were dropped: those worlds' steps
        # are not MuJoCo's, so they count as diverged (a world's rows; the shared contact pool:
        # every world, which the sizes make rare)
        overflow = peak_nefc > self.njmax
        contacts = int(peak_nacon.max())
        if contacts > self.naconmax:
            self.overflow_count += 1
            warnings.warn(
                f"MuJoCo Warp contact pool overflow ({contacts} contacts > "
                f"{self.naconmax}): every world is reset; raise WarpOptions.contacts_per_world",
                RuntimeWarning,
                stacklevel=2,
            )
            overflow = torch.ones_like(overflow)
        self.state.copy_(self.substep_state[:, -1])
        self.sensors.copy_(self.substep_sensors[:, -1])
        self.prev_ctrl.copy_(ctrl)
        if self.decimation > 1:
            torch.sub(self.substep_qvel[:, -1], self.substep_qvel[:, -2], out=self.warmstart)
            self.warmstart /= self.dt
        expected = start_time + self.decimation * self.dt
        stalled = torch.abs(self.time - expected) > 0.5 * self.dt
        return bad_input | stalled | overflow | ~torch.isfinite(self.state).all(dim=1)

    def _sync_torch(self) -> None:
        if self._tdevice.type == "cuda":
            self._torch.cuda.synchronize(self._tdevice)


def _static_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms on bodies that hang unrotated from the world body (the ground
    bodies), whose world position is ``body_pos + geom_pos``; ``ValueError`` if one of them is
    rotated (its pose would need the rotations)."""
    bodies = np.flatnonzero((model.body_parentid == 0) & (model.body_weldid == 0))
    bodies = bodies[bodies > 0]
    geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    rotated = ~np.all(model.body_quat[model.geom_bodyid[geoms]] == identity, axis=1)
    rotated |= ~np.all(model.geom_quat[geoms] == identity, axis=1)
    if rotated.any():
        raise ValueError(
            f"ground geoms {geoms[rotated].tolist()} are rotated; WarpSim poses only unrotated ones"
        )
    return geoms


def _check_same_layout(a: mujoco.MjModel, b: mujoco.MjModel) -> None:
    """The device model must differ from the host model in its height-field data only."""
    for size in ("nq", "nv", "nu", "nbody", "ngeom", "nsensordata", "nhfield"):
        if getattr(a, size) != getattr(b, size):
            raise ValueError(
                f"device model {size} = {getattr(b, size)} differs from the host model's "
                f"{getattr(a, size)}"
            )


__all__ = [
    "CONSTRAINTS_PER_WORLD",
    "CONTACTS_PER_WORLD",
    "WORLD_FIELDS",
    "WarpOptions",
    "WarpSim",
    "make_warp_sim",
    "require_warp",
    "shared_ground_spec",
    "shared_ground_xy",
]
