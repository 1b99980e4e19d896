"""The rendered looks of the scenario worlds (grid ground, skybox, stair materials): they change
textures, materials and colours only, so every physical field of the model and a seeded rollout
stay bit-identical; the steps alternate two materials whose treads and sides differ. No GL is
needed here (the rendered frame is measured in tests/experiments/test_play.py)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import atros_wbc.sim.world as world_module
from atros_wbc.sim.scenarios import make_scenario
from atros_wbc.sim.scene import RISER_RGB, TREAD_RGB, step_levels
from atros_wbc.sim.world import ScenarioWorld

LOOKS_FIELDS = ("geom_rgba", "geom_matid", "mat_", "nmat", "tex_", "ntex", "name", "nnames")
LOOKS_FIELDS += ("nbuffer", "signature")
"""Model fields (names or prefixes) that the looks may change: colours, materials, textures,
the name table that now also holds their names, the buffer size and the structure's hash."""
ROLLOUT_STEPS = 200


def model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array field of ``model`` and of its ``opt`` (copies), by name."""
    out = {}
    for owner, prefix in ((model, ""), (model.opt, "opt.")):
        for name in dir(owner):
            if name.startswith("_"):
                continue
            value = getattr(owner, name)
            if isinstance(value, np.ndarray | int | float) and not callable(value):
                out[prefix + name] = np.array(value, copy=True)
    return out


def rollout(world: ScenarioWorld, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """``qpos``, ``qvel`` after ``ROLLOUT_STEPS`` physics steps from the scenario's start with
    seeded random torques (a fifth of the actuator ranges)."""
    model, data = world.model, mujoco.MjData(world.model)
    data.qpos[:] = world.initial_qpos(np.random.default_rng(0))
    rng = np.random.default_rng(seed)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(ROLLOUT_STEPS):
        data.ctrl[:] = 0.2 * rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    return data.qpos.copy(), data.qvel.copy()


@pytest.mark.parametrize("name", ["stairs", "stairs_down", "slope"])
def test_the_looks_change_no_physics(name, monkeypatch):
    scenario = make_scenario(name, seed=0)
    styled = ScenarioWorld(scenario)
    monkeypatch.setattr(world_module, "decorate_terrain", lambda *args, **kwargs: None)
    plain = ScenarioWorld(scenario)
    assert styled.model.ngeom == plain.model.ngeom and styled.model.nmat > plain.model.nmat
    a, b = model_arrays(plain.model), model_arrays(styled.model)
    assert a.keys() == b.keys()
    changed = {k for k in a if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k])}
    assert changed, "the looks changed nothing"
    assert all(k.startswith(LOOKS_FIELDS) for k in changed), sorted(changed)
    for x, y in zip(rollout(plain), rollout(styled), strict=True):
        assert np.array_equal(x, y)


def test_step_levels_rank_distinct_tops():
    assert step_levels(np.array([0.26, 0.13, 0.39, 0.13 + 1e-9, 0.0])).tolist() == [2, 1, 3, 1, 0]
    assert step_levels(np.zeros(0)).size == 0


def face_colours(model: mujoco.MjModel, texture: int) -> np.ndarray:
    """``(6, 3)`` mean RGB [0, 255] of each face of a cube texture (+x, -x, +y, -y, +z, -z)."""
    w, h = int(model.tex_width[texture]), int(model.tex_height[texture])
    adr, channels = int(model.tex_adr[texture]), int(model.tex_nchannel[texture])
    pixels = model.tex_data[adr : adr + w * h * channels].reshape(6, w * w, channels)
    return pixels[..., :3].mean(axis=1)


@pytest.mark.parametrize("name", ["stairs", "stairs_down"])
def test_steps_alternate_two_materials_with_dark_sides(name):
    world = ScenarioWorld(make_scenario(name, seed=0))
    model, boxes = world.model, world.scenario.terrain.boxes
    ids = [model.geom(f"ground_box_{k}").id for k in range(len(boxes))]
    materials = model.geom_matid[ids]
    levels = step_levels(boxes.top)
    assert len(set(levels)) >= 4  # a flight: several levels
    by_parity: dict[int, int] = {}  # the material follows the level's parity
    for parity, material in zip(levels % 2, materials, strict=True):
        assert by_parity.setdefault(int(parity), int(material)) == material
    assert sorted(by_parity) == [0, 1] and by_parity[0] != by_parity[1]
    rgb = mujoco.mjtTextureRole.mjTEXROLE_RGB
    treads = []
    for material in by_parity.values():
        faces = face_colours(model, int(model.mat_texid[material, rgb]))
        np.testing.assert_allclose(faces[:4], np.round(255 * np.array([RISER_RGB] * 4)))  # sides
        np.testing.assert_array_equal(faces[4], faces[5])  # top and bottom: the tread
        assert np.linalg.norm(faces[4] - faces[0]) > 30.0  # tread and riser apart
        treads.append(faces[4])
    assert np.linalg.norm(treads[0] - treads[1]) > 60.0  # adjacent treads apart
    expected = np.round(255 * np.array(TREAD_RGB))
    np.testing.assert_allclose(sorted(treads, key=np.sum, reverse=True), expected)
    field = model.geom("ground").id
    assert model.geom_matid[field] >= 0 and model.mat_texuniform[model.geom_matid[field]]
    assert any(model.tex_type == mujoco.mjtTexture.mjTEXTURE_SKYBOX)
