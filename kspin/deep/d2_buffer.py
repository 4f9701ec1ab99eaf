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

With the H-term off (lam = 0) nothing reads a window's observations or actions: only Fig.
6's H value (:meth:`D2Buffer.h_values`), from the rewards. ``rewards_only=True`` keeps the
rewards alone (the same windows, chosen by their rewards), which for Humanoid's 348
observation dimensions is ~95% of D2's memory and of a checkpoint's size.

In memory a window holds its ``K`` steps (a sample is one gather), so the kept windows of one
episode, which mostly start one step apart, repeat each step up to ``K`` times. A checkpoint
stores each step once (:func:`pack_windows`, :func:`unpack_windows`: the same arrays, bit for
bit): ~10x smaller for K = 16 (a Humanoid PPO+H group's D2: 111 MB as windows, 11 MB packed).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from kspin.deep.hterm import h_value


def _obs_act_arrays(lead: tuple[int, ...], obs_dim: int, act_dim: int, rewards_only: bool
                    ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Zeroed float32 observation and action arrays ``lead + (dim,)``; ``None`` for a
    rewards-only buffer."""
    if rewards_only:
        return None, None
    return (np.zeros((*lead, obs_dim), dtype=np.float32),
            np.zeros((*lead, act_dim), dtype=np.float32))


def pack_windows(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Windows as their distinct steps: each window that is the one before it shifted by one
    step (its first ``K - 1`` steps equal, bit for bit, the last ``K - 1`` of the window
    before, as for the kept windows of one episode that start one step apart) adds its last
    step only; any other window, a chain's first, adds all ``K``.

    Args:
        windows: ``[C, K, d]``, of any dtype whose items are 1, 2, 4 or 8 bytes (floats,
            ints, bools; compared bit for bit, so -0.0 and NaN survive).

    Returns:
        ``steps [N, d]`` (``K <= N <= C * K``; ``N = 0`` if ``C = 0``) and ``chain_start [C]``
        (bool): window ``c`` begins a chain. :func:`unpack_windows` inverts it exactly.
    """
    if windows.ndim != 3:
        raise ValueError(f"pack_windows: windows has shape {windows.shape}; accepted: "
                         "[C, K, d]")
    if windows.itemsize not in (1, 2, 4, 8):
        raise ValueError(f"pack_windows: windows has dtype {windows.dtype} "
                         f"({windows.itemsize} bytes per item); accepted: a dtype of 1, 2, 4 "
                         "or 8 bytes per item (float16/32/64, ints, bool)")
    n_win, k = windows.shape[:2]
    bits = np.ascontiguousarray(windows).view(f"u{windows.itemsize}")
    chain_start = np.ones(n_win, dtype=bool)
    if n_win > 1 and k > 1:
        chain_start[1:] = ~np.all(bits[1:, :-1] == bits[:-1, 1:], axis=(1, 2))
    new_steps = np.where(chain_start, k, 1)  # steps each window adds
    added = np.arange(k)[None, :] >= k - new_steps[:, None]  # [C, K]: its last new_steps
    return windows[added], chain_start


def unpack_windows(steps: np.ndarray, chain_start: np.ndarray, k: int) -> np.ndarray:
    """The windows ``[C, K, d]`` of :func:`pack_windows`'s ``steps [N, d]`` and
    ``chain_start [C]``: window ``c`` is ``steps[e_c - K : e_c]``, ``e_c`` the number of
    steps added by windows ``0..c`` (``K`` for a chain's first, 1 for the others)."""
    chain_start = np.asarray(chain_start, dtype=bool)
    n_added = np.where(chain_start, k, 1)
    end = np.cumsum(n_added)
    n_steps = int(end[-1]) if len(end) else 0
    if steps.ndim != 2 or steps.shape[0] != n_steps or (len(end) and not chain_start[0]):
        raise ValueError(f"unpack_windows: steps {steps.shape} and chain_start (length "
                         f"{len(chain_start)}, first {bool(chain_start[0]) if len(end) else None}"
                         f") do not fit; accepted: pack_windows' output ([{n_steps}, d], the "
                         "first window a chain's first)")
    return steps[end[:, None] - k + np.arange(k)[None, :]]


@dataclass
class HBatch:
    """D2 windows for every minibatch of one update (``M`` minibatches, ``B'`` windows each).

    Attributes:
        obs: ``[S, M, B' * K, obs_dim]`` window observations, as the actor takes them.
        actions: ``[S, M, B' * K, act_dim]`` stored actions.
        rewards: ``[S, M, B', K]`` window rewards (after the optional min-max scaling).
        mask: ``[S]`` 1.0 for seeds whose D2 is non-empty, else 0.0 (their H-term is 0).
        gamma: discount inside the H-term.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    mask: torch.Tensor
    gamma: float


class D2Buffer:
    """``S`` independent window buffers in stacked arrays.

    Args:
        n_seeds: ``S``.
        capacity: windows per seed.
        k: window length ``K``.
        obs_dim: observation size.
        act_dim: action size.
        keep_fraction: share of each episode's windows kept, best first.
        rewards_only: store the windows' rewards only (the H-term off: lam = 0); then
            :meth:`gather` and :meth:`h_batch` raise, and ``obs`` and ``act`` are ``None``.
    """

    _KEYS = ("rew", "ptr", "size", "episodes")

    def __init__(
        self,
        n_seeds: int,
        capacity: int,
        k: int,
        obs_dim: int,
        act_dim: int,
        keep_fraction: float = 0.8,
        rewards_only: bool = False,
    ) -> None:
        self.capacity = capacity
        self.k = k
        self.keep_fraction = keep_fraction
        self.rewards_only = rewards_only
        self.obs, self.act = _obs_act_arrays((n_seeds, capacity, k), obs_dim, act_dim,
                                             rewards_only)
        self.rew = np.zeros((n_seeds, capacity, k), dtype=np.float64)
        self.ptr = np.zeros(n_seeds, dtype=np.int64)
        self.size = np.zeros(n_seeds, dtype=np.int64)
        self.episodes = np.zeros(n_seeds, dtype=np.int64)

    def n_keep(self, n_windows: int) -> int:
        """Windows kept of an episode with ``n_windows`` windows (at least 1 if any)."""
        if n_windows <= 0:
            return 0
        return min(self.capacity, max(1, math.ceil(self.keep_fraction * n_windows - 1e-9)))

    def add_episode(self, s: int, obs: np.ndarray | None, act: np.ndarray | None,
                    rew: np.ndarray) -> int:
        """Store the best windows of one finished episode of seed index ``s``.

        Args:
            s: seed index in ``[0, S)``.
            obs: ``[T, obs_dim]`` raw observations ``s_0..s_{T-1}`` (``None`` if
                ``rewards_only``).
            act: ``[T, act_dim]`` actions ``a_0..a_{T-1}`` (``None`` if ``rewards_only``).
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
        if self.obs is not None and self.act is not None:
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

    def _need_windows(self, what: str) -> None:
        if self.rewards_only:
            raise ValueError(f"D2Buffer.{what}: this buffer keeps the windows' rewards only "
                             "(rewards_only=True, for lam = 0); accepted: a buffer made "
                             "with rewards_only=False")

    def gather(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Windows at ``idx [S, n]``: obs ``[S, n, K, d]``, act ``[S, n, K, a]``, rew ``[S, n, K]``."""
        self._need_windows("gather")
        assert self.obs is not None and self.act is not None
        s_idx = np.arange(idx.shape[0])[:, None]
        return self.obs[s_idx, idx], self.act[s_idx, idx], self.rew[s_idx, idx]

    def h_batch(
        self,
        rngs: list[np.random.Generator],
        n_minibatches: int,
        windows_per_minibatch: int,
        gamma: float,
        minmax: bool,
        prepare_obs: Callable[[np.ndarray], np.ndarray],
        device: torch.device,
        reward_scale: np.ndarray | None = None,
        reward_clip: float = math.inf,
    ) -> HBatch:
        """Sample ``B'`` windows per minibatch for every seed (Alg. 1 line 13, Alg. 2 line 13).

        All ``n_minibatches * B'`` draws of a seed are made at once from its generator.

        Args:
            rngs: the seeds' generators.
            n_minibatches: ``M``.
            windows_per_minibatch: ``B'``.
            gamma: the H-term's discount (carried in the batch).
            minmax: scale each seed's rewards to [0, 1] by the min and max over its D2.
            reward_scale: ``[S]`` divisors of the rewards (e.g. the reward normaliser's
                current scale: the rewards the learner sees), then clipped to
                ``+-reward_clip``; ``None``: unscaled.
            prepare_obs: raw observations ``[S, n, obs_dim]`` (float64) -> the actor's
                input (float32), e.g. the seed's current observation normalisation.
            device: torch device of the batch.
        """
        self._need_windows("h_batch")  # before any draw from the generators
        bp, k = windows_per_minibatch, self.k
        n_s = len(self.size)
        idx = self.sample_indices(rngs, n_minibatches * bp)
        obs, act, rew = self.gather(idx)  # [S, M*B', K, ...]
        if minmax:
            lo, hi = self.reward_minmax()
            rew = (rew - lo[:, None, None]) / np.maximum(hi - lo, 1e-8)[:, None, None]
        if reward_scale is not None:
            rew = np.clip(rew / reward_scale[:, None, None], -reward_clip, reward_clip)
        d, a = obs.shape[-1], act.shape[-1]
        obs_n = prepare_obs(obs.astype(np.float64).reshape(n_s, -1, d))
        return HBatch(
            obs=torch.as_tensor(obs_n.reshape(n_s, n_minibatches, bp * k, d), device=device),
            actions=torch.as_tensor(act.reshape(n_s, n_minibatches, bp * k, a), device=device),
            rewards=torch.as_tensor(rew.reshape(n_s, n_minibatches, bp, k).astype(np.float32),
                                    device=device),
            mask=torch.as_tensor((self.size > 0).astype(np.float32), device=device),
            gamma=gamma,
        )

    def reward_minmax(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-seed min and max of the stored per-step rewards, ``[S]`` each (0, 1 if empty)."""
        lo = np.zeros(len(self.size))
        hi = np.ones(len(self.size))
        for s, n in enumerate(self.size):
            if n > 0:
                lo[s] = self.rew[s, :n].min()
                hi[s] = self.rew[s, :n].max()
        return lo, hi

    def h_values(self, gamma: float, minmax: bool = False,
                 reward_scale: np.ndarray | None = None,
                 reward_clip: float = math.inf) -> np.ndarray:
        """Fig. 6's H value per seed: ``- mean_windows sum_k gamma^k r_k`` (NaN if empty),
        with the H-term's rewards (the same scaling as :meth:`h_batch`)."""
        out = np.full(len(self.size), np.nan)
        lo, hi = self.reward_minmax()
        for s, n in enumerate(self.size):
            if n > 0:
                r = self.rew[s, :n]
                if minmax:
                    r = (r - lo[s]) / max(hi[s] - lo[s], 1e-8)
                if reward_scale is not None:
                    r = np.clip(r / reward_scale[s], -reward_clip, reward_clip)
                out[s] = h_value(r, gamma)
        return out

    def max_window_bytes(self) -> int:
        """An upper bound on the bytes :meth:`state_dict`'s packed windows reach once D2 is
        full (its windows' observations and actions unpacked; 0 for a rewards-only D2)."""
        if self.obs is None or self.act is None:
            return 0
        return int(self.obs.nbytes + self.act.nbytes + self.obs.shape[0] * self.obs.shape[1] * 8)

    def state_dict(self) -> dict[str, Any]:
        """Rewards, ring pointers, sizes, episode counts and, unless rewards-only, the
        windows' observations and actions packed (:func:`pack_windows` over all seeds'
        windows, observation and action side by side): ``window_steps [N, obs_dim +
        act_dim]`` and ``window_chain_start [S * capacity]``."""
        d = _save_arrays(self, self._KEYS, windows=False)
        if self.obs is not None and self.act is not None:
            both = np.concatenate([self.obs, self.act], axis=-1)  # [S, C, K, d + a]
            d["window_steps"], d["window_chain_start"] = pack_windows(
                both.reshape(-1, self.k, both.shape[-1]))
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output, or a state with the windows unpacked
        (``obs``, ``act``: checkpoints written before 2026-12-18). A rewards-only buffer also
        takes a full buffer's state (ignoring its observations and actions: a checkpoint
        written before lam = 0 runs kept rewards only); a full buffer needs them."""
        if self.rewards_only or "window_steps" not in d:
            _load_arrays(self, d, self._KEYS, () if self.rewards_only else ("obs", "act"),
                         "D2Buffer")
            return
        assert self.obs is not None and self.act is not None
        n_s, cap, k, obs_dim = self.obs.shape
        width = obs_dim + self.act.shape[-1]
        steps = d["window_steps"]
        if steps.ndim != 2 or steps.shape[1] != width or len(d["window_chain_start"]) != n_s * cap:
            raise ValueError(f"D2Buffer.load_state_dict: packed windows of width "
                             f"{steps.shape[1:]} for {len(d['window_chain_start'])} windows; "
                             f"accepted: width obs_dim + act_dim = {width} for S * capacity "
                             f"= {n_s * cap} windows (the same buffer's shape)")
        both = unpack_windows(steps, d["window_chain_start"], k).reshape(n_s, cap, k, width)
        _load_arrays(self, d, self._KEYS, (), "D2Buffer")
        self.obs[...] = both[..., :obs_dim]
        self.act[...] = both[..., obs_dim:]


class EpisodeTracker:
    """The running episode of every env (raw observations, sampled actions, raw rewards):
    what D2 stores when an episode finishes, and the training-return metrics.

    Args:
        n_seeds: ``S``.
        num_envs: envs per seed ``E``.
        t_max: the time limit (longest episode).
        obs_dim: observation size.
        act_dim: action size.
        rewards_only: track the rewards only (for a rewards-only :class:`D2Buffer`).
    """

    def __init__(self, n_seeds: int, num_envs: int, t_max: int, obs_dim: int,
                 act_dim: int, rewards_only: bool = False) -> None:
        self.rewards_only = rewards_only
        self.obs, self.act = _obs_act_arrays((n_seeds, num_envs, t_max), obs_dim, act_dim,
                                             rewards_only)
        self.rew = np.zeros((n_seeds, num_envs, t_max), dtype=np.float64)
        self.ret = np.zeros((n_seeds, num_envs))
        self._s, self._e = np.meshgrid(np.arange(n_seeds), np.arange(num_envs), indexing="ij")

    def record(self, pos: np.ndarray, raw_obs: np.ndarray, act: np.ndarray,
               rew: np.ndarray) -> None:
        """One step of every env: ``pos [S, E]`` its index in the running episode, the raw
        observation ``[S, E, d]`` the action was taken in, the action ``[S, E, a]``, the
        reward ``[S, E]``."""
        if self.obs is not None and self.act is not None:
            self.obs[self._s, self._e, pos] = raw_obs
            self.act[self._s, self._e, pos] = act
        self.rew[self._s, self._e, pos] = rew
        self.ret += rew

    def finish(self, ended: list[tuple[int, int]], pos: np.ndarray, d2: D2Buffer,
               returns: list[list[float]], lengths: list[list[int]],
               to_d2: np.ndarray | None = None) -> None:
        """Close the episodes of envs ``ended`` ((seed index, env) pairs, in order): append
        their return and length to ``returns[s]`` / ``lengths[s]`` and store their windows
        in ``d2``, unless ``to_d2 [S, E]`` (bool; default all True) is False for that env
        (DDPG: an episode with warm-up actions, which are not samples of the policy)."""
        for s, e in ended:
            length = int(pos[s, e]) + 1
            returns[s].append(float(self.ret[s, e]))
            lengths[s].append(length)
            if to_d2 is None or to_d2[s, e]:
                if d2.rewards_only != self.rewards_only:
                    raise ValueError(f"EpisodeTracker.finish: d2.rewards_only = "
                                     f"{d2.rewards_only} but the tracker's is "
                                     f"{self.rewards_only}; accepted: the same setting")
                obs = None if self.obs is None else self.obs[s, e, :length]
                act = None if self.act is None else self.act[s, e, :length]
                d2.add_episode(s, obs, act, self.rew[s, e, :length])
            self.ret[s, e] = 0.0

    def state_dict(self) -> dict[str, Any]:
        return _save_arrays(self, ("rew", "ret"))

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """As :meth:`D2Buffer.load_state_dict`."""
        _load_arrays(self, d, ("rew", "ret"), () if self.rewards_only else ("obs", "act"),
                     "EpisodeTracker")


class RolloutEpisodes:
    """Finished episodes of fixed-length rollouts, for D2: the rollout layout of
    Stable-Baselines3's ``RolloutBuffer`` and of CleanRL's PPO (``[T, E, ...]`` per rollout,
    ``E`` envs of one seed, an ``episode_starts`` flag per step).

    ``episode_starts[t, e]`` is True where step ``t`` of env ``e`` is the first of an episode
    (SB3's ``episode_starts``, CleanRL's ``dones``), and ``next_episode_starts[e]`` is the flag
    of the step after the rollout (SB3's ``_last_episode_starts``, CleanRL's ``next_done``):
    an episode ends at step ``t`` when the flag of step ``t + 1`` is set. An episode that runs
    on past a rollout's end is kept, per env, until it ends in a later rollout, so that its
    windows never cross an episode boundary and an episode cut across rollouts still gives
    all its windows. Steps of an episode whose beginning was not seen (after :meth:`cut`, or
    the first rollout flagging no start) are skipped until the env's next episode start, and
    an episode left unfinished when a rollout's first step is flagged as a start (an env
    reset, e.g. SB3's ``set_env``) is dropped: only whole episodes reach D2.

    Args:
        num_envs: ``E``.
    """

    def __init__(self, num_envs: int) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs: got {num_envs!r}, accepted: an int >= 1")
        self.num_envs = num_envs
        self._pending: list[list[tuple[np.ndarray | None, np.ndarray | None, np.ndarray]]] = [
            [] for _ in range(num_envs)]
        self._seen_start = np.zeros(num_envs, dtype=bool)  # the pending episode's start seen

    def cut(self) -> None:
        """Forget every env's unfinished episode (its steps will not all be seen: a rollout
        stopped early, an env reset): each env's next steps count from its next start."""
        self._pending = [[] for _ in range(self.num_envs)]
        self._seen_start[:] = False

    def add(self, d2: D2Buffer, seed_index: int, obs: np.ndarray | None,
            act: np.ndarray | None, rew: np.ndarray, episode_starts: np.ndarray,
            next_episode_starts: np.ndarray) -> int:
        """Store in ``d2`` (seed ``seed_index``) every episode that ends in this rollout.

        Args:
            d2: the buffer (:meth:`D2Buffer.add_episode` cuts and ranks the windows).
            seed_index: the seed's index in ``d2``.
            obs: ``[T, E, obs_dim]`` the observations the actions were taken in (``None``
                for a rewards-only ``d2``).
            act: ``[T, E, act_dim]`` the sampled actions (``None`` for a rewards-only ``d2``).
            rew: ``[T, E]`` the rewards of the H-term's reading (raw env rewards for the
                paper's).
            episode_starts: ``[T, E]`` bool, step ``t`` begins an episode.
            next_episode_starts: ``[E]`` bool, the step after the rollout begins one.

        Returns:
            The number of episodes stored. Episodes are stored in the order they end
            (by step, then env), as a step-by-step trainer would.
        """
        rew = np.asarray(rew, dtype=np.float64)
        if rew.ndim != 2 or rew.shape[1] != self.num_envs:
            raise ValueError(f"rew: got shape {rew.shape}, accepted: [T, {self.num_envs}]")
        t_len = rew.shape[0]
        starts = np.asarray(episode_starts, dtype=bool).reshape(t_len, self.num_envs)
        nxt = np.asarray(next_episode_starts, dtype=bool).reshape(self.num_envs)
        full = obs is not None and act is not None
        if full != (not d2.rewards_only):
            raise ValueError("obs, act: got " + ("arrays" if full else "None") + ", accepted: "
                             + ("None (d2 keeps rewards only)" if d2.rewards_only
                                else "[T, E, dim] arrays (d2 keeps whole windows)"))
        if full:
            obs = np.asarray(obs, dtype=np.float32).reshape(t_len, self.num_envs, -1)
            act = np.asarray(act, dtype=np.float32).reshape(t_len, self.num_envs, -1)
        ends = np.vstack([starts[1:], nxt[None]])  # step t is an episode's last
        finished: list[tuple[int, int, tuple]] = []
        for e in range(self.num_envs):
            begin = 0
            for t in range(t_len):
                if starts[t, e]:  # a new episode: whatever was pending did not finish
                    self._pending[e] = []
                    self._seen_start[e] = True
                    begin = t
                if ends[t, e]:
                    if self._seen_start[e]:
                        chunk = (None if not full else obs[begin:t + 1, e],  # type: ignore[index]
                                 None if not full else act[begin:t + 1, e],  # type: ignore[index]
                                 rew[begin:t + 1, e])
                        parts = [*self._pending[e], chunk]
                        finished.append((t, e, tuple(
                            None if parts[0][i] is None else np.concatenate([p[i] for p in parts])
                            for i in range(3))))
                    self._pending[e] = []
                    self._seen_start[e] = False
                    begin = t + 1
            if self._seen_start[e] and begin < t_len:
                sl = slice(begin, t_len)
                self._pending[e].append((None if not full else obs[sl, e].copy(),  # type: ignore[index]
                                         None if not full else act[sl, e].copy(),  # type: ignore[index]
                                         rew[sl, e].copy()))
        finished.sort(key=lambda x: (x[0], x[1]))
        for _, _, (o, a, r) in finished:
            d2.add_episode(seed_index, o, a, r)
        return len(finished)


def _save_arrays(obj: Any, keys: tuple[str, ...], windows: bool = True) -> dict[str, Any]:
    """Copies of ``obj.key`` for ``keys``, and, with ``windows``, of the observations and
    actions where ``obj`` keeps them (not rewards-only; :class:`D2Buffer` packs its own)."""
    kept = keys if obj.obs is None or not windows else (*keys, "obs", "act")
    return {key: getattr(obj, key).copy() for key in kept}


def _load_arrays(obj: Any, d: dict[str, Any], keys: tuple[str, ...],
                 full_keys: tuple[str, ...], what: str) -> None:
    """Copy ``d[key]`` into ``obj.key`` for ``keys`` and ``full_keys`` (the observations
    and actions of a full buffer), with a clear error for a rewards-only state."""
    missing = [k for k in full_keys if k not in d]
    if missing:
        raise ValueError(f"{what}.load_state_dict: the state has no {missing} (it was saved "
                         f"by a rewards-only buffer, lam = 0); accepted: the state of a full "
                         f"buffer (rewards_only=False)")
    for key in keys + full_keys:
        getattr(obj, key)[...] = d[key]
