"""The ground under a batch of robots: a plane, or a :class:`Terrain` carried as windows.

Each environment's MuJoCo model holds

* a square height-field *window* of the world height map (``window_m`` wide) centred near its
  robot; when the robot moves ``recenter_m`` away from the window centre, the window is
  rewritten around it (a slice copy into ``model.hfield_data`` and a move of the static body
  that carries the geom). An 8 m window at 5 cm is 161 x 161 samples, about 100 kB;
* a *pool* of box geoms on a second static body, posed as the world's boxes (stairs, curbs)
  that overlap a smaller square (``box_window_m``) around the robot, clipped to it, and
  re-posed when the robot moves ``box_recenter_m`` from its centre. Unused geoms are parked
  below the window with collisions off (the body's own collision flags follow: MuJoCo's broad
  phase reads them). After a re-pose the body's bounding-volume hierarchy
  (MuJoCo's mid-phase) is refitted, so collision pruning stays exact. Where the height-field
  window is hidden under boxes around the robot it is lowered out of reach of the robot
  (nothing to collide with), which keeps stair tiles as fast as boxes alone.

The robot's world coordinates never jump, the terrain it touches is the world terrain, and each
model stays small, so 1024 independently randomized models fit in memory.

Every ground geom has priority 1, so its friction and solref define every robot-ground contact
and domain randomization of the ground only touches the ground geoms (:meth:`geom_ids`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from atros_wbc.arrays import is_tensor, namespace
from atros_wbc.sim.boxes import BoxBuckets, Boxes, pool_size
from atros_wbc.sim.heightmap import Terrain
from atros_wbc.sim.scene import BOX_RGBA, GROUND_RGBA, TERRAIN_BASE_THICKNESS, add_flat_ground

GROUND_NAME = "ground"
BOXES_NAME = "ground_boxes"
PARK_DEPTH = 5.0
"""How far below the lowest terrain point parked box geoms and a lowered height field lie [m]."""
CONTACT_REACH = 0.6
"""Horizontal reach [m] from the base centre within which the robot can touch the ground (legs
and wheels; the Go2W's wheel centres sit about 0.36 m from it); the box window is re-posed
before it leaves this margin."""


WINDOW_FIELDS: tuple[str, ...] = ("body_pos", "geom_pos", "geom_size", "geom_aabb", "geom_rbound")
"""The per-environment ``MjModel`` fields that moving a window (:meth:`Ground.recenter`,
:meth:`Ground.recenter_boxes`) writes and a batch may keep per world (besides them: the
window's height-field samples, the pool's collision flags and mid-phase tree)."""


class Ground:
    """The plane (``terrain=None``) or a world terrain with per-environment windows."""

    def __init__(
        self,
        terrain: Terrain | None,
        window_m: float = 8.0,
        recenter_m: float = 2.0,
        box_window_m: float = 3.0,
        box_recenter_m: float = 0.8,
    ) -> None:
        self.terrain = terrain
        self.recenter_m = recenter_m
        self._geom_ids: np.ndarray | None = None
        self.window_index: np.ndarray = np.zeros((0, 2), dtype=np.intp)  # per env (ix0, iy0)
        self.box_center: np.ndarray = np.zeros((0, 2))  # per env world (x, y) [m]
        self.boxes = Boxes.empty() if terrain is None else terrain.boxes
        self.num_slots = pool_size(self.boxes, box_window_m)
        if self.num_slots and box_recenter_m + CONTACT_REACH > box_window_m / 2:
            raise ValueError(
                f"box_window_m {box_window_m} m is too small for box_recenter_m "
                f"{box_recenter_m} m: the robot would reach past the posed boxes"
            )
        self.box_half = box_window_m / 2
        self.box_recenter_m = box_recenter_m
        # cells a little wider than the window: a window then touches at most 2 x 2 of them
        self._buckets = BoxBuckets(self.boxes, 1.05 * box_window_m)
        if terrain is None:
            return
        heightmap = terrain.heightmap
        ny, nx = heightmap.shape
        res = heightmap.resolution
        n = min(round(window_m / res) + 1, nx, ny)
        self.window_samples = n
        self._low = float(heightmap.heights.min())
        self._elevation = max(float(heightmap.heights.max()) - self._low, 0.01)
        self._normalized = ((heightmap.heights - self._low) / self._elevation).astype(np.float32)
        self._half = (n - 1) * res / 2
        self._max_index = np.array([nx - n, ny - n])
        lowest = min(self._low, float(self.boxes.bottom.min()) if len(self.boxes) else 0.0)
        self._park_z = lowest - PARK_DEPTH
        self._hidden = self._hidden_samples() if len(self.boxes) else None
        if self._hidden is not None:  # summed-area table: hidden samples in [0, y) x [0, x)
            self._hidden_table = np.zeros((ny + 1, nx + 1), dtype=np.int64)
            self._hidden_table[1:, 1:] = self._hidden.cumsum(axis=0).cumsum(axis=1)

    @property
    def is_plane(self) -> bool:
        return self.terrain is None

    def _hidden_samples(self) -> np.ndarray:
        """``(ny, nx)`` bool: height-map samples strictly below a box top (nothing there for the
        robot to touch)."""
        return self.terrain.box_tops_at_samples() > self.terrain.heightmap.heights

    # --- the model ------------------------------------------------------------------------
    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        """Add the ground geoms (plane, or height-field window and box pool) to ``spec``."""
        if self.terrain is None:
            add_flat_ground(spec)
            spec.geom(GROUND_NAME).priority = 1
            return
        n = self.window_samples
        spec.add_hfield(
            name=GROUND_NAME,
            size=[self._half, self._half, self._elevation, TERRAIN_BASE_THICKNESS],
            nrow=n,
            ncol=n,
            userdata=np.zeros(n * n).tolist(),
        )
        spec.worldbody.add_light(
            pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        )
        # on static bodies: MuJoCo recomputes body poses every step but computes world-body
        # geom poses only once per MjData, and the rollout threads' MjData are shared
        body = spec.worldbody.add_body(name=GROUND_NAME)
        body.add_geom(
            name=GROUND_NAME,
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname=GROUND_NAME,
            condim=3,
            priority=1,
            rgba=GROUND_RGBA,
        )
        if self.num_slots:
            pool = spec.worldbody.add_body(name=BOXES_NAME)
            pool.explicitinertial = True  # massless, inertial frame = body frame (the BVH's)
            pool.mass, pool.ipos, pool.inertia = 0.0, [0, 0, 0], [0, 0, 0]
            for k in range(self.num_slots):  # along x: the compiled BVH splits them in order
                pool.add_geom(
                    name=f"{BOXES_NAME}_{k}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.01, 0.01, 0.01],
                    pos=[0.1 * (k + 1), 0.0, 0.0],
                    condim=3,
                    priority=1,
                    rgba=BOX_RGBA,
                )

    def geom_ids(self, model: mujoco.MjModel) -> np.ndarray:
        """Ids of every ground geom in ``model`` (height field or plane, then the box pool)."""
        if self._geom_ids is None:
            ids = [model.geom(GROUND_NAME).id]
            ids += [model.geom(f"{BOXES_NAME}_{k}").id for k in range(self.num_slots)]
            self._geom_ids = np.array(ids, dtype=np.intp)
        return self._geom_ids

    # --- queries --------------------------------------------------------------------------
    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """World ground height [m] at ``x, y`` [m] (any equal shapes), as MuJoCo's geometry;
        torch tensors are answered on their device."""
        if self.terrain is None:
            return namespace(x).zeros_like(x) if is_tensor(x) else np.zeros(np.shape(x))
        return self.terrain.height_at(x, y)

    # --- windows --------------------------------------------------------------------------
    def bind(self, models: list[mujoco.MjModel]) -> None:
        """Remember the models whose windows this ground manages (one per environment)."""
        self._models = models
        if self.terrain is None:
            return
        self.window_index = np.zeros((len(models), 2), dtype=np.intp)
        self.box_center = np.zeros((len(models), 2))
        if self.num_slots:
            self._bind_pool(models[0])

    def _bind_pool(self, model: mujoco.MjModel) -> None:
        body = model.body(BOXES_NAME).id
        self._pool_body = body
        adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
        child = model.bvh_child[adr : adr + num]
        node_geom = model.bvh_nodeid[adr : adr + num]
        first = int(self.geom_ids(model)[1])
        order: list[int] = []  # slots in the tree's in-order leaf sequence
        internal: list[int] = []  # internal nodes, children before parents
        stack = [(0, False)]
        while stack:
            node, expanded = stack.pop()
            left, right = child[node]
            if left < 0 and right < 0:
                order.append(int(node_geom[node]) - first)
            elif expanded:
                internal.append(node)
            else:
                stack.append((node, True))
                stack += [(c, False) for c in (right, left) if c >= 0]
        self._slot_order = np.array(order, dtype=np.intp)
        self._leaf_nodes = np.flatnonzero((child[:, 0] < 0) & (child[:, 1] < 0))
        self._leaf_slots = node_geom[self._leaf_nodes] - first
        depth = model.bvh_depth[adr : adr + num]
        internal = np.array(internal, dtype=np.intp)
        self._internal_by_depth = [  # deepest first: children are ready before their parent
            internal[depth[internal] == d] for d in sorted(set(depth[internal]), reverse=True)
        ]
        self._bvh = slice(adr, adr + num)
        self._child = child.copy()
        slots = self.geom_ids(model)[1:]
        contiguous = np.array_equal(slots, np.arange(slots[0], slots[0] + slots.size))
        self._pool_geoms = slice(slots[0], slots[-1] + 1) if contiguous else slots
        self._ground_body = model.body(GROUND_NAME).id
        for m in self._models:  # poses come from geom_pos, never the body's frame alone
            m.geom_sameframe[self.geom_ids(m)[1:]] = 0

    def recenter(self, env_ids: np.ndarray, xy: np.ndarray) -> None:
        """Rewrite the windows (height field and boxes) of ``env_ids`` centred at world
        ``xy (k, 2)`` [m]."""
        env_ids = np.atleast_1d(env_ids)
        if self.terrain is None or len(env_ids) == 0:
            return
        hm = self.terrain.heightmap
        n = self.window_samples
        centre = np.rint((xy - np.asarray(hm.origin)) / hm.resolution).astype(np.intp)
        start = np.clip(centre - (n - 1) // 2, 0, self._max_index)
        body = self._models[0].body(GROUND_NAME).id
        for env, (ix0, iy0) in zip(env_ids, start, strict=True):
            model = self._models[env]
            model.hfield_data[:] = self._normalized[iy0 : iy0 + n, ix0 : ix0 + n].ravel()
            model.body_pos[body] = (
                hm.origin[0] + ix0 * hm.resolution + self._half,
                hm.origin[1] + iy0 * hm.resolution + self._half,
                self._low,
            )
        self.window_index[env_ids] = start
        if self.num_slots:
            self.recenter_boxes(env_ids, xy)

    def recenter_boxes(self, env_ids: np.ndarray, xy: np.ndarray) -> None:
        """Pose the box pools of ``env_ids`` for the squares of side ``box_window_m`` centred
        at world ``xy (k, 2)`` [m]; lower the height field where it is hidden there. All
        windows are computed at once; each model then takes its rows."""
        env_ids = np.atleast_1d(env_ids)
        if env_ids.size == 0:
            return
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pos, size, aabb, on = self._pool_poses(*self._window_boxes(xy), xy)
        rbound = np.linalg.norm(size, axis=2)
        ground_z = np.where(self._hidden_around(xy), self._park_z - self._elevation, self._low)
        ids, body = self._pool_geoms, self._ground_body
        for i, env in enumerate(env_ids):
            model = self._models[env]
            model.body_pos[self._pool_body] = 0.0
            model.geom_pos[ids] = pos[i]
            model.geom_size[ids] = size[i]
            model.geom_aabb[ids, :3] = 0.0
            model.geom_aabb[ids, 3:] = size[i]
            model.geom_rbound[ids] = rbound[i]
            model.geom_contype[ids] = on[i]
            model.geom_conaffinity[ids] = on[i]
            # MuJoCo's broad phase skips a body whose own flags (the OR of its geoms', which
            # mj_setConst recomputes, e.g. in a randomization before this re-pose) are 0
            model.body_contype[self._pool_body] = model.body_conaffinity[self._pool_body] = int(
                on[i].any()
            )
            model.bvh_aabb[self._bvh] = aabb[i]
            model.body_pos[body, 2] = ground_z[i]
        self.box_center[env_ids] = xy

    def _window_boxes(self, centres: np.ndarray) -> tuple[np.ndarray, ...]:
        """The boxes overlapping the box windows centred at ``centres (k, 2)`` [m], clipped to
        them, in the set's order, padded to the pool: ``lo``, ``hi`` ``(k, slots, 2)``,
        ``top``, ``bottom`` ``(k, slots)`` [m] and ``valid (k, slots)``."""
        h, slots = self.box_half, self.num_slots
        corner = centres - h
        candidates = self._buckets.candidates(corner)  # (k, C), ascending, -1 after
        if candidates.shape[1] < slots:
            pad = np.full((len(centres), slots - candidates.shape[1]), -1, dtype=np.intp)
            candidates = np.concatenate([candidates, pad], axis=1)
        lo = np.maximum(self.boxes.lo[candidates], corner[:, None, :])
        hi = np.minimum(self.boxes.hi[candidates], (centres + h)[:, None, :])
        keep = (candidates >= 0) & np.all(hi > lo, axis=2)
        count = keep.sum(axis=1)
        if count.max(initial=0) > slots:  # cannot happen for windows up to a tile wide
            raise RuntimeError(f"{count.max()} boxes overlap a window; the pool has {slots}")
        first = np.argsort(~keep, axis=1, kind="stable")[:, :slots]  # kept ones, in order
        index = np.take_along_axis(candidates, first, axis=1)
        valid = np.arange(slots)[None, :] < count[:, None]
        return (
            np.take_along_axis(lo, first[..., None], axis=1),
            np.take_along_axis(hi, first[..., None], axis=1),
            self.boxes.top[index],
            self.boxes.bottom[index],
            valid,
        )

    def _pool_poses(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        top: np.ndarray,
        bottom: np.ndarray,
        valid: np.ndarray,
        centres: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pools' geoms for the windows' boxes (:meth:`_window_boxes`), all windows at
        once: ``pos``, ``size`` ``(k, slots, 3)`` [m] (the boxes in the tree's leaf order by
        x, the unused slots parked below the window's centre ``centres (k, 2)``), the
        refitted mid-phase tree ``aabb (k, nodes, 6)`` (leaves the geoms' boxes, parents the
        union of their children) and ``on (k, slots)`` (1 for the posed geoms: they collide)."""
        k, slots = valid.shape
        key = np.where(valid, 0.5 * (lo[..., 0] + hi[..., 0]), np.inf)
        order = np.argsort(key, axis=1, kind="stable")  # x order, the unused slots last
        rows_pos = np.empty((k, slots, 3))
        rows_size = np.empty((k, slots, 3))
        rows_pos[..., :2] = np.take_along_axis(0.5 * (lo + hi), order[..., None], axis=1)
        rows_pos[..., 2] = np.take_along_axis(0.5 * (top + bottom), order, axis=1)
        rows_size[..., :2] = np.take_along_axis(0.5 * (hi - lo), order[..., None], axis=1)
        rows_size[..., 2] = np.take_along_axis(0.5 * (top - bottom), order, axis=1)
        parked, free = ~valid, slots - valid.sum(axis=1)
        below = [np.repeat(centres[:, 0], free), np.repeat(centres[:, 1], free)]
        rows_pos[parked] = np.column_stack([*below, np.full(int(free.sum()), self._park_z)])
        rows_size[parked] = 0.01
        pos, size = np.empty_like(rows_pos), np.empty_like(rows_size)
        pos[:, self._slot_order] = rows_pos  # row j of a window goes to the tree's j-th slot
        size[:, self._slot_order] = rows_size
        on = np.zeros((k, slots), dtype=np.int32)
        on[:, self._slot_order] = valid
        nodes = self._child.shape[0]
        node_lo, node_hi = np.empty((k, nodes, 3)), np.empty((k, nodes, 3))
        leaf = self._leaf_slots
        node_lo[:, self._leaf_nodes] = pos[:, leaf] - size[:, leaf]
        node_hi[:, self._leaf_nodes] = pos[:, leaf] + size[:, leaf]
        for level in self._internal_by_depth:
            a, b = self._child[level, 0], self._child[level, 1]
            node_lo[:, level] = np.minimum(node_lo[:, a], node_lo[:, b])
            node_hi[:, level] = np.maximum(node_hi[:, a], node_hi[:, b])
        aabb = np.concatenate([0.5 * (node_lo + node_hi), 0.5 * (node_hi - node_lo)], axis=2)
        return pos, size, aabb, on

    def _hidden_around(self, centres: np.ndarray) -> np.ndarray:
        """``(k,)`` whether every height-field sample the robot can touch from the box windows
        centred at ``centres (k, 2)`` [m] is hidden under boxes (the height field is then
        lowered out of reach), from the hidden samples' summed-area table."""
        hm = self.terrain.heightmap
        res, (ny, nx) = hm.resolution, hm.shape
        reach = self.box_recenter_m + CONTACT_REACH + res
        origin = np.asarray(hm.origin, dtype=float)
        start = np.floor((centres - reach - origin) / res).astype(np.intp)
        stop = np.ceil((centres + reach - origin) / res).astype(np.intp) + 1
        x0, y0 = np.minimum(np.maximum(start, 0), [nx, ny]).T
        x1, y1 = np.minimum(stop[:, 0], nx), np.minimum(stop[:, 1], ny)
        x1, y1 = np.maximum(x1, x0), np.maximum(y1, y0)
        table = self._hidden_table
        count = table[y1, x1] - table[y0, x1] - table[y1, x0] + table[y0, x0]
        area = (y1 - y0) * (x1 - x0)
        return (area > 0) & (count == area)

    def window_center(self, window_index: np.ndarray | None = None) -> np.ndarray:
        """World ``(N, 2)`` centres [m] of the height-field windows that start at the sample
        indices ``window_index`` (default: the current :attr:`window_index`); :meth:`recenter`
        at these centres rebuilds those windows."""
        hm = self.terrain.heightmap
        index = self.window_index if window_index is None else window_index
        return np.asarray(hm.origin) + index * hm.resolution + self._half

    def follow(self, base_xy: np.ndarray) -> np.ndarray:
        """Recentre the height-field windows whose robot moved ``recenter_m`` from the centre,
        and the box windows whose robot moved ``box_recenter_m``; returns the ids of the
        environments whose windows (of either kind) were rewritten, ascending."""
        if self.terrain is None:
            return np.zeros(0, dtype=np.int64)
        far = np.abs(base_xy - self.window_center()).max(axis=1) > self.recenter_m
        ids = np.flatnonzero(far)
        self.recenter(ids, base_xy[ids])
        if not self.num_slots:
            return ids
        near = np.abs(base_xy - self.box_center).max(axis=1) > self.box_recenter_m
        near[ids] = False
        box_ids = np.flatnonzero(near)
        self.recenter_boxes(box_ids, base_xy[box_ids])
        return np.flatnonzero(far | near)
