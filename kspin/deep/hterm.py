"""The H-term objective of Alg. 1 line 15, computed in O(K) per window.

The Monte Carlo estimator of the Hamiltonian policy gradient, eq. (17) of the paper, is

    grad H_hat = -1/N' sum_i sum_{k<K} gamma^k R(mu_k^i) grad log[pi(mu_0^i) ... pi(mu_k^i)].

It is minus the gradient of the *objective*

    h(theta) = 1/N' sum_i sum_{k<K} gamma^k r_k^i sum_{j<=k} log pi_theta(a_j^i | s_j^i),

so the actor update ``theta <- theta + alpha (grad J - lambda grad H)`` (Alg. 1 line 15) is
gradient descent on ``actor_loss - lambda * h``. Written as above, ``h`` has K(K+1)/2
log-prob terms per window (the paper's complexity remark). Reordering the double sum,

    sum_k gamma^k r_k sum_{j<=k} logp_j = sum_j logp_j * (sum_{k>=j} gamma^k r_k),

the weights are a reversed discounted cumulative sum of the rewards: O(K), same value,
same gradient (``docs/deep.md``, "Readings of the paper").
"""

from __future__ import annotations

import numpy as np
import torch


def discounted_tail_sums(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """``w_j = sum_{k>=j} gamma^k r_k`` along the last axis (note: ``gamma^k``, not ``gamma^(k-j)``).

    Args:
        rewards: ``[..., K]`` per-step rewards of each window.
        gamma: discount in (0, 1].

    Returns:
        ``[..., K]`` tensor of the same dtype.
    """
    k = rewards.shape[-1]
    disc = gamma ** torch.arange(k, dtype=rewards.dtype, device=rewards.device)
    g = rewards * disc
    return torch.flip(torch.cumsum(torch.flip(g, dims=(-1,)), dim=-1), dims=(-1,))


def hterm_objective(logp: torch.Tensor, rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Mean over windows of ``sum_k gamma^k r_k sum_{j<=k} logp_j`` (eq. (17)), in O(K).

    The actor loss subtracts ``lam`` times this (Alg. 1 line 15: ``- lambda grad H``, and
    ``grad H_hat = - grad hterm_objective``). Rewards are treated as constants (detached).

    Args:
        logp: ``[..., W, K]`` log-densities ``log pi_theta(a_j | s_j)`` of each window's
            stored actions under the *current* policy (differentiable).
        rewards: ``[..., W, K]`` the windows' per-step rewards (broadcastable to ``logp``).
        gamma: discount of the H-term, in (0, 1].

    Returns:
        ``[...]``: the objective per leading index (e.g. per seed).
    """
    if logp.dim() < 2:
        raise ValueError(f"logp: got shape {tuple(logp.shape)}, accepted: [..., windows, K]")
    weights = discounted_tail_sums(rewards.detach().to(logp.dtype), gamma)
    return (logp * weights).sum(dim=-1).mean(dim=-1)


def hterm_objective_naive(logp: torch.Tensor, rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Reference O(K^2) evaluation of eq. (17)'s objective, literally as written (for tests)."""
    k = logp.shape[-1]
    total = torch.zeros(logp.shape[:-1], dtype=logp.dtype, device=logp.device)
    for kk in range(k):
        cum = torch.zeros_like(total)
        for j in range(kk + 1):
            cum = cum + logp[..., j]
        total = total + (gamma**kk) * rewards[..., kk].detach() * cum
    return total.mean(dim=-1)


def masked_hterm(logp: torch.Tensor, rewards: torch.Tensor, gamma: float,
                 mask: torch.Tensor) -> torch.Tensor:
    """The H-term of each seed on its sampled D2 windows: :func:`hterm_objective` times the
    seed's mask (0 where its D2 is still empty). The one call PPO+H, DDPG+H and DHN make.

    Args:
        logp: the windows' log-densities under the current policy, ``[S, W * K]`` (flat, as
            one actor pass over the windows gives them) or ``[S, W, K]``.
        rewards: ``[S, W, K]`` the windows' rewards.
        gamma: discount of the H-term, in (0, 1].
        mask: ``[S]`` 1.0 where the seed's D2 has windows, else 0.0.

    Returns:
        ``[S]``; an actor loss subtracts ``lam`` times it (Alg. 1 line 15, Alg. 2 line 14).
    """
    return hterm_objective(logp.view(rewards.shape), rewards, gamma) * mask


def h_value(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """The H value estimate of Fig. 6: ``- mean_windows sum_k gamma^k r_k``.

    Eq. (7) with the sampled windows: ``H_K = - E[sum_{k<K} gamma^k R(mu_k)]``.

    Args:
        rewards: ``[..., W, K]`` (float64 numpy: a metric, not a loss).

    Returns:
        ``[...]``.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    disc = gamma ** np.arange(rewards.shape[-1])
    return -(rewards @ disc).mean(axis=-1)
