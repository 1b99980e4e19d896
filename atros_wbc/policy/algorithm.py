"""PPO with the PRPN estimator losses, as an extension of rsl-rl-lib's PPO.

After the PPO update of every iteration the estimator is trained on the rollout just
collected (same epochs and mini-batches as PPO, its own Adam optimizer):

* velocity loss: MSE between the predicted and the true base velocity (group
  ``velocity_target``) of the same step;
* representation loss for ``z``: HIMLoco's swapped-prediction contrastive objective. A target
  encoder embeds the *next* state (the next step's clean observation and true velocity, taken
  from the ``critic`` group); both embeddings are assigned to learnable prototypes with
  Sinkhorn-Knopp, and each view predicts the other's assignment (SwAV). Pairs that cross an
  episode end are masked out.

The target encoder, prototypes and estimator optimizer are saved with the algorithm state.

The PPO update with symmetry augmentation (the stair recipe's mirrored mini-batches and mirror
loss) computes what rsl-rl-lib's ``PPO.update`` computes, with three recomputations left out
(each has its own switch, True by default, and an equivalence test in
``tests/policy/test_update_equivalence.py``):

* ``mirror_loss_from_main_pass`` (:class:`MainPassSymmetry`): rsl-rl's ``Symmetry.compute_loss``
  runs the actor a second time over the augmented mini-batch for the action means the main
  forward pass of ``PPO.update`` has just computed on the same batch (the Gaussian's mean *is*
  the actor's deterministic output); the loss reads them from the main pass instead. Losses
  and gradients are the same sums (the mirror loss's gradient reaches the actor through the
  main pass's graph instead of a second one), so they agree to float32 rounding.
* ``mirror_once_per_update`` (:meth:`PRPNPPO._mirrored_mini_batches`): rsl-rl's generator cuts
  the rollout into the same mini-batches in every epoch (one permutation per update), and the
  symmetry extension mirrors each one again in every epoch; here each mini-batch is gathered
  and mirrored once per update and handed to every epoch. Bit-identical.
* ``encode_once_per_update`` (:class:`_EncoderMemo`): with the encoder detached from PPO's loss
  (``PRPNActor.detach_encoder``) the PPO update never changes the encoder or the normalizer,
  so the encoder's ``(v, z)`` on a mini-batch is the same in every epoch; it is computed in the
  first and reused (checked: the same input tensor, and no encoder parameter or normalizer
  buffer replaced or written in place since). Bit-identical.

``learner_threads`` (:func:`torch_threads`): the whole update (PPO, the estimator and its
policy-drift probe) runs on that many torch intra-op threads, the rollout on the count set
outside it (one in training: the physics pool has the cores then). Float32 reductions split
across threads add in another order, so the update differs from the one-thread update by
rounding (``tests/policy/test_update_equivalence.py`` states the tolerance); at a fixed count
it is deterministic, and a resumed run keeps its count (``run.json``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.algorithms import PPO
from rsl_rl.extensions import Symmetry
from rsl_rl.modules import MLP
from rsl_rl.modules.distribution import GaussianDistribution
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from atros_wbc.policy.prpn import PRPNActor
from atros_wbc.profiling import section

PROBE_SAMPLES = 2048
"""Rollout samples on which the policy change of the estimator update is measured."""


@contextlib.contextmanager
def torch_threads(count: int | None) -> Iterator[None]:
    """torch's intra-op thread count set to ``count`` for the block and the previous count
    restored after it (also when the block raises); None leaves the count as it is."""
    previous = torch.get_num_threads()
    if count is None or count == previous:
        yield
        return
    if count < 1:
        raise ValueError(f"torch thread count must be >= 1, got {count}")
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def sinkhorn(scores: torch.Tensor, epsilon: float = 0.05, iterations: int = 3) -> torch.Tensor:
    """Balanced soft assignment ``(B, K)`` of ``B`` samples to ``K`` prototypes."""
    q = torch.exp((scores - scores.max()) / epsilon).T  # (K, B)
    q /= q.sum()
    k, b = q.shape
    for _ in range(iterations):
        q /= q.sum(dim=1, keepdim=True) * k
        q /= q.sum(dim=0, keepdim=True) * b
    return (q * b).T


class MirroredBatch(RolloutStorage.Batch):
    """A mini-batch whose symmetry augmentation is made already: ``augmented`` holds the
    observations and actions followed by their mirror, as the augmentation function returns
    them (``observations`` is the first slice of ``augmented[0]``)."""

    augmented: tuple[TensorDict, torch.Tensor] | None = None


class MainPassSymmetry(Symmetry):
    """rsl-rl-lib's symmetry extension, computing the same augmentation and mirror loss with
    less work.

    * :meth:`augment_batch` takes a :class:`MirroredBatch`'s ready augmentation instead of
      mirroring the mini-batch again (any other batch is augmented as rsl-rl does).
    * :meth:`compute_loss` (with data augmentation and :attr:`mirror_loss_from_main_pass`)
      reads the action means of the main forward pass of ``PPO.update``, which evaluated the
      actor on exactly the augmented batch the rsl-rl loss evaluates it on a second time.
    """

    mirror_loss_from_main_pass: bool = True
    """False: rsl-rl's own mirror loss (a second actor pass); the equivalence tests' reference."""

    @classmethod
    def of(cls, symmetry: Symmetry) -> MainPassSymmetry:
        """The extension configured as ``symmetry`` (same environment, function, flags)."""
        return cls(
            env=symmetry.env,
            data_augmentation_func=symmetry.data_augmentation_func,
            use_data_augmentation=symmetry.use_data_augmentation,
            use_mirror_loss=symmetry.use_mirror_loss,
            mirror_loss_coeff=symmetry.mirror_loss_coeff,
        )

    def augment_batch(self, batch: RolloutStorage.Batch, original_batch_size: int) -> None:
        """Augment ``batch`` in place (rsl-rl's layout: the originals, then their mirror; the
        rollout tensors repeated to match)."""
        augmented = getattr(batch, "augmented", None)
        if augmented is None or not self.use_data_augmentation:
            super().augment_batch(batch, original_batch_size)
            return
        batch.observations, batch.actions = augmented
        copies = batch.observations.batch_size[0] // original_batch_size
        batch.old_actions_log_prob = batch.old_actions_log_prob.repeat(copies, 1)
        batch.values = batch.values.repeat(copies, 1)
        batch.advantages = batch.advantages.repeat(copies, 1)
        batch.returns = batch.returns.repeat(copies, 1)

    def compute_loss(
        self, actor: nn.Module, batch: RolloutStorage.Batch, original_batch_size: int
    ) -> torch.Tensor:
        """rsl-rl's mirror loss: the mean squared difference between the actor's action means
        on the mirrored observations and the mirror of its means on the originals (the latter
        a constant). Called by ``PPO.update`` right after its main forward pass on the
        augmented batch, whose Gaussian means are those action means, in the loss's graph."""
        distribution = getattr(actor, "distribution", None)
        if not (
            self.mirror_loss_from_main_pass
            and self.use_data_augmentation
            and isinstance(distribution, GaussianDistribution)
        ):
            return super().compute_loss(actor, batch, original_batch_size)
        means = actor.output_mean  # the main pass's deterministic output, with its graph
        rows = batch.observations.batch_size[0]
        if means.shape[0] != rows:
            raise RuntimeError(
                f"the actor's last output has {means.shape[0]} rows, the augmented batch {rows}:"
                " compute_loss must follow PPO's forward pass on the batch"
            )
        with torch.no_grad():  # rsl-rl detaches the mirrored means: they are the target
            _, mirrored = self.data_augmentation_func(
                env=self.env, obs=None, actions=means[:original_batch_size]
            )
        loss = F.mse_loss(means[original_batch_size:], mirrored[original_batch_size:])
        return loss if self.use_mirror_loss else loss.detach()


class _EncoderMemo:
    """``PRPNActor.encode`` that computes each registered history tensor's ``(v, z)`` once.

    Valid only while the encoder's outputs are detached from the loss being optimized (the
    actor's ``detach_encoder``: PPO's update), as a cached output carries no graph. A cached
    output is returned only for the very tensor registered (:meth:`register`) and only while
    that tensor, every encoder parameter and buffer and the shared normalizer's buffers are
    the same objects, unwritten (``Tensor._version``) since it was computed; otherwise, and for
    any tensor not registered, the encoder runs as usual."""

    def __init__(self, actor: PRPNActor) -> None:
        self.actor = actor
        self.encode = actor.encode  # the bound method
        self._entries: dict[int, tuple[torch.Tensor, tuple | None, object]] = {}

    def register(self, history: torch.Tensor) -> None:
        """Remember the encoder's output on ``history`` from its first call on."""
        self._entries[id(history)] = (history, None, None)

    def _state(self, history: torch.Tensor) -> tuple:
        tensors = (
            history,
            *self.actor.encoder.parameters(),
            *self.actor.encoder.buffers(),
            *self.actor.obs_normalizer.buffers(),
        )
        return tuple((id(t), t._version) for t in tensors)

    def __call__(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        entry = self._entries.get(id(history))
        if entry is None or entry[0] is not history:
            return self.encode(history)
        state = self._state(history)
        if entry[1] != state:
            with torch.no_grad():
                output = self.encode(history)
            self._entries[id(history)] = (history, state, output)
            return output
        return entry[2]  # type: ignore[return-value]


class PRPNPPO(PPO):
    """rsl-rl PPO plus the estimator update; the actor must be a :class:`PRPNActor`."""

    def __init__(
        self,
        actor: PRPNActor,
        critic,
        storage,
        estimator_learning_rate: float = 1e-3,
        velocity_loss_coef: float = 1.0,
        swap_loss_coef: float = 1.0,
        num_prototypes: int = 32,
        temperature: float = 0.1,
        target_group: str = "critic",
        target_frame_dim: int = 57,
        velocity_group: str = "velocity_target",
        mirror_loss_from_main_pass: bool = True,
        mirror_once_per_update: bool = True,
        encode_once_per_update: bool = True,
        learner_threads: int | None = None,
        **kwargs,
    ) -> None:
        if learner_threads is not None and learner_threads < 1:
            raise ValueError(f"learner_threads must be >= 1, got {learner_threads}")
        super().__init__(actor, critic, storage, **kwargs)
        if not isinstance(actor, PRPNActor):
            raise TypeError("PRPNPPO needs a PRPNActor")
        if self.symmetry is not None:
            self.symmetry = MainPassSymmetry.of(self.symmetry)
            self.symmetry.mirror_loss_from_main_pass = mirror_loss_from_main_pass
        self.mirror_once_per_update = mirror_once_per_update
        """Gather and mirror each mini-batch once per update, not once per epoch."""
        self.encode_once_per_update = encode_once_per_update
        """Compute the detached encoder's ``(v, z)`` on each mini-batch once per update."""
        self.learner_threads = learner_threads
        """torch intra-op threads of :meth:`update` (None: the count set outside it)."""
        self._encoder_memo: _EncoderMemo | None = None  # during an update (_update_shortcuts)
        latent = actor.latent_dim
        self.velocity_group, self.target_group = velocity_group, target_group
        self.target_frame_dim = target_frame_dim
        self.target_encoder = MLP(target_frame_dim + 3, latent, [128, 64], "elu").to(self.device)
        self.prototypes = nn.Embedding(num_prototypes, latent).to(self.device)
        self.temperature = temperature
        self.velocity_loss_coef, self.swap_loss_coef = velocity_loss_coef, swap_loss_coef
        params = [
            *actor.encoder.parameters(),
            *self.target_encoder.parameters(),
            *self.prototypes.parameters(),
        ]
        self.estimator_learning_rate = estimator_learning_rate
        self.estimator_optimizer = torch.optim.Adam(params, lr=estimator_learning_rate)

    def update(self) -> dict[str, float]:
        """PPO's update, then the estimator's, on :attr:`learner_threads` torch threads (the
        rollout's count restored after)."""
        with torch_threads(self.learner_threads):
            return self._update()

    def _update(self) -> dict[str, float]:
        # PPO first: training the encoder before it would change the actor's inputs (v, z) after
        # the rollout, and the adaptive schedule would read that as a large KL and stall the
        # learning rate. ``storage.clear()`` only rewinds the write index, the data stays.
        with section("ppo_update"), self._update_shortcuts():
            losses = super().update()
        with section("estimator_kl_probe"):
            probe = self._probe_observations()
            before = self._actor_output(probe)
        with section("estimator_update"):
            estimator = self.update_estimator()
        with section("estimator_kl_probe"):
            estimator["estimator_policy_kl"] = self._policy_kl(before, self._actor_output(probe))
        return {**losses, **estimator}

    @contextlib.contextmanager
    def _update_shortcuts(self) -> Iterator[None]:
        """For the duration of rsl-rl's ``PPO.update``: the mini-batches from
        :meth:`_mirrored_mini_batches` (``mirror_once_per_update``, with symmetry augmentation)
        and the actor's encoder through an :class:`_EncoderMemo` of those mini-batches
        (``encode_once_per_update`` too, with the encoder detached and the actor uncompiled).
        Both are instance attributes, removed when the update ends."""
        storage, actor = self.storage, self._raw_actor
        symmetry = self.symmetry
        mirrored = (
            self.mirror_once_per_update
            and symmetry is not None
            and symmetry.use_data_augmentation
            and not (self.actor.is_recurrent or self.critic.is_recurrent)
        )
        memo = (
            mirrored
            and self.encode_once_per_update
            and getattr(actor, "detach_encoder", False)
            and self.actor is actor
        )
        self._encoder_memo = _EncoderMemo(actor) if memo else None  # type: ignore[arg-type]
        if mirrored:
            storage.mini_batch_generator = self._mirrored_mini_batches
        if self._encoder_memo is not None:
            actor.encode = self._encoder_memo
        try:
            yield
        finally:
            if mirrored:
                del storage.mini_batch_generator
            if self._encoder_memo is not None:
                del actor.encode
            self._encoder_memo = None

    def _mirrored_mini_batches(
        self, num_mini_batches: int, num_epochs: int = 8
    ) -> Iterator[MirroredBatch]:
        """rsl-rl's ``RolloutStorage.mini_batch_generator`` with each mini-batch gathered and
        mirrored once: one random permutation of the rollout per update (the same draw from
        torch's generator), the ``k``-th mini-batch its rows ``k n / m .. (k + 1) n / m``, the
        same ``m`` mini-batches in every epoch, in the same order; each yielded as a fresh
        :class:`MirroredBatch` carrying its augmentation (the symmetry function's output)."""
        st = self.storage
        total = st.num_envs * st.num_transitions_per_env
        if not 1 <= num_mini_batches <= total:
            raise ValueError("num_mini_batches must be between 1 and the rollout batch size.")
        order = torch.randperm(total, requires_grad=False, device=st.device)
        observations = st.observations.flatten(0, 1)
        actions = st.actions.flatten(0, 1)
        values, returns = st.values.flatten(0, 1), st.returns.flatten(0, 1)
        log_probs, advantages = st.actions_log_prob.flatten(0, 1), st.advantages.flatten(0, 1)
        params = tuple(p.flatten(0, 1) for p in st.distribution_params)  # type: ignore[union-attr]
        symmetry: Symmetry = self.symmetry  # type: ignore[assignment]
        batches = []
        with section("ppo_mirror_batch"):
            for k in range(num_mini_batches):
                idx = order[k * total // num_mini_batches : (k + 1) * total // num_mini_batches]
                obs, acts = symmetry.data_augmentation_func(
                    env=symmetry.env, obs=observations[idx], actions=actions[idx]
                )
                if self._encoder_memo is not None:
                    self._encoder_memo.register(obs[self._raw_actor.history_group])
                fields = {
                    "observations": obs[: len(idx)],
                    "actions": acts[: len(idx)],
                    "values": values[idx],
                    "advantages": advantages[idx],
                    "returns": returns[idx],
                    "old_actions_log_prob": log_probs[idx],
                    "old_distribution_params": tuple(p[idx] for p in params),
                }
                batches.append((fields, (obs, acts)))
        for _ in range(num_epochs):
            for fields, augmented in batches:
                batch = MirroredBatch(**fields)
                batch.augmented = augmented
                yield batch

    def _probe_observations(self, max_samples: int = PROBE_SAMPLES):
        """A fixed-stride subsample of the stored rollout's observations (flattened)."""
        obs = self.storage.observations[:-1].flatten(0, 1)
        stride = max(1, obs.batch_size[0] // max_samples)
        return obs[::stride]

    @torch.no_grad()
    def _actor_output(self, obs) -> torch.Tensor:
        actor: PRPNActor = self._raw_actor  # type: ignore[assignment]
        return actor.mlp(actor.get_latent(obs))

    @torch.no_grad()
    def _policy_kl(self, before: torch.Tensor, after: torch.Tensor) -> float:
        """Mean KL(before || after) of the action distributions of two actor outputs: how far
        the estimator update moved the policy PPO just bounded (PPO's own KL is measured with
        the encoder fixed, so this drift is outside its trust region)."""
        dist = self._raw_actor.distribution
        dist.update(before)
        old = tuple(p.clone() for p in dist.params)
        dist.update(after)
        return float(self._raw_actor.get_kl_divergence(old, dist.params).mean())

    def _next_state(self, obs) -> torch.Tensor:
        frame = obs[self.target_group][..., : self.target_frame_dim]
        return torch.cat([frame, obs[self.velocity_group]], dim=-1)

    def update_estimator(self) -> dict[str, float]:
        """Train the history encoder on the stored rollout; returns the mean losses."""
        st = self.storage
        actor: PRPNActor = self._raw_actor  # type: ignore[assignment]
        obs = st.observations  # (T, N, ...) TensorDict
        history = obs[actor.history_group][:-1].flatten(0, 1)
        velocity = obs[self.velocity_group][:-1].flatten(0, 1)
        next_state = self._next_state(obs[1:]).flatten(0, 1)
        valid = (1.0 - st.dones[:-1].float()).flatten(0, 1).squeeze(-1)
        total = history.shape[0]
        batch = max(1, total // self.num_mini_batches)
        sums = {"estimator_velocity": 0.0, "estimator_swap": 0.0}
        updates = 0
        for _ in range(self.num_learning_epochs):
            order = torch.randperm(total, device=self.device)
            for start in range(0, batch * self.num_mini_batches, batch):
                idx = order[start : start + batch]
                v_hat, z = actor.encode(history[idx])
                velocity_loss = F.mse_loss(v_hat, velocity[idx])
                swap_loss = self._swap_loss(z, next_state[idx], valid[idx])
                loss = self.velocity_loss_coef * velocity_loss + self.swap_loss_coef * swap_loss
                self.estimator_optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(
                    [p for g in self.estimator_optimizer.param_groups for p in g["params"]], 10.0
                )
                self.estimator_optimizer.step()
                with torch.no_grad():
                    self.prototypes.weight.copy_(F.normalize(self.prototypes.weight, dim=-1))
                sums["estimator_velocity"] += velocity_loss.item()
                sums["estimator_swap"] += swap_loss.item()
                updates += 1
        return {k: v / max(updates, 1) for k, v in sums.items()}

    def _swap_loss(self, z: torch.Tensor, next_state: torch.Tensor, valid: torch.Tensor):
        target = F.normalize(self.target_encoder(next_state), dim=-1)
        prototypes = F.normalize(self.prototypes.weight, dim=-1)
        scores_s, scores_t = z @ prototypes.T, target @ prototypes.T
        with torch.no_grad():
            q_s, q_t = sinkhorn(scores_s), sinkhorn(scores_t)
        log_p_s = F.log_softmax(scores_s / self.temperature, dim=-1)
        log_p_t = F.log_softmax(scores_t / self.temperature, dim=-1)
        per_sample = -0.5 * ((q_t * log_p_s).sum(-1) + (q_s * log_p_t).sum(-1))
        return (per_sample * valid).sum() / valid.sum().clamp(min=1.0)

    def save(self) -> dict:
        state = super().save()
        state["estimator_state_dict"] = {
            "target_encoder": self.target_encoder.state_dict(),
            "prototypes": self.prototypes.state_dict(),
            "optimizer": self.estimator_optimizer.state_dict(),
        }
        return state

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        result = super().load(loaded_dict, load_cfg, strict)
        extra = loaded_dict.get("estimator_state_dict")
        if extra is not None and (load_cfg is None or load_cfg.get("optimizer", True)):
            self.target_encoder.load_state_dict(extra["target_encoder"], strict=strict)
            self.prototypes.load_state_dict(extra["prototypes"], strict=strict)
            self.estimator_optimizer.load_state_dict(extra["optimizer"])
            for group in self.estimator_optimizer.param_groups:  # this run's rate, not the saved
                group["lr"] = self.estimator_learning_rate
        return result
