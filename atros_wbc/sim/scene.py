"""Scenes: the robot MJCF plus the world it stands on, built with :class:`mujoco.MjSpec`.

The robot file stays robot-only (Pinocchio loads it too); the ground is added here.
Ground contacts use MuJoCo's default combination (element-wise max of the two geoms' friction
and condim), so the tyre's rolling friction and condim 6 apply to wheel contacts only.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from atros_wbc.robot.actuation import ActuationMode
from atros_wbc.robot.constants import MODEL_PATH, POLICY_KD, POLICY_KP
from atros_wbc.robot.model import compile_model, load_robot_spec
from atros_wbc.sim.boxes import Boxes
from atros_wbc.sim.terrain import HeightMap, Terrain

GROUND_FRICTION = (0.8, 0.005, 0.0001)
"""Sliding, torsional [m], rolling [m] friction of hard flat ground."""
GROUND_RGBA = [0.45, 0.5, 0.45, 1]
"""Colour of the plane and the height field."""
BOX_RGBA = [0.6, 0.58, 0.52, 1]
"""Colour of box geometry (stairs, curbs)."""


def add_flat_ground(
    spec: mujoco.MjSpec, friction: tuple[float, float, float] = GROUND_FRICTION
) -> None:
    """Add an infinite ground plane at z = 0 and a light to ``spec`` (in place)."""
    spec.worldbody.add_light(
        pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    spec.worldbody.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        friction=list(friction),
        condim=3,
        rgba=GROUND_RGBA,
    )


def flat_scene(
    actuation: ActuationMode = "pd",
    path: str | Path = MODEL_PATH,
    kp: np.ndarray = POLICY_KP,
    kd: np.ndarray = POLICY_KD,
) -> mujoco.MjModel:
    """The Go2W on flat ground, actuators in ``actuation`` mode."""
    spec = load_robot_spec(path)
    add_flat_ground(spec)
    return compile_model(spec, actuation, kp=kp, kd=kd, source=path)


TERRAIN_BASE_THICKNESS = 1.0
"""Depth of the solid block under a height field [m]."""


def add_heightfield(
    spec: mujoco.MjSpec, heightmap: HeightMap, name: str = "terrain", min_elevation: float = 0.01
) -> mujoco.MjsGeom:
    """Add ``heightmap`` to ``spec`` as a MuJoCo height field geom (in place) and return the geom.

    The geom sits so that world heights equal ``heightmap.heights`` at the sample points.
    ``min_elevation`` [m] keeps the field's vertical size positive on level maps.
    """
    ny, nx = heightmap.shape
    x_min, x_max, y_min, y_max = heightmap.extent
    low = float(heightmap.heights.min())
    elevation = max(float(heightmap.heights.max()) - low, min_elevation)
    spec.add_hfield(
        name=name,
        size=[(x_max - x_min) / 2, (y_max - y_min) / 2, elevation, TERRAIN_BASE_THICKNESS],
        nrow=ny,
        ncol=nx,
        userdata=((heightmap.heights - low) / elevation).ravel().tolist(),
    )
    return spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=name,
        pos=[(x_min + x_max) / 2, (y_min + y_max) / 2, low],
        condim=3,
        rgba=GROUND_RGBA,
    )


def add_boxes(spec: mujoco.MjSpec, boxes: Boxes, name: str = "terrain_box") -> list[mujoco.MjsGeom]:
    """Add ``boxes`` to ``spec``'s world body as box geoms ``{name}_{k}`` (in place)."""
    geoms = []
    for k in range(len(boxes)):
        centre = [*(0.5 * (boxes.lo[k] + boxes.hi[k])), 0.5 * (boxes.top[k] + boxes.bottom[k])]
        half = [*(0.5 * (boxes.hi[k] - boxes.lo[k])), 0.5 * (boxes.top[k] - boxes.bottom[k])]
        geoms.append(
            spec.worldbody.add_geom(
                name=f"{name}_{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=centre,
                size=half,
                condim=3,
                rgba=BOX_RGBA,
            )
        )
    return geoms


def add_terrain(
    spec: mujoco.MjSpec, terrain: Terrain, name: str = "ground"
) -> list[mujoco.MjsGeom]:
    """Add the whole ``terrain`` to ``spec``: its height map as the geom ``name`` and its boxes
    as ``{name}_box_{k}``; returns the geoms, the height field first."""
    field = add_heightfield(spec, terrain.heightmap, name=name)
    return [field, *add_boxes(spec, terrain.boxes, name=f"{name}_box")]
