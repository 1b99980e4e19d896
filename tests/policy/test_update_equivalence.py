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

``learner_threads`` (the update on 2 torch threads, the rollout on 1) changes no code path but
the order of float32 additions that torch splits across threads: reductions over at least
32,768 elements (its grain size) add each thread's partial sum, so results differ from one
thread by rounding wherever such a reduction feeds a result. Measured on the stair recipe's
own iteration (256 environments: mini-batches of 1,536 samples, whose Sinkhorn sums over
32 x 1,536 scores, for one, are such reductions) at seeds 0-3: the actor's and critic's
parameters and PPO's losses came out bit-identical (MKL's matrix products, threaded too,
apparently split their output, not the sums inside), the estimator's parameters (encoder,
target encoder, prototypes) differed by at most 3.7e-7 after its 20 Adam steps, its mean
losses by at most 4.8e-8 absolute (the swap loss, about 5) and 6e-7 relative (the
policy-drift KL, about 7e-4); at 16, 64 and 128 environments (seed 0) no reduction is large
enough to be split and both counts agree bit for bit, so this test runs the recipe's 256. The
test allows the tolerances above for the same reason (rounding carried through Adam's
per-element normalization): parameters ``rtol 1e-5, atol 1e-5`` (27x the worst measured),
losses ``1e-5`` relative or ``1e-6`` absolute (20x the worst measured). At a fixed count the
split is fixed, so two updates from one state are bit-identical and a resumed run, which keeps
its count (``run.json``), equals one that ran straight through. The two-thread tests run in a
subprocess with ``OMP_WAIT_POLICY=PASSIVE``, as ``experiments/train.py`` trains: a test process
may have imported torch with spinning OpenMP threads, which made two-thread updates 4-25x
slower while another process held a core.
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import io
import json
import math
import os
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from atros_wbc.policy.algorithm import (
    PRPNPPO,
    MainPassSymmetry,
    MirroredBatch,
    _EncoderMemo,
    torch_threads,
)
from atros_wbc.policy.recipes import HYBRID
from atros_wbc.policy.train import (
    LEARNER_THREADS_BEFORE,
    RunSettings,
    build_runner,
    openmp_spin_waits,
    saved_settings,
    train,
)
from tests.policy.test_policy import assert_resumed_identically

ROOT = Path(__file__).resolve().parents[2]

SETTINGS = replace(HYBRID.stages[0].settings, num_envs=16, learner_threads=1)
"""The stair recipe's run settings at 16 environments (24 steps each: 384 samples), the update
on one torch thread."""
RECIPE_SIZE = replace(HYBRID.stages[0].settings, num_envs=256, learner_threads=1)
"""The stair recipe's run settings at its own 256 environments (6,144 samples per rollout)."""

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


def first_update_state(settings: RunSettings) -> tuple[PRPNPPO, dict]:
    """A runner's algorithm after the first seeded rollout of ``settings`` (torch on one
    thread, as experiments/train.py runs the rollout) and the state to restore before each
    update: networks, optimizers, estimator (``"alg"``) and the torch RNG (``"rng"``)."""
    torch.set_num_threads(1)
    runner = quiet(build_runner, settings, None)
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
    return alg, state


@pytest.fixture(scope="module")
def rollout():
    """A runner after its first seeded rollout and the state to restore before each update."""
    threads = torch.get_num_threads()
    yield first_update_state(SETTINGS)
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


# --- learner threads ----------------------------------------------------------------------------
def compare_learner_threads(out: str) -> None:
    """One update of the stair recipe's first seeded iteration (:data:`RECIPE_SIZE`) from the
    same state on 1, 2 and again 2 learner threads; saves (``torch.save`` to ``out``) per run
    the mean losses, every network and estimator parameter, the learning rate, the torch
    thread counts seen at each optimizer step (PPO's and the estimator's) and the count after
    the update. Run by :func:`test_two_learner_threads_equal_one_to_float32_rounding` in a
    subprocess whose OpenMP threads wait passively."""
    alg, state = first_update_state(RECIPE_SIZE)
    runs = {}
    for name, threads in (("one", 1), ("two", 2), ("two_again", 2)):
        alg.load(copy.deepcopy(state["alg"]), None, True)
        torch.set_rng_state(state["rng"])
        alg.learner_threads = threads
        seen: set[int] = set()
        optimizers = (alg.optimizer, alg.estimator_optimizer)
        steps = [opt.step for opt in optimizers]

        def recorder(step, seen=seen):
            def record(*args, **kwargs):
                seen.add(torch.get_num_threads())
                return step(*args, **kwargs)

            return record

        for opt, step in zip(optimizers, steps, strict=True):
            opt.step = recorder(step)
        try:
            losses = alg.update()
        finally:
            for opt in optimizers:
                del opt.step
        saved = alg.save()
        params = {
            **{f"actor.{k}": v for k, v in saved["actor_state_dict"].items()},
            **{f"critic.{k}": v for k, v in saved["critic_state_dict"].items()},
            **{
                f"{part}.{k}": v
                for part in ("target_encoder", "prototypes")
                for k, v in saved["estimator_state_dict"][part].items()
            },
        }
        runs[name] = {
            "losses": losses,
            "params": {k: v.detach().clone() for k, v in params.items()},
            "learning_rate": alg.learning_rate,
            "threads_in_update": seen,
            "threads_after": torch.get_num_threads(),
        }
    torch.save(runs, out)


def run_passively(call: str) -> None:
    """Run ``call`` (a call of this module's functions, as Python source) in a fresh Python
    whose OpenMP threads wait passively (``OMP_WAIT_POLICY=PASSIVE`` before torch loads, as
    ``experiments/train.py`` trains); fails the test with its traceback if it raises."""
    code = f"import tests.policy.test_update_equivalence as m; m.{call}"
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-4000:]


@pytest.mark.slow
def test_two_learner_threads_equal_one_to_float32_rounding(tmp_path):
    """The stair recipe's first update on 2 torch threads equals the 1-thread update within
    the module docstring's tolerances, and repeats bit for bit on 2 threads; the update ran on
    the count asked for and handed 1 back."""
    out = tmp_path / "runs.pt"
    run_passively(f"compare_learner_threads({str(out)!r})")
    runs = torch.load(out, weights_only=False)
    one, two, again = runs["one"], runs["two"], runs["two_again"]
    assert one["threads_in_update"] == {1}
    assert two["threads_in_update"] == again["threads_in_update"] == {2}
    assert one["threads_after"] == two["threads_after"] == again["threads_after"] == 1
    # a fixed count: the same split of every reduction, bit for bit
    assert two["losses"] == again["losses"]
    assert two["params"].keys() == again["params"].keys()
    for key, value in two["params"].items():
        assert torch.equal(value, again["params"][key]), key
    # one thread against two: float32 rounding (module docstring)
    assert one["losses"].keys() == two["losses"].keys()
    for key, value in one["losses"].items():
        assert math.isclose(two["losses"][key], value, rel_tol=1e-5, abs_tol=1e-6), key
    assert one["params"].keys() == two["params"].keys()
    for key, value in one["params"].items():
        torch.testing.assert_close(two["params"][key], value, rtol=1e-5, atol=1e-5, msg=key)
    assert two["learning_rate"] == one["learning_rate"]  # the same adaptive steps


def resume_on_two_threads(folder: str) -> None:
    """The body of :func:`test_learner_threads_switch_the_update_only_and_a_resume_keeps_them`
    (run by it in a passive subprocess), training in ``folder``."""
    folder_path = Path(folder)
    seen: dict[str, set[int]] = {"act": set(), "update": set()}
    act, update = PRPNPPO.act, PRPNPPO._update

    def recording_act(self, *args, **kwargs):
        seen["act"].add(torch.get_num_threads())
        return act(self, *args, **kwargs)

    def recording_update(self):
        seen["update"].add(torch.get_num_threads())
        return update(self)

    PRPNPPO.act, PRPNPPO._update = recording_act, recording_update
    settings = RunSettings(
        num_envs=8, terrain="flat", seed=2, save_interval=1, num_steps_per_env=8, learner_threads=2
    )
    straight = quiet(train, settings, 4, folder_path / "a")
    assert seen == {"act": {1}, "update": {2}}, seen
    assert torch.get_num_threads() == 1
    quiet(train, settings, 2, folder_path / "b")
    record = json.loads((folder_path / "b" / "run.json").read_text())
    assert record["settings"]["learner_threads"] == 2
    resumed = quiet(train, RunSettings(), 4, folder_path / "b", resume=True)
    assert resumed.alg.learner_threads == 2
    assert resumed.current_learning_iteration == straight.current_learning_iteration == 4
    networks = ("actor", "critic")
    assert_resumed_identically(straight, resumed, folder_path, networks, "estimator_velocity_loss")
    # a run.json written before the setting existed: its run trained on one thread
    del record["settings"]["learner_threads"]
    (folder_path / "b" / "run.json").write_text(json.dumps(record))
    older = quiet(train, RunSettings(learner_threads=2), 5, folder_path / "b", resume=True)
    assert older.alg.learner_threads == LEARNER_THREADS_BEFORE == 1


def test_learner_threads_switch_the_update_only_and_a_resume_keeps_them(tmp_path):
    """With ``learner_threads=2`` the rollout's inference runs on 1 torch thread and the
    update (PPO and the estimator) on 2; ``run.json`` holds the count, a resume takes it from
    there (whatever settings it is handed) and continues bit for bit (2 + 2 iterations equal
    4); a ``run.json`` from before the setting resumes on 1 thread. At 8 environments (the
    settings' path; that a split update repeats bit for bit is checked at 256 above). In a
    passive subprocess: in a test process whose OpenMP threads spin, this test took 60 s
    instead of 2 beside another job."""
    run_passively(f"resume_on_two_threads({str(tmp_path)!r})")


def test_saved_settings_fill_learner_threads_of_older_runs():
    record = {"variant": "hybrid", "num_envs": 8}
    assert saved_settings(record).learner_threads == 1
    assert saved_settings({**record, "learner_threads": 2}).learner_threads == 2
    with pytest.raises(ValueError, match="learner_threads"):
        RunSettings(learner_threads=0)
    with pytest.raises(ValueError, match="learner_threads"):
        PRPNPPO.__init__(object.__new__(PRPNPPO), None, None, None, learner_threads=0)


def test_torch_threads_restores_the_count_after_an_error():
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with pytest.raises(KeyError), torch_threads(2):
            assert torch.get_num_threads() == 2
            raise KeyError("inside")
        assert torch.get_num_threads() == 1
        with torch_threads(None):
            assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)


def test_more_learner_threads_warn_unless_openmp_waits_passively(tmp_path, monkeypatch):
    settings = RunSettings(num_envs=4, terrain="flat", num_steps_per_env=4, learner_threads=2)
    threads = torch.get_num_threads()
    try:
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
        assert openmp_spin_waits()
        with pytest.warns(RuntimeWarning, match="OMP_WAIT_POLICY"):
            quiet(train, settings, 0, tmp_path / "a")
        monkeypatch.setenv("OMP_WAIT_POLICY", "passive")
        assert not openmp_spin_waits()
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            quiet(train, settings, 0, tmp_path / "b")
    finally:
        torch.set_num_threads(threads)


def test_the_train_script_refuses_other_learner_threads_for_a_resume(tmp_path, monkeypatch):
    """A resumed run keeps its run.json's count: ``--learner-threads`` with ``--resume`` (or
    ``--recipe``, whose stages carry their own) is an error, before anything is read."""
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")  # the script's own default, kept
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))
    script = importlib.import_module("train")
    for args in (["--resume", str(tmp_path)], ["--recipe", "tiny"]):
        assert script.main([*args, "--learner-threads", "2"]) == 2
    assert list(tmp_path.iterdir()) == []
