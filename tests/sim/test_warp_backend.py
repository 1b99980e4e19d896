"""The Warp backend against the native one on Warp's CPU device: same start, same actions.

MuJoCo Warp computes in float32 and finds contacts with its own narrow phase (a wheel touching
down on a box edge can get two contact points where native MuJoCo finds one), so the two
trajectories agree to float32 precision until the first touchdown and then drift by
millimetres (impacts amplify any difference). The tolerances below are therefore two: tight
(1e-5 in every observation and in the reward) on the steps before any ground contact, and
impact-sized (observed maxima about half of them, seed 3) on every step. Resets (time-outs)
and the randomized per-world model fields must match exactly.

The first run compiles MuJoCo Warp's kernels for the CPU (about 2-3 minutes on two cores,
cached in ~/.cache/warp afterwards), hence ``slow``.
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

from atros_wbc.arrays import is_tensor
from atros_wbc.sim import make_env
from atros_wbc.sim.ground import GROUND_NAME, WINDOW_FIELDS
from atros_wbc.sim.observations import POLICY_DIM, critic_terms, term_slices
from atros_wbc.sim.warp_backend import WORLD_FIELDS

NUM_ENVS = 4
STEPS = 30
EPISODE_STEPS = 20  # episode_length_s 0.4 s at 50 Hz: every environment times out at step 20
SETTINGS = {"terrain": "stairs_up", "seed": 3, "num_threads": 1, "episode_length_s": 0.4}

CONTACT_FREE_OBS = 1e-5  # float32 physics, no contact yet (observed 4e-7)
CONTACT_FREE_REWARD = 1e-5  # observed 2e-6
ANY_POLICY_OBS = 0.35  # policy frame units: joint velocity x 0.05, so 7 rad/s at an impact
ANY_VELOCITY = 0.1  # m/s, the estimator target (base linear velocity, body frame)
ANY_REWARD = 2e-3  # per step (rewards are x dt, clipped at 0)
PLANE_OBS = 1e-4  # on the plane, every step (observed 1.3e-5)
PLANE_CRITIC = 1e-3  # observed 2.5e-4 (contact forces)
PLANE_REWARD = 5e-6  # observed 5.4e-7
GRASS_POLICY_OBS = 1.5  # height field, every step (observed 0.77)
GRASS_VELOCITY = 0.4  # m/s (observed 0.19)
GRASS_REWARD = 0.03  # (observed 0.011)
MEAN_POLICY_OBS = 0.005  # mean |difference| over all steps, worlds and terms


def _rollout(settings: dict) -> tuple[dict, dict, dict, object]:
    """Both backends from the same seed through the same seeded random actions."""
    envs = {b: make_env(NUM_ENVS, backend=b, device="cpu", **settings) for b in ("native", "warp")}
    rng = np.random.default_rng(0)
    records: dict[str, list] = {b: [] for b in envs}
    fields = {}
    for step in range(STEPS):
        if step == 1:  # after the first upload: what the device holds for every world
            fields = {
                name: (
                    np.stack([getattr(m, name) for m in envs["warp"].sim.models]),
                    envs["warp"].sim._fields[name].numpy().copy(),
                )
                for name in ("geom_friction", "body_mass", "actuator_gainprm", "geom_pos")
            }
        action = np.clip(rng.normal(0.0, 0.5, (NUM_ENVS, 16)), -1.0, 1.0)
        for backend, env in envs.items():
            obs, reward, done, _ = env.step(torch.from_numpy(action.astype(np.float32)))
            records[backend].append(
                {
                    **{k: v.numpy().copy() for k, v in obs.items()},
                    "reward": reward.numpy().copy(),
                    "done": done.numpy().copy(),
                }
            )
    fields["hfield_geom"] = envs["warp"].sim.models[0].geom(GROUND_NAME).id
    types = {b: env._terrain_types(np.arange(NUM_ENVS)) for b, env in envs.items()}
    for env in envs.values():
        env.close()
    return records, fields, types, envs["native"].cfg


@pytest.fixture(scope="module")
def rollouts():
    return _rollout(SETTINGS)


def _stack(records, key):
    return np.stack([r[key] for r in records])


@pytest.mark.slow
def test_warp_resets_with_the_native_backend_on_a_stair_tile(rollouts):
    records, _, types, _ = rollouts
    assert types["warp"] == types["native"] == ["stairs_up"] * NUM_ENVS
    done_native, done_warp = _stack(records["native"], "done"), _stack(records["warp"], "done")
    assert np.array_equal(done_native, done_warp)
    assert done_native[EPISODE_STEPS - 1].all()  # the time-out reset of every world
    assert done_native.sum() == NUM_ENVS


@pytest.mark.slow
def test_warp_uploads_the_randomized_per_world_fields(rollouts):
    _, fields, _, _ = rollouts
    fields = dict(fields)
    hfield = fields.pop("hfield_geom")
    for name, (host, device) in fields.items():
        assert name in WORLD_FIELDS
        host = host.reshape(device.shape)
        if name == "geom_pos":  # the whole-map height field keeps its own pose on the device
            host, device = np.delete(host, hfield, axis=1), np.delete(device, hfield, axis=1)
        np.testing.assert_allclose(device, host, rtol=1e-6, atol=1e-6, err_msg=name)
    friction = fields["geom_friction"][0][:, -1, 0]  # a ground geom, one value per world
    assert np.unique(friction).size == NUM_ENVS  # randomized per world


@pytest.mark.slow
def test_warp_observations_and_rewards_match_native(rollouts):
    records, _, _, cfg = rollouts
    critic = term_slices(critic_terms(cfg.observations), POLICY_DIM)
    native, warp = records["native"], records["warp"]
    contact = np.zeros((STEPS, NUM_ENVS), dtype=bool)  # ground contact in either backend
    for rec in (native, warp):
        obs = _stack(rec, "critic")
        contact |= obs[:, :, critic["wheel_contact"]].any(axis=2)
        contact |= obs[:, :, critic["body_collision"]].any(axis=2)
    # (step, world) rows whose episode has had no contact yet; the observation after a reset
    # (step EPISODE_STEPS - 1) starts the second episode
    untouched = np.zeros_like(contact)
    for start, stop in ((0, EPISODE_STEPS - 1), (EPISODE_STEPS - 1, STEPS)):
        untouched[start:stop] = np.logical_and.accumulate(~contact[start:stop], axis=0)
    reward_untouched = untouched.copy()  # a step's reward reads the state before any reset
    reward_untouched[1:] &= untouched[:-1]
    assert untouched.sum() >= 8 and contact.sum() >= 60  # both regimes are covered
    error = {
        key: np.abs(_stack(native, key) - _stack(warp, key))
        for key in ("policy", "history", "critic", "velocity_target", "reward")
    }
    for key in ("policy", "history", "critic", "velocity_target"):
        assert error[key][untouched].max() < CONTACT_FREE_OBS, key
    assert error["reward"][reward_untouched].max() < CONTACT_FREE_REWARD
    assert error["policy"].max() < ANY_POLICY_OBS
    assert error["velocity_target"].max() < ANY_VELOCITY
    assert error["reward"].max() < ANY_REWARD
    assert error["policy"].mean() < MEAN_POLICY_OBS


@pytest.mark.slow
def test_warp_worlds_past_their_constraint_allocation_reset_as_diverged():
    env = make_env(2, backend="warp", device="cpu", **SETTINGS)
    zeros = torch.zeros(2, 16)
    for _ in range(8):  # onto the ground: every world has contact rows
        env.step(zeros)
    rows = env.sim._nefc.numpy().copy()
    assert (rows > 8).all()
    env.sim.njmax = 8  # as if 8 rows per world had been allocated
    _, _, done, extras = env.step(zeros)
    assert extras["terminal"]["diverged"].all() and done.all()
    assert extras["log"]["/faults/diverged_resets"] == 2.0
    env.sim.njmax = rows.max() + 100
    _, _, done, extras = env.step(zeros)
    assert not extras["terminal"]["diverged"].any()
    env.close()


@pytest.mark.slow
def test_warp_matches_native_on_the_plane_to_float32_through_contacts():
    """On the plane both narrow phases find the same wheel contacts: the backends agree to
    float32 precision on every step, touchdowns and the reset included."""
    records, _, _, _ = _rollout({**SETTINGS, "terrain": "flat"})
    native, warp = records["native"], records["warp"]
    assert np.array_equal(_stack(native, "done"), _stack(warp, "done"))
    error = {
        key: np.abs(_stack(native, key) - _stack(warp, key)).max()
        for key in ("policy", "critic", "velocity_target", "reward")
    }
    assert error["policy"] < PLANE_OBS and error["velocity_target"] < PLANE_OBS
    assert error["critic"] < PLANE_CRITIC  # contact forces x 0.01: 0.1 N
    assert error["reward"] < PLANE_REWARD


@pytest.mark.slow
def test_warp_height_field_contacts_lie_on_the_native_ones():
    """The whole-map height field is the native window's surface: on a grass tile the deepest
    Warp contact of every wheel touching it lies within 2 mm of one of the native contacts at
    the same state. (The sets differ otherwise: MuJoCo Warp keeps at most 4 contacts of a
    geom pair with a height field, native MuJoCo every prism's; shallow ones can be missing.)"""
    env = make_env(2, backend="warp", device="cpu", **{**SETTINGS, "terrain": "grass"})
    matched = 0
    for _ in range(3):
        env.step(torch.zeros(2, 16))
        d = env.sim._d
        count = int(d.nacon.numpy()[0])
        world, geom = d.contact.worldid.numpy()[:count], d.contact.geom.numpy()[:count]
        pos, dist = d.contact.pos.numpy()[:count], d.contact.dist.numpy()[:count]
        for e in range(2):
            model = env.sim.models[e]
            data = mujoco.MjData(model)
            state = env.sim.state[e].numpy()
            mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            mujoco.mj_forward(model, data)
            native = np.array([c.pos for c in data.contact]).reshape(-1, 3)
            for pair in {tuple(g) for g in geom[world == e]}:
                rows = np.flatnonzero((world == e) & (geom == pair).all(axis=1))
                deepest = pos[rows[np.argmin(dist[rows])]]
                assert np.linalg.norm(native - deepest, axis=1).min() < 2e-3
                matched += 1
    env.close()
    assert matched >= 4


@pytest.mark.slow
def test_warp_on_a_height_field_stays_near_native_within_the_episode():
    """On grass the contact sets differ (at most 4 Warp contacts per pair with a height field),
    so the trajectories part from the first touchdown; over 30 steps they stay within bounds
    of about twice the measured differences, and the resets coincide."""
    records, _, types, _ = _rollout({**SETTINGS, "terrain": "grass"})
    assert types["warp"] == ["grass"] * NUM_ENVS
    native, warp = records["native"], records["warp"]
    assert np.array_equal(_stack(native, "done"), _stack(warp, "done"))
    error = {
        key: np.abs(_stack(native, key) - _stack(warp, key)).max()
        for key in ("policy", "velocity_target", "reward")
    }
    assert error["policy"] < GRASS_POLICY_OBS
    assert error["velocity_target"] < GRASS_VELOCITY
    assert error["reward"] < GRASS_REWARD


@pytest.mark.slow
def test_the_warp_step_path_reads_back_only_the_pose_and_the_masks(monkeypatch):
    """On the Warp backend the state, rewards, terminations and observations are computed from
    tensors on the device: in a step without resets the host reads back the base pose
    (position and orientation, 7 numbers a world), the fall and fault masks, the episode
    lengths, the logged speed error (one number each a world) and the contact pool's peak,
    never the ``(N, decimation, state + sensors)`` block the physics produces."""
    env = make_env(NUM_ENVS, backend="warp", device="cpu", **SETTINGS)
    zeros = torch.zeros(NUM_ENVS, 16)
    env.step(zeros)
    on_device = (env.sim.substep_sensors, env.state.base_pos, env.state.wheel_riser, env.actions)
    assert all(is_tensor(a) for a in (*on_device, env.history, env.episode_sums["termination"]))
    block = env.sim.substep_state.numel() + env.sim.substep_sensors.numel()
    moved: list[int] = []
    for method in ("cpu", "tolist"):  # (on a CUDA device .numpy() needs .cpu() first)
        real = getattr(torch.Tensor, method)

        def spy(self, *args, _real=real, **kwargs):
            moved.append(self.numel())
            return _real(self, *args, **kwargs)

        monkeypatch.setattr(torch.Tensor, method, spy)
    _, _, done, _ = env.step(zeros)
    monkeypatch.undo()
    assert not done.any()
    assert max(moved) <= 4 * NUM_ENVS  # the orientation, the largest
    assert sum(moved) <= 11 * NUM_ENVS + 1 < block
    env.close()


def _holds_array(value) -> bool:
    if isinstance(value, np.ndarray):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_array(v) for v in value)
    if isinstance(value, dict):
        return any(_holds_array(v) for v in value.values())
    return False


class _HostArraySpy(TorchFunctionMode):
    """Records every torch operation handed a NumPy array, but for the explicit copies to the
    device and indexing with host indices (both work on a CUDA device; an arithmetic operation
    between a host array and a CUDA tensor does not)."""

    ALLOWED = ("as_tensor", "from_numpy", "tensor", "__getitem__", "__setitem__")

    def __init__(self) -> None:
        super().__init__()
        self.mixed: list[str] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", str(func))
        if name not in self.ALLOWED and (_holds_array(args) or _holds_array(kwargs)):
            self.mixed.append(name)
        return func(*args, **kwargs)


@pytest.mark.slow
def test_the_warp_step_path_never_mixes_host_arrays_into_device_operations(monkeypatch):
    """What the CPU device cannot show by itself: on a CUDA device a NumPy array meeting a
    device tensor in an operation fails (or silently copies per call). Over 22 steps, the
    time-out reset of every world at step 20 included, no torch operation receives a host
    array and NumPy never converts a tensor (``__array__``), so the step path is the same on
    ``cuda:0``: host values reach it only through explicit copies."""
    env = make_env(NUM_ENVS, backend="warp", device="cpu", **SETTINGS)
    zeros = torch.zeros(NUM_ENVS, 16)
    env.step(zeros)
    converted: list[int] = []
    real = torch.Tensor.__array__

    def spy(self, *args, **kwargs):
        converted.append(self.numel())
        return real(self, *args, **kwargs)

    spy_mode = _HostArraySpy()
    with spy_mode:
        monkeypatch.setattr(torch.Tensor, "__array__", spy)
        resets = 0
        for _ in range(22):
            resets += int(env.step(zeros)[2].sum())
        monkeypatch.undo()
    # the probe sees a mix when there is one
    with _HostArraySpy() as probe, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # NumPy's own deprecation note on the mixed operation
        _ = torch.ones(2) - np.ones(2)
    assert probe.mixed
    assert resets == NUM_ENVS
    assert spy_mode.mixed == [] and converted == []
    env.close()


@pytest.mark.slow
def test_a_moved_box_window_reaches_the_device():
    """Moving a world's box window uploads just the window's fields (``WINDOW_FIELDS``) of
    that world, and with them the world positions of its ground geoms: afterwards every
    per-world field on the device equals the host models again, and the re-posed pool geoms
    sit where the host put them."""
    env = make_env(2, backend="warp", device="cpu", **SETTINGS)
    env.step(torch.zeros(2, 16))
    sim, ground = env.sim, env.ground
    before = {name: sim._fields[name].numpy().copy() for name in WORLD_FIELDS}
    moved = np.array([1])
    ground.recenter_boxes(moved, ground.box_center[moved] + 0.5)
    sim.models_changed(moved, WINDOW_FIELDS)
    assert [n for n, d in sim._dirty.items() if d.any()] == [
        n for n in WORLD_FIELDS if n in WINDOW_FIELDS
    ]
    sim._upload_models()
    both = np.arange(2)
    changed = set()
    for name in WORLD_FIELDS:
        device = sim._fields[name].numpy()
        host = sim._host_rows(name, both).reshape(device.shape)
        np.testing.assert_allclose(device, host, rtol=1e-6, atol=1e-6, err_msg=name)
        if not np.array_equal(device, before[name]):
            changed.add(name)
    assert changed and changed <= set(WINDOW_FIELDS)
    np.testing.assert_array_equal(sim._fields["geom_pos"].numpy()[0], before["geom_pos"][0])
    pool = ground.geom_ids(sim.models[1])[1:]
    model = sim.models[1]
    expected = model.body_pos[model.geom_bodyid[pool]] + model.geom_pos[pool]
    np.testing.assert_allclose(sim._geom_xpos.numpy()[1][pool], expected, atol=1e-6)
    env.close()
