"""The PPO update's shortcuts (``atros_wbc.policy.algorithm``) compute what rsl-rl-lib's own
update computes, on one seeded rollout of the stair recipe's settings (16 environments on the
stair curriculum, mirrored mini-batches, mirror loss 1.0, 5 epochs x 4 mini-batches).

Each test restores the same state (networks, optimizers, estimator, torch RNG) taken just
before the first update of a seeded run and runs the update once with a shortcut off (rsl-rl's
own code path) and once with it on:

* ``mirror_once_per_update`` and ``encode_once_per_update`` skip recomputations whose inputs
  are the same objects with the same values: bit-identical (every gradient, loss, parameter).
* ``mirror_loss_from_main_pass`` reads the action means from PPO's main forward pass instead
  of a second pass over the same batch. The forward values are the same (the mirror loss of
  the first mini-batch is bit-identical), but the mirror loss's gradient now joins the PPO
  loss's at the actor's output and goes through the network once, instead of through a
  second copy of the graph whose parameter gradients are added afterwards: the same sum in
  another order, equal to float32 rounding. Tolerances, each with the worst case measured on
  this rollout and at seeds 1-3 (the parameters also at N 256) well inside it:

  - the first mini-batch's gradients (identical parameters in both paths): every tensor's
    largest difference at most ``1e-5`` of its largest entry (measured at most 6e-7, a few
    float32 ulps, eps = 1.2e-7);
  - the update's mean losses: within ``1e-6`` absolute or ``1e-5`` relative (measured at
    most 2e-7 absolute);
  - the parameters after the update's 20 Adam steps: ``rtol 1e-5, atol 1e-5`` (measured at
    most 4.4e-6 absolute). From the second step on the paths start from parameters that
    differ by that rounding, and Adam divides every element's step by its own gradient scale,
    so an element whose gradient nearly cancels carries a relative rounding error far above
    eps into a step of the learning rate's order; the differences therefore reach 1e-6, not
    1e-9, while staying about 700x below the update's largest parameter change (3.1e-3) and
    100x below the median one (4.5e-4).
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
from dataclasses import replace

import pytest
import torch

from atros_wbc.policy.algorithm import PRPNPPO, MainPassSymmetry, MirroredBatch, _EncoderMemo
from atros_wbc.policy.recipes import _STAIRS
from atros_wbc.policy.train import RunSettings, build_runner, train
from tests.policy.test_policy import assert_resumed_identically

SETTINGS = replace(_STAIRS, num_envs=16)
"""The stair recipe's run settings at 16 environments (24 steps each: 384 samples)."""

OLD = {
    "mirror_loss_from_main_pass": False,
    "mirror_once_per_update": False,
    "encode_once_per_update": False,
}
"""rsl-rl-lib's own update (every shortcut off)."""
NEW = dict.fromkeys(OLD, True)
"""The update as training runs it (the defaults)."""


def quiet(fn, *args, **kwargs):
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def rollout():
    """A runner after its first seeded rollout and the state to restore before each update."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as experiments/train.py trains
    runner = quiet(build_runner, SETTINGS, None)
    alg: PRPNPPO = runner.alg
    state = {}
    update = alg.update

    def capture():
        state["alg"] = copy.deepcopy(alg.save())
        state["rng"] = torch.get_rng_state()
        return update()

    alg.update = capture
    quiet(runner.learn, 1)
    del alg.update
    yield alg, state
    torch.set_num_threads(threads)


def run_update(rollout, flags: dict[str, bool]) -> dict:
    """One update from the captured state with ``flags``: its mean losses, every optimizer
    step's gradients (after clipping), every mini-batch's mirror loss, the parameters after
    and counts of the actor MLP's, the encoder's and the augmentation function's calls."""
    alg, state = rollout
    alg.load(copy.deepcopy(state["alg"]), None, True)
    torch.set_rng_state(state["rng"])
    assert isinstance(alg.symmetry, MainPassSymmetry)
    alg.symmetry.mirror_loss_from_main_pass = flags["mirror_loss_from_main_pass"]
    alg.mirror_once_per_update = flags["mirror_once_per_update"]
    alg.encode_once_per_update = flags["encode_once_per_update"]
    params = [p for group in alg.optimizer.param_groups for p in group["params"]]
    grads, mirror_losses = [], []
    counts = {"mlp": 0, "encoder": 0, "mirrored_observations": 0}
    step, compute_loss = alg.optimizer.step, alg.symmetry.compute_loss
    augment = alg.symmetry.data_augmentation_func

    def record_step(*args, **kwargs):
        grads.append([None if p.grad is None else p.grad.clone() for p in params])
        return step(*args, **kwargs)

    def record_loss(*args, **kwargs):
        loss = compute_loss(*args, **kwargs)
        mirror_losses.append(loss.detach().clone())
        return loss

    def count_augment(env, obs=None, actions=None):
        counts["mirrored_observations"] += obs is not None
        return augment(env=env, obs=obs, actions=actions)

    def counter(name):
        def hook(*_):
            counts[name] += 1

        return hook

    hooks = [
        alg._raw_actor.mlp.register_forward_hook(counter("mlp")),
        alg._raw_actor.encoder.register_forward_hook(counter("encoder")),
    ]
    alg.optimizer.step, alg.symmetry.compute_loss = record_step, record_loss
    alg.symmetry.data_augmentation_func = count_augment
    try:
        losses = alg.update()
    finally:
        for hook in hooks:
            hook.remove()
        del alg.optimizer.step, alg.symmetry.compute_loss
        alg.symmetry.data_augmentation_func = augment
        alg.symmetry.mirror_loss_from_main_pass = True
        alg.mirror_once_per_update = alg.encode_once_per_update = True
    estimator = [*alg.target_encoder.parameters(), *alg.prototypes.parameters()]
    return {
        "losses": losses,
        "grads": grads,
        "mirror_losses": mirror_losses,
        "params": [p.detach().clone() for p in (*params, *estimator)],
        "learning_rate": alg.learning_rate,
        "counts": counts,
    }


def assert_bit_identical(a: dict, b: dict) -> None:
    assert a["losses"] == b["losses"]
    assert a["learning_rate"] == b["learning_rate"]
    assert len(a["grads"]) == len(b["grads"]) == 20  # 5 epochs x 4 mini-batches
    for step_a, step_b in zip(a["grads"], b["grads"], strict=True):
        for ga, gb in zip(step_a, step_b, strict=True):
            assert (ga is None and gb is None) or torch.equal(ga, gb)
    pairs = zip(a["mirror_losses"], b["mirror_losses"], strict=True)
    assert all(torch.equal(x, y) for x, y in pairs)
    assert all(torch.equal(x, y) for x, y in zip(a["params"], b["params"], strict=True))


def assert_within_rounding(old: dict, new: dict) -> None:
    """The tolerances of the module docstring."""
    assert torch.equal(old["mirror_losses"][0], new["mirror_losses"][0])
    for ga, gb in zip(old["grads"][0], new["grads"][0], strict=True):
        if ga is None:
            assert gb is None
            continue
        scale = float(ga.abs().max())
        assert float((ga - gb).abs().max()) <= 1e-5 * scale, scale
    assert old["losses"].keys() == new["losses"].keys()
    for key, value in old["losses"].items():
        assert math.isclose(new["losses"][key], value, rel_tol=1e-5, abs_tol=1e-6), key
    for a, b in zip(old["params"], new["params"], strict=True):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)
    assert new["learning_rate"] == old["learning_rate"]  # the same adaptive steps


def test_the_reference_update_is_reproducible(rollout):
    """The harness: the same flags twice give the same update bit for bit."""
    assert_bit_identical(run_update(rollout, OLD), run_update(rollout, OLD))


def test_mirror_loss_from_the_main_pass_equals_the_second_pass_to_rounding(rollout):
    """rsl-rl's mirror loss runs the actor over the augmented batch a second time; the
    shortcut does not (20 fewer actor MLP passes per update) and agrees to float32 rounding."""
    old = run_update(rollout, OLD)
    new = run_update(rollout, {**OLD, "mirror_loss_from_main_pass": True})
    assert_within_rounding(old, new)
    assert old["counts"]["mlp"] - new["counts"]["mlp"] == 20
    assert len(new["mirror_losses"]) == 20 and all(loss > 0 for loss in new["mirror_losses"])


def test_mirroring_once_per_update_is_bit_identical(rollout):
    """Each mini-batch is gathered and mirrored once per update (4 times, not 20)."""
    old = run_update(rollout, OLD)
    new = run_update(rollout, {**OLD, "mirror_once_per_update": True})
    assert_bit_identical(old, new)
    assert old["counts"]["mirrored_observations"] == 20
    assert new["counts"]["mirrored_observations"] == 4


def test_encoding_once_per_update_is_bit_identical(rollout):
    """The detached encoder runs once per mini-batch and update in PPO's epochs (4 times, not
    20); the estimator update after it runs the encoder as before."""
    base = {**NEW, "encode_once_per_update": False}
    old = run_update(rollout, base)
    new = run_update(rollout, NEW)
    assert_bit_identical(old, new)
    assert old["counts"]["encoder"] - new["counts"]["encoder"] == 16


def test_every_shortcut_together_equals_rsl_rls_update_to_rounding(rollout):
    old, new = run_update(rollout, OLD), run_update(rollout, NEW)
    assert_within_rounding(old, new)


def test_the_mirrored_mini_batches_are_rsl_rls(rollout):
    """The generator yields rsl-rl's mini-batches (same permutation, rows and order in every
    epoch), and augmenting one gives what rsl-rl's augmentation gives, field by field."""
    alg, state = rollout
    ours, theirs = [], []
    for generator, out in (
        (alg._mirrored_mini_batches, ours),
        (alg.storage.mini_batch_generator, theirs),
    ):
        torch.set_rng_state(state["rng"])
        for batch in generator(alg.num_mini_batches, alg.num_learning_epochs):
            size = batch.observations.batch_size[0]
            alg.symmetry.augment_batch(batch, size)
            out.append(batch)
    assert len(ours) == len(theirs) == 20
    assert all(isinstance(b, MirroredBatch) for b in ours)
    for a, b in zip(ours, theirs, strict=True):
        assert a.observations.keys() == b.observations.keys()
        for key in b.observations.keys():
            assert torch.equal(a.observations[key], b.observations[key]), key
        for name in ("actions", "values", "advantages", "returns", "old_actions_log_prob"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name
        for pa, pb in zip(a.old_distribution_params, b.old_distribution_params, strict=True):
            assert torch.equal(pa, pb)


def test_the_encoder_memo_recomputes_after_a_change(rollout):
    """A registered history's output is reused only while the encoder is unchanged; another
    tensor (even of equal values) runs the encoder."""
    alg, state = rollout
    actor = alg._raw_actor
    history = alg.storage.observations[actor.history_group][0].clone()
    memo = _EncoderMemo(actor)
    memo.register(history)
    first = memo(history)
    assert memo(history)[0] is first[0]
    assert memo(history.clone())[0] is not first[0]
    weight = actor.encoder.net[0].weight
    with torch.no_grad():
        weight.mul_(1.5)
    try:
        changed = memo(history)
        assert changed[0] is not first[0]
        torch.testing.assert_close(changed[0], actor.encode(history)[0], rtol=0, atol=0)
    finally:
        alg.load(copy.deepcopy(state["alg"]), None, True)


def test_resume_with_the_mirror_loss_is_bit_identical(tmp_path):
    """2 + 2 iterations equal 4 bit for bit with mirrored mini-batches and the mirror loss."""
    settings = RunSettings(
        num_envs=8,
        terrain="flat",
        seed=1,
        save_interval=1,
        num_steps_per_env=8,
        symmetry=True,
        mirror_loss_coef=1.0,
    )
    straight = quiet(train, settings, 4, tmp_path / "a")
    quiet(train, settings, 2, tmp_path / "b")
    resumed = quiet(train, settings, 4, tmp_path / "b", resume=True)
    assert resumed.current_learning_iteration == straight.current_learning_iteration == 4
    networks = ("actor", "critic")
    assert_resumed_identically(straight, resumed, tmp_path, networks, "estimator_velocity_loss")
