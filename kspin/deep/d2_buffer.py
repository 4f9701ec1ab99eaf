"""Buffer D2 of the paper (Sec. 4.1, "Implementation of replay buffer D2"; Alg. 1 lines 10, 13).

Per seed: every *finished* episode of length ``T`` is cut into its ``T - K + 1`` windows of
length ``K`` (so no window crosses an episode boundary; episodes shorter than ``K`` give
none); the windows are ranked by cumulative *undiscounted* reward (the paper: "rank them
according to the cumulative reward") and the top ``ceil(keep_fraction * (T-K+1))`` are
stored. Each seed's buffer holds at most ``capacity`` windows (Sec. 5.5: 1000).

Eviction is oldest-first (a ring buffer). Reason: the H-term is an on-line regulariser of
the current policy; windows ranked within one episode are stored, as in the paper, and
keeping the globally best-ranked windows forever would freeze D2 on early lucky episodes
(their actions come from ever older policies). The paper does not say which it does.

Observations, actions and rewards are stored raw (unnormalised observations and rewards,
the *sampled* pre-clipping actions whose log-density the H-term differentiates);
observations are normalised with the seed's current normaliser when a window is used.
Sampling (uniform, with replacement) uses the seed's own ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


class D2Buffer:
    """``S`` independent window buffers in stacked arrays.

    Args:
        n_seeds: ``S``.
        capacity: windows per seed.
        k: window length ``K``.
        obs_dim: observation size.
        act_dim: action size.
        keep_fraction: share of each episode's windows kept, best first.
    """

    def __init__(
        self,
        n_seeds: int,
        capacity: int,
        k: int,
        obs_dim: int,
        act_dim: int,
        keep_fraction: float = 0.8,
    ) -> None:
        self.capacity = capacity
        self.k = k
        self.keep_fraction = keep_fraction
        self.obs = np.zeros((n_seeds, capacity, k, obs_dim), dtype=np.float32)
        self.act = np.zeros((n_seeds, capacity, k, act_dim), dtype=np.float32)
        self.rew = np.zeros((n_seeds, capacity, k), dtype=np.float64)
        self.ptr = np.zeros(n_seeds, dtype=np.int64)
        self.size = np.zeros(n_seeds, dtype=np.int64)
        self.episodes = np.zeros(n_seeds, dtype=np.int64)

    def n_keep(self, n_windows: int) -> int:
        """Windows kept of an episode with ``n_windows`` windows (at least 1 if any)."""
        if n_windows <= 0:
            return 0
        return min(self.capacity, max(1, math.ceil(self.keep_fraction * n_windows - 1e-9)))

    def add_episode(self, s: int, obs: np.ndarray, act: np.ndarray, rew: np.ndarray) -> int:
        """Store the best windows of one finished episode of seed index ``s``.

        Args:
            s: seed index in ``[0, S)``.
            obs: ``[T, obs_dim]`` raw observations ``s_0..s_{T-1}``.
            act: ``[T, act_dim]`` actions ``a_0..a_{T-1}``.
            rew: ``[T]`` raw rewards ``r_0..r_{T-1}``.

        Returns:
            The number of windows stored.
        """
        t_len = rew.shape[0]
        n = t_len - self.k + 1
        self.episodes[s] += 1
        if n <= 0:
            return 0
        sums = sliding_window_view(rew, self.k).sum(axis=-1)  # [n]
        m = self.n_keep(n)
        keep = np.sort(np.argsort(-sums, kind="stable")[:m])  # top m, in time order
        pos = (self.ptr[s] + np.arange(m)) % self.capacity
        # sliding_window_view(x [T, d], K, axis=0) -> [n, d, K]
        self.obs[s, pos] = np.swapaxes(sliding_window_view(obs, self.k, axis=0)[keep], 1, 2)
        self.act[s, pos] = np.swapaxes(sliding_window_view(act, self.k, axis=0)[keep], 1, 2)
        self.rew[s, pos] = sliding_window_view(rew, self.k)[keep]
        self.ptr[s] = (self.ptr[s] + m) % self.capacity
        self.size[s] = min(self.capacity, self.size[s] + m)
        return m

    def sample_indices(self, rngs: list[np.random.Generator], n: int) -> np.ndarray:
        """``[S, n]`` uniform indices into each seed's filled part (0 where a buffer is empty).

        Each seed draws from its own generator, and only if its buffer is non-empty.
        """
        out = np.zeros((len(rngs), n), dtype=np.int64)
        for s, rng in enumerate(rngs):
            if self.size[s] > 0:
                out[s] = rng.integers(0, self.size[s], size=n)
        return out

    def gather(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Windows at ``idx [S, n]``: obs ``[S, n, K, d]``, act ``[S, n, K, a]``, rew ``[S, n, K]``."""
        s_idx = np.arange(idx.shape[0])[:, None]
        return self.obs[s_idx, idx], self.act[s_idx, idx], self.rew[s_idx, idx]

    def reward_minmax(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-seed min and max of the stored per-step rewards, ``[S]`` each (0, 1 if empty)."""
        lo = np.zeros(len(self.size))
        hi = np.ones(len(self.size))
        for s, n in enumerate(self.size):
            if n > 0:
                lo[s] = self.rew[s, :n].min()
                hi[s] = self.rew[s, :n].max()
        return lo, hi

    def h_values(self, gamma: float, minmax: bool = False) -> np.ndarray:
        """Fig. 6's H value per seed: ``- mean_windows sum_k gamma^k r_k`` (NaN if empty)."""
        disc = gamma ** np.arange(self.k)
        out = np.full(len(self.size), np.nan)
        lo, hi = self.reward_minmax()
        for s, n in enumerate(self.size):
            if n > 0:
                r = self.rew[s, :n]
                if minmax:
                    r = (r - lo[s]) / max(hi[s] - lo[s], 1e-8)
                out[s] = -(r @ disc).mean()
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "obs": self.obs.copy(),
            "act": self.act.copy(),
            "rew": self.rew.copy(),
            "ptr": self.ptr.copy(),
            "size": self.size.copy(),
            "episodes": self.episodes.copy(),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        for key in ("obs", "act", "rew", "ptr", "size", "episodes"):
            getattr(self, key)[...] = d[key]
