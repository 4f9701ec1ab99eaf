"""Generalised advantage estimation (Schulman et al. 2016), batched over any trailing axes."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    ends: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns of a rollout of ``T`` steps.

    ``delta_t = r_t + gamma V(s_{t+1}) (1 - end_t) - V(s_t)`` and
    ``A_t = delta_t + gamma lambda (1 - end_t) A_{t+1}``, where ``end_t = 1`` when the episode
    ended (terminated or truncated) after action ``t``; a truncation's bootstrap value is
    expected to be folded into ``r_t`` already. ``s_{t+1}`` for ``t = T-1`` is ``last_values``.

    Args:
        rewards: ``[T, ...]`` rewards ``r_t``.
        values: ``[T, ...]`` critic values ``V(s_t)``.
        ends: ``[T, ...]`` 1.0 where the episode ended after step ``t``, else 0.0.
        last_values: ``[...]`` ``V(s_T)`` of the observation after the rollout.
        gamma: discount.
        gae_lambda: GAE parameter.

    Returns:
        ``(advantages, returns)``, both ``[T, ...]``; ``returns = advantages + values``.
    """
    t_len = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(last_values)
    for t in reversed(range(t_len)):
        next_v = last_values if t == t_len - 1 else values[t + 1]
        nonterm = 1.0 - ends[t]
        delta = rewards[t] + gamma * next_v * nonterm - values[t]
        last = delta + gamma * gae_lambda * nonterm * last
        adv[t] = last
    return adv, adv + values
