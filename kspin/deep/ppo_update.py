"""One PPO (+H) update of all seeds at once (CleanRL's ``ppo_continuous_action.py`` loss).

Per seed ``s`` and minibatch the loss is

    L_s = pg_loss_s - ent_coef * entropy_s + vf_coef * v_loss_s - lam * h_s

with the clipped surrogate ``pg_loss``, the (optionally clipped) value loss, and
``h_s = hterm_objective(logp of seed s's D2 windows under the current policy, rewards,
h_gamma)`` (eq. (17), Alg. 1 line 15). The optimiser minimises ``sum_s L_s``: every
parameter carries the seed on axis 0, so seed ``s``'s slice receives ``grad L_s`` only;
Adam is element-wise, and the gradient norm is clipped per seed
(:func:`clip_grad_norm_per_seed`), so the seeds stay independent.

With ``lam == 0`` no D2 window is sampled or evaluated: the update is plain PPO.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import torch

from kspin.deep.d2_buffer import HBatch
from kspin.deep.hterm import masked_hterm
from kspin.deep.networks import StackedActorCritic, clip_grad_norm_per_seed


@dataclass
class RolloutBatch:
    """One rollout, flattened per seed (``N = n_steps * num_envs`` samples).

    Attributes:
        obs: ``[S, N, obs_dim]`` normalised observations.
        actions: ``[S, N, act_dim]`` sampled (pre-clipping) actions.
        logp: ``[S, N]`` their log-densities under the rollout policy.
        values: ``[S, N]`` critic values at rollout time.
        advantages: ``[S, N]`` GAE advantages.
        returns: ``[S, N]`` ``advantages + values``.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    logp: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor

    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> RolloutBatch:
        """The batch with ``fn`` applied to every field (each ``[S, N, ...]``)."""
        return RolloutBatch(*(fn(getattr(self, f.name)) for f in fields(self)))

    def minibatch(self, sl: slice) -> RolloutBatch:
        """Samples ``sl`` of every seed (views, no copy)."""
        return self.map(lambda x: x[:, sl])


STAT_NAMES = (
    "policy_loss",
    "value_loss",
    "entropy",
    "hterm",
    "approx_kl",
    "clipfrac",
    "grad_norm",
)


def ppo_loss(
    model: StackedActorCritic,
    mb: RolloutBatch,
    clip_coef: float,
    clip_vloss: bool,
    ent_coef: float,
    vf_coef: float,
    norm_adv: bool,
    lam: float = 0.0,
    h_obs: torch.Tensor | None = None,
    h_actions: torch.Tensor | None = None,
    h_rewards: torch.Tensor | None = None,
    h_mask: torch.Tensor | None = None,
    h_gamma: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The per-seed PPO (+H) loss ``L_s`` of one minibatch (module docstring).

    Args:
        model: the stacked actor-critic (``S`` seeds).
        mb: the minibatch, ``B`` samples per seed (every field ``[S, B, ...]``).
        lam: H-term temperature; with ``lam > 0`` the ``h_*`` windows must be given.
        h_obs: ``[S, B' * K, obs_dim]`` D2 window observations.
        h_actions: ``[S, B' * K, act_dim]`` their stored actions.
        h_rewards: ``[S, B', K]`` their rewards.
        h_mask: ``[S]`` 1.0 where the seed's D2 is non-empty.
        h_gamma: discount inside the H-term.

    Returns:
        ``(L_s [S], stats [len(STAT_NAMES), S])``, the stats detached, in
        :data:`STAT_NAMES` order except ``grad_norm`` (zero here; the update fills it in).
    """
    if lam > 0 and any(x is None for x in (h_obs, h_actions, h_rewards, h_mask)):
        raise ValueError("h_obs, h_actions, h_rewards, h_mask: got None, accepted: the D2 "
                         "windows' tensors whenever lam > 0")
    minibatch_size = mb.obs.shape[1]
    if lam > 0:  # one actor pass over minibatch + D2 windows
        mean_all = model.actor_mean(torch.cat([mb.obs, h_obs], dim=1))
        mean = mean_all[:, :minibatch_size]
    else:
        mean = model.actor_mean(mb.obs)
    logstd = model.actor_logstd
    newlogp = model.log_prob(mean, logstd, mb.actions)
    logratio = newlogp - mb.logp
    ratio = logratio.exp()
    with torch.no_grad():
        approx_kl = ((ratio - 1) - logratio).mean(1)
        clipfrac = ((ratio - 1.0).abs() > clip_coef).float().mean(1)

    mb_adv = mb.advantages
    if norm_adv:
        mb_adv = (mb_adv - mb_adv.mean(1, keepdim=True)) / (mb_adv.std(1, keepdim=True) + 1e-8)
    pg_loss = torch.max(
        -mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef)
    ).mean(1)

    newv = model.value(mb.obs)
    if clip_vloss:
        v_unclipped = (newv - mb.returns).pow(2)
        v_clipped = mb.values + torch.clamp(newv - mb.values, -clip_coef, clip_coef)
        v_loss = 0.5 * torch.max(v_unclipped, (v_clipped - mb.returns).pow(2)).mean(1)
    else:
        v_loss = 0.5 * (newv - mb.returns).pow(2).mean(1)
    entropy = model.entropy(logstd)
    loss_s = pg_loss - ent_coef * entropy + vf_coef * v_loss

    if lam > 0:
        assert h_actions is not None and h_rewards is not None and h_mask is not None
        h_logp = model.log_prob(mean_all[:, minibatch_size:], logstd, h_actions)
        h = masked_hterm(h_logp, h_rewards, h_gamma, h_mask)
        loss_s = loss_s - lam * h
    else:
        h = torch.zeros_like(pg_loss)
    named = {"policy_loss": pg_loss, "value_loss": v_loss, "entropy": entropy, "hterm": h,
             "approx_kl": approx_kl, "clipfrac": clipfrac, "grad_norm": torch.zeros_like(h)}
    return loss_s, torch.stack([named[k] for k in STAT_NAMES]).detach()


def permute_batch(batch: RolloutBatch, perm: torch.Tensor) -> RolloutBatch:
    """``batch`` with each seed's samples in the order ``perm [S, N]`` (one gather per field;
    the minibatches of an epoch are then consecutive slices of it)."""
    return batch.map(
        lambda x: torch.take_along_dim(x, perm[..., None] if x.dim() == 3 else perm, dim=1))


def ppo_update(
    model: StackedActorCritic,
    optimizer: torch.optim.Optimizer,
    batch: RolloutBatch,
    perms: np.ndarray,
    minibatch_size: int,
    clip_coef: float,
    clip_vloss: bool,
    ent_coef: float,
    vf_coef: float,
    max_grad_norm: float,
    norm_adv: bool,
    lam: float = 0.0,
    hbatch: HBatch | None = None,
) -> dict[str, torch.Tensor]:
    """Run ``update_epochs`` epochs of minibatch PPO on ``batch``; returns per-seed stats.

    Args:
        model: the stacked actor-critic (``S`` seeds).
        optimizer: Adam over ``model.parameters()``.
        batch: the rollout.
        perms: ``[epochs, S, N]`` one sample permutation per epoch and seed (drawn from each
            seed's own generator by the caller).
        minibatch_size: samples per minibatch (divides ``N``).
        lam: H-term temperature; ``hbatch`` must be given iff ``lam > 0``.
        hbatch: the D2 windows, one slice per minibatch in order.

    Returns:
        Mean over all minibatches of each statistic in :data:`STAT_NAMES`, each ``[S]``.
    """
    if (lam > 0) != (hbatch is not None):
        raise ValueError("lam: hbatch must be given exactly when lam > 0")
    epochs, n_seeds, n = perms.shape
    perms_t = torch.as_tensor(perms, device=batch.obs.device)
    sums = torch.zeros(len(STAT_NAMES), n_seeds, device=batch.obs.device)
    grad_norm_row = STAT_NAMES.index("grad_norm")
    params = list(model.parameters())
    n_mb = 0
    m = 0  # minibatch counter, indexes hbatch
    for epoch in range(epochs):
        ep = permute_batch(batch, perms_t[epoch])
        for start in range(0, n, minibatch_size):
            mb = ep.minibatch(slice(start, start + minibatch_size))
            if hbatch is not None:
                loss_s, stats = ppo_loss(
                    model, mb, clip_coef, clip_vloss, ent_coef, vf_coef, norm_adv, lam,
                    hbatch.obs[:, m], hbatch.actions[:, m], hbatch.rewards[:, m],
                    hbatch.mask, hbatch.gamma)
            else:
                loss_s, stats = ppo_loss(model, mb, clip_coef, clip_vloss, ent_coef, vf_coef,
                                         norm_adv)
            optimizer.zero_grad(set_to_none=True)
            loss_s.sum().backward()
            stats[grad_norm_row] = clip_grad_norm_per_seed(params, max_grad_norm)
            optimizer.step()
            sums += stats
            n_mb += 1
            m += 1
    return dict(zip(STAT_NAMES, sums / n_mb, strict=True))
