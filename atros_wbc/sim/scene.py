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
from atros_wbc.sim.heightmap import HeightMap, Terrain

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


# --- looks: textures, materials, sky and headlight (rendering only, no physics) -------------

SKY_RGB = ((0.3, 0.5, 0.78), (0.86, 0.9, 0.95))
"""Gradient skybox colours: zenith, nadir (RGB in [0, 1])."""
SKY_SIZE = 128
"""Skybox face size [px] (a smooth gradient needs few)."""
GRID_RGB = ((0.56, 0.6, 0.54), (0.46, 0.5, 0.45), (0.82, 0.84, 0.8))
"""Ground checker: the two cell colours and the grid lines."""
GRID_CELL = 0.5
"""Side of one checker cell of the ground [m] (grid lines every 0.5 m)."""
GRID_SIZE = 256
"""Ground texture size [px] (2 x 2 cells with their edge lines)."""
TREAD_RGB = ((0.84, 0.76, 0.6), (0.56, 0.48, 0.37))
"""Tread (box top) colours of alternate step levels: light sandstone, darker."""
RISER_RGB = (0.44, 0.42, 0.41)
"""Colour of every box side (risers and the stairs' flanks)."""
STEP_TEXTURE_SIZE = 128
"""Face size [px] of the box textures: the colours blend over about one texel at the edges."""
HEADLIGHT = {"ambient": (0.25, 0.25, 0.25), "diffuse": (0.35, 0.35, 0.35), "specular": (0, 0, 0)}
"""The camera's headlight: an even fill light without highlights (RGB intensities)."""
DEFAULT_GEOM_RGBA = (0.5, 0.5, 0.5, 1.0)
"""MuJoCo's default geom colour: a geom with it takes its material's colour."""


def add_sky_and_headlight(spec: mujoco.MjSpec) -> None:
    """Give ``spec`` a gradient skybox (zenith to nadir) and a soft headlight (in place)."""
    zenith, nadir = SKY_RGB
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=list(zenith),
        rgb2=list(nadir),
        width=SKY_SIZE,
        height=6 * SKY_SIZE,
    )
    light = spec.visual.headlight
    light.ambient, light.diffuse = HEADLIGHT["ambient"], HEADLIGHT["diffuse"]
    light.specular = HEADLIGHT["specular"]


def add_grid_material(spec: mujoco.MjSpec, name: str = "grid") -> str:
    """Add a checker texture with grid lines every ``GRID_CELL`` m and its material ``name``
    (uniform in world units on planes and height fields); returns the material's name."""
    light, dark, line = GRID_RGB
    spec.add_texture(
        name=name,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        mark=mujoco.mjtMark.mjMARK_EDGE,
        rgb1=list(light),
        rgb2=list(dark),
        markrgb=list(line),
        width=GRID_SIZE,
        height=GRID_SIZE,
    )
    material = spec.add_material(name=name, texuniform=True, reflectance=0.0)
    material.texrepeat = [1 / GRID_CELL] * 2  # texuniform: one texture per 2 / texrepeat m
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    return name


def add_step_materials(spec: mujoco.MjSpec, name: str = "step") -> tuple[str, str]:
    """Add two box materials ``{name}_0``, ``{name}_1``: a cube texture each whose top and
    bottom faces have the tread colours ``TREAD_RGB`` and whose four sides ``RISER_RGB``;
    returns their names. The sides agree, so coplanar flanks of stacked boxes look alike."""
    size = STEP_TEXTURE_SIZE
    names = []
    for k, tread in enumerate(TREAD_RGB):
        # GL cube-map face order, stacked vertically: +x, -x, +y, -y, +z (top), -z (bottom)
        faces = [RISER_RGB] * 4 + [tread] * 2
        pixels = np.concatenate(
            [np.broadcast_to(np.round(255 * np.array(c)), (size, size, 3)) for c in faces]
        ).astype(np.uint8)
        texture = spec.add_texture(
            name=f"{name}_{k}",
            type=mujoco.mjtTexture.mjTEXTURE_CUBE,
            width=size,
            height=6 * size,
            nchannel=3,
        )
        texture.data = pixels.tobytes()
        material = spec.add_material(name=f"{name}_{k}", reflectance=0.0)
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_{k}"
        names.append(f"{name}_{k}")
    return names[0], names[1]


def step_levels(top: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """``(k,)`` int: the rank of each box's ``top`` [m] among the distinct top heights (tops
    within ``tolerance`` [m] are one level), 0 for the lowest. Alternate levels of a flight
    get alternate materials, whatever the order of its boxes."""
    top = np.asarray(top, dtype=float)
    if top.size == 0:
        return np.zeros(0, dtype=np.intp)
    order = np.sort(top)
    distinct = order[np.concatenate([[True], np.diff(order) > tolerance])]
    return np.searchsorted(distinct, top - tolerance, side="left")


def decorate_terrain(spec: mujoco.MjSpec, geoms: list[mujoco.MjsGeom], boxes: Boxes) -> None:
    """Give the geoms of :func:`add_terrain` (height field first, then ``boxes``) their looks:
    the ground the grid material, the boxes the step materials alternating by level
    (:func:`step_levels`); adds the sky and headlight. Only materials, textures and colours
    change: no physical property of any geom."""
    add_sky_and_headlight(spec)
    grid = add_grid_material(spec)
    steps = add_step_materials(spec)
    field, *box_geoms = geoms
    if len(box_geoms) != len(boxes):
        raise ValueError(f"{len(box_geoms)} box geoms for {len(boxes)} boxes")
    field.material, field.rgba = grid, list(DEFAULT_GEOM_RGBA)
    for geom, level in zip(box_geoms, step_levels(boxes.top), strict=True):
        geom.material, geom.rgba = steps[level % 2], list(DEFAULT_GEOM_RGBA)
