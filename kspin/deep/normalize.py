"""Running mean / std normalisers stacked on a leading seed axis (float64, numpy).

Semantics follow gymnasium's ``NormalizeObservation`` / ``NormalizeReward`` wrappers as used
by CleanRL's ``ppo_continuous_action.py`` (and SB3's ``VecNormalize``): statistics are
updated with every new observation before it is normalised; rewards are divided by the
running std of the discounted return. Each seed has its own statistics.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RunningMeanStd:
    """Per-seed running mean and variance (Chan et al. parallel update).

    Args:
        n_seeds: leading axis size ``S``.
        shape: per-seed statistic shape (``(obs_dim,)`` or ``()``).
        epsilon: initial pseudo-count (gymnasium: 1e-4).
    """

    def __init__(self, n_seeds: int, shape: tuple[int, ...], epsilon: float = 1e-4) -> None:
        self.mean = np.zeros((n_seeds, *shape), dtype=np.float64)
        self.var = np.ones((n_seeds, *shape), dtype=np.float64)
        self.count = np.full((n_seeds,), epsilon, dtype=np.float64)

    def update(self, x: np.ndarray) -> None:
        """Fold in a batch ``x`` of shape ``[S, B, *shape]`` (B samples per seed)."""
        b = x.shape[1]
        batch_mean = x.mean(axis=1)
        batch_var = x.var(axis=1)
        extra = (slice(None),) + (None,) * (x.ndim - 2)
        delta = batch_mean - self.mean
        tot = self.count + b
        new_mean = self.mean + delta * (b / tot)[extra]
        m_a = self.var * self.count[extra]
        m_b = batch_var * b
        m2 = m_a + m_b + delta**2 * (self.count * b / tot)[extra]
        self.mean = new_mean
        self.var = m2 / tot[extra]
        self.count = tot

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count.copy()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.mean = np.array(d["mean"], dtype=np.float64)
        self.var = np.array(d["var"], dtype=np.float64)
        self.count = np.array(d["count"], dtype=np.float64)

    def select(self, idx: int) -> RunningMeanStd:
        """A one-seed copy holding seed index ``idx``'s statistics."""
        out = RunningMeanStd(1, self.mean.shape[1:])
        out.mean = self.mean[idx : idx + 1].copy()
        out.var = self.var[idx : idx + 1].copy()
        out.count = self.count[idx : idx + 1].copy()
        return out


class ObsNormalizer:
    """``clip((obs - mean) / sqrt(var + eps), -clip, clip)`` with per-seed statistics.

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        clip: clip range of normalised observations.
        enabled: when False, :meth:`normalize` returns float32 observations unchanged.
        epsilon: variance floor (gymnasium: 1e-8).
    """

    def __init__(
        self, n_seeds: int, obs_dim: int, clip: float, enabled: bool = True, epsilon: float = 1e-8
    ) -> None:
        self.rms = RunningMeanStd(n_seeds, (obs_dim,))
        self.clip = clip
        self.enabled = enabled
        self.epsilon = epsilon

    def update(self, obs: np.ndarray) -> None:
        """Fold in raw observations ``[S, B, obs_dim]``."""
        if self.enabled:
            self.rms.update(obs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Normalise raw ``[S, ..., obs_dim]`` with the current statistics -> float32."""
        if not self.enabled:
            return obs.astype(np.float32)
        s = obs.shape[0]
        shape = (s,) + (1,) * (obs.ndim - 2) + (obs.shape[-1],)
        mean = self.rms.mean.reshape(shape)
        std = np.sqrt(self.rms.var.reshape(shape) + self.epsilon)
        return np.clip((obs - mean) / std, -self.clip, self.clip).astype(np.float32)


class RewardNormalizer:
    """Divide rewards by the running std of the discounted return (``NormalizeReward``).

    ``G <- gamma G (1 - end) + r`` per environment; the std of ``G`` is tracked per seed;
    the reward returned is ``clip(r / sqrt(var + eps), -clip, clip)``. Unlike the gymnasium
    wrapper (which resets ``G`` on termination only) ``G`` is reset at every episode end.

    Args:
        n_seeds: ``S``.
        num_envs: environments per seed ``E``.
        gamma: discount of the tracked return.
        clip: clip range.
        enabled: when False, rewards pass through unchanged.
        epsilon: variance floor.
    """

    def __init__(
        self,
        n_seeds: int,
        num_envs: int,
        gamma: float,
        clip: float,
        enabled: bool = True,
        epsilon: float = 1e-8,
    ) -> None:
        self.rms = RunningMeanStd(n_seeds, ())
        self.returns = np.zeros((n_seeds, num_envs), dtype=np.float64)
        self.gamma = gamma
        self.clip = clip
        self.enabled = enabled
        self.epsilon = epsilon

    def __call__(self, rewards: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Scale raw rewards ``[S, E]``; ``ends [S, E]`` marks episodes that just ended."""
        if not self.enabled:
            return rewards.astype(np.float64)
        self.returns = self.returns * self.gamma + rewards
        self.rms.update(self.returns)
        out = rewards / np.sqrt(self.rms.var[:, None] + self.epsilon)
        self.returns = np.where(ends, 0.0, self.returns)
        return np.clip(out, -self.clip, self.clip)

    def scale(self) -> np.ndarray:
        """Current per-seed divisor ``sqrt(var + eps)``, shape ``[S]`` (1 when disabled)."""
        if not self.enabled:
            return np.ones(self.rms.var.shape[0])
        return np.sqrt(self.rms.var + self.epsilon)

    def state_dict(self) -> dict[str, Any]:
        return {"rms": self.rms.state_dict(), "returns": self.returns.copy()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.rms.load_state_dict(d["rms"])
        self.returns = np.array(d["returns"], dtype=np.float64)
