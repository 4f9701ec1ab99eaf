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

from dataclasses import dataclass

import numpy as np
import torch

from kspin.deep.d2_buffer import HBatch
from kspin.deep.hterm import hterm_objective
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


STAT_NAMES = (
    "policy_loss",
    "value_loss",
    "entropy",
    "hterm",
    "approx_kl",
    "clipfrac",
    "grad_norm",
)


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
    sums = {k: torch.zeros(n_seeds, device=batch.obs.device) for k in STAT_NAMES}
    params = list(model.parameters())
    n_mb = 0
    m = 0  # minibatch counter, indexes hbatch
    for epoch in range(epochs):
        for start in range(0, n, minibatch_size):
            idx = perms_t[epoch, :, start : start + minibatch_size]  # [S, mb]
            mb_obs = torch.take_along_dim(batch.obs, idx[..., None], dim=1)
            mb_act = torch.take_along_dim(batch.actions, idx[..., None], dim=1)
            mb_logp = torch.take_along_dim(batch.logp, idx, dim=1)
            mb_adv = torch.take_along_dim(batch.advantages, idx, dim=1)
            mb_ret = torch.take_along_dim(batch.returns, idx, dim=1)
            mb_val = torch.take_along_dim(batch.values, idx, dim=1)

            if hbatch is not None:  # one actor pass over minibatch + D2 windows
                mean_all = model.actor_mean(torch.cat([mb_obs, hbatch.obs[:, m]], dim=1))
                mean = mean_all[:, :minibatch_size]
            else:
                mean = model.actor_mean(mb_obs)
            logstd = model.actor_logstd
            newlogp = model.log_prob(mean, logstd, mb_act)
            logratio = newlogp - mb_logp
            ratio = logratio.exp()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - logratio).mean(1)
                clipfrac = ((ratio - 1.0).abs() > clip_coef).float().mean(1)

            if norm_adv:
                mb_adv = (mb_adv - mb_adv.mean(1, keepdim=True)) / (
                    mb_adv.std(1, keepdim=True) + 1e-8
                )
            pg_loss = torch.max(
                -mb_adv * ratio, -mb_adv * torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef)
            ).mean(1)

            newv = model.value(mb_obs)
            if clip_vloss:
                v_unclipped = (newv - mb_ret).pow(2)
                v_clipped = mb_val + torch.clamp(newv - mb_val, -clip_coef, clip_coef)
                v_loss = 0.5 * torch.max(v_unclipped, (v_clipped - mb_ret).pow(2)).mean(1)
            else:
                v_loss = 0.5 * (newv - mb_ret).pow(2).mean(1)
            entropy = model.entropy(logstd)
            loss_s = pg_loss - ent_coef * entropy + vf_coef * v_loss

            if hbatch is not None:
                h_logp = model.log_prob(mean_all[:, minibatch_size:], logstd, hbatch.actions[:, m])
                rew = hbatch.rewards[:, m]  # [S, B', K]
                h = hterm_objective(h_logp.view(rew.shape), rew, hbatch.gamma) * hbatch.mask
                loss_s = loss_s - lam * h
            else:
                h = torch.zeros_like(pg_loss)

            optimizer.zero_grad(set_to_none=True)
            loss_s.sum().backward()
            gnorm = clip_grad_norm_per_seed(params, max_grad_norm)
            optimizer.step()

            with torch.no_grad():
                for key, val in (
                    ("policy_loss", pg_loss),
                    ("value_loss", v_loss),
                    ("entropy", entropy),
                    ("hterm", h),
                    ("approx_kl", approx_kl),
                    ("clipfrac", clipfrac),
                    ("grad_norm", gnorm),
                ):
                    sums[key] += val.detach()
            n_mb += 1
            m += 1
    return {k: v / n_mb for k, v in sums.items()}
