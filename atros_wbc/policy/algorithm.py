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
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.algorithms import PPO
from rsl_rl.modules import MLP

from atros_wbc.policy.prpn import PRPNActor
from atros_wbc.profiling import section

PROBE_SAMPLES = 2048
"""Rollout samples on which the policy change of the estimator update is measured."""


def sinkhorn(scores: torch.Tensor, epsilon: float = 0.05, iterations: int = 3) -> torch.Tensor:
    """Balanced soft assignment ``(B, K)`` of ``B`` samples to ``K`` prototypes."""
    q = torch.exp((scores - scores.max()) / epsilon).T  # (K, B)
    q /= q.sum()
    k, b = q.shape
    for _ in range(iterations):
        q /= q.sum(dim=1, keepdim=True) * k
        q /= q.sum(dim=0, keepdim=True) * b
    return (q * b).T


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
        **kwargs,
    ) -> None:
        super().__init__(actor, critic, storage, **kwargs)
        if not isinstance(actor, PRPNActor):
            raise TypeError("PRPNPPO needs a PRPNActor")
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
        # PPO first: training the encoder before it would change the actor's inputs (v, z) after
        # the rollout, and the adaptive schedule would read that as a large KL and stall the
        # learning rate. ``storage.clear()`` only rewinds the write index, the data stays.
        with section("ppo_update"):
            losses = super().update()
        with section("estimator_kl_probe"):
            probe = self._probe_observations()
            before = self._actor_output(probe)
        with section("estimator_update"):
            estimator = self.update_estimator()
        with section("estimator_kl_probe"):
            estimator["estimator_policy_kl"] = self._policy_kl(before, self._actor_output(probe))
        return {**losses, **estimator}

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
