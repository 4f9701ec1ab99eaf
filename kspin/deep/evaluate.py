"""Deterministic evaluation of any algorithm's policy, and the :class:`Policy` users call.

Episode ``j`` of run seed ``seed`` starts from ``env.reset(seed=derive_seed(seed, 4, j))``
(the same test episodes for every algorithm and H-term setting of the same seed). The policy
is the algorithm's deterministic one (PPO: the Gaussian mean with the run's final
observation statistics, frozen; DDPG: the actor's output), clipped to the action bounds.
Up to ``parallel`` episodes per seed run side by side (one batched forward for all seeds);
each episode's return does not depend on which others run beside it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch

from kspin.deep.config import RunConfig
from kspin.deep.envs import (
    STREAM_EVAL,
    action_bounds,
    derive_seed,
    discrete_actions,
    make_env,
    obs_encoder,
)


@torch.no_grad()
def evaluate(
    act: Callable[[np.ndarray], np.ndarray],
    cfg: RunConfig,
    n_episodes: int,
    parallel: int = 10,
    description: str = "deterministic",
    diverged: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Run ``n_episodes`` deterministic test episodes per seed.

    Args:
        act: raw observations ``[S, B, obs_dim]`` -> actions ``[S, B, act_dim]`` (the
            algorithm's deterministic policy of every seed; clipped here).
        cfg: the run's config (env, seeds, time limit).
        n_episodes: test episodes per seed.
        parallel: episodes of a seed run side by side.
        description: what the policy is (written into the result's ``policy``).
        diverged: str(seed) -> divergence record (``kspin/deep/divergence.py``) of seeds
            whose training diverged: they get no test episodes; their entry is
            ``{"diverged": record, "returns": [], ..., "mean": None, "std": None}``, the
            means and stds across seeds are over the other seeds (``None`` if none is left),
            and ``diverged_seeds`` lists them (a key present only when a seed diverged).

    Returns:
        ``{"seeds": {str(seed): {"returns": [...], "lengths": [...], "reset_seeds": [...],
        "mean": m, "std": s}}, "mean_of_seed_means": ..., "std_of_seed_means": ...}``
        (``std`` with ``ddof=0``; the means and stds are ``None`` when ``n_episodes == 0``).
        Episode ``j`` of a seed starts from ``reset_seeds[j]``, so its return depends only on
        the policy and ``j``, up to float32 round-off of the batched actor pass (at most
        ``parallel`` episodes of a seed run side by side; :func:`load_policy` runs one).
    """
    n_s = len(cfg.seeds)
    diverged = dict(diverged or {})
    unknown = sorted(set(diverged) - {str(s) for s in cfg.seeds})
    if unknown:
        raise ValueError(f"diverged: got seeds {unknown}, accepted: seeds of the run "
                         f"{list(cfg.seeds)}")
    n_eps = np.array([0 if str(s) in diverged else n_episodes for s in cfg.seeds])
    t_max = cfg.resolved_max_episode_steps()
    par = max(1, min(parallel, n_episodes))
    envs = [[make_env(cfg.env_id, cfg.env_kwargs) for _ in range(par)] for _ in range(n_s)]
    disc = discrete_actions(envs[0][0].action_space)  # Discrete: index 0..n-1 (envs.py)
    low, high, _ = action_bounds(envs[0][0].action_space)
    obs_dim, encode = obs_encoder(envs[0][0].observation_space)  # Discrete: one-hot
    raw = np.zeros((n_s, par, obs_dim))
    ep_of = np.full((n_s, par), -1, dtype=np.int64)  # episode index a slot runs, -1 = idle
    ret = np.zeros((n_s, par))
    length = np.zeros((n_s, par), dtype=np.int64)
    returns = np.zeros((n_s, n_episodes))
    lengths = np.zeros((n_s, n_episodes), dtype=np.int64)
    next_ep = np.zeros(n_s, dtype=np.int64)

    def start(s: int, e: int) -> None:
        j = int(next_ep[s])
        if j >= n_eps[s]:
            ep_of[s, e] = -1
            return
        next_ep[s] += 1
        ep_of[s, e] = j
        obs, _ = envs[s][e].reset(seed=derive_seed(cfg.seeds[s], STREAM_EVAL, j))
        raw[s, e] = obs if encode is None else encode(obs)
        ret[s, e] = 0.0
        length[s, e] = 0

    for s in range(n_s):
        for e in range(par):
            start(s, e)
    while (ep_of >= 0).any():
        a = np.clip(act(raw), low, high)
        for s in range(n_s):
            for e in range(par):
                if ep_of[s, e] < 0:
                    continue
                act_se = a[s, e] if disc is None else disc[1] + int(a[s, e, 0])
                obs, r, term, trunc, _ = envs[s][e].step(act_se)
                ret[s, e] += r
                length[s, e] += 1
                raw[s, e] = obs if encode is None else encode(obs)
                if term or trunc or length[s, e] >= t_max:
                    returns[s, ep_of[s, e]] = ret[s, e]
                    lengths[s, ep_of[s, e]] = length[s, e]
                    start(s, e)
    for row in envs:
        for env in row:
            env.close()
    per_seed = {}
    for s, seed in enumerate(cfg.seeds):
        m = int(n_eps[s])
        per_seed[str(seed)] = {
            **({"diverged": dict(diverged[str(seed)])} if str(seed) in diverged else {}),
            "returns": [float(x) for x in returns[s, :m]],
            "lengths": [int(x) for x in lengths[s, :m]],
            "reset_seeds": [derive_seed(seed, STREAM_EVAL, j) for j in range(m)],
            "mean": float(returns[s, :m].mean()) if m else None,  # JSON null
            "std": float(returns[s, :m].std()) if m else None,
        }
    means = np.array([v["mean"] for v in per_seed.values() if v["mean"] is not None],
                     dtype=np.float64)
    return {
        "env_id": cfg.env_id,
        "episodes_per_seed": n_episodes,
        "policy": f"{description}, clipped to the action bounds",
        "seeds": per_seed,
        "mean_of_seed_means": float(means.mean()) if means.size else None,
        "std_of_seed_means": float(means.std()) if means.size else None,
        **({"diverged_seeds": sorted(int(s) for s in diverged)} if diverged else {}),
    }


class Policy:
    """Deterministic policy of one seed: raw observation(s) -> action(s).

    Call with ``obs`` of shape ``[obs_dim]`` or ``[B, obs_dim]``; returns a float64 action of
    shape ``[act_dim]`` or ``[B, act_dim]``, clipped to the action bounds (any observation
    normalisation of the algorithm is inside ``act``). Built by
    :func:`kspin.deep.load_policy`.

    Args:
        act: raw observations ``[1, B, obs_dim]`` -> actions ``[1, B, act_dim]``.
        low: action lower bounds.
        high: action upper bounds.
        encode: for a ``Discrete`` observation space, the one-hot encoder
            (:func:`kspin.deep.envs.obs_encoder`): the policy then takes state indices.
    """

    def __init__(self, act: Callable[[np.ndarray], np.ndarray], low: np.ndarray,
                 high: np.ndarray, encode: Callable[[Any], np.ndarray] | None = None) -> None:
        self.act = act
        self.low = low
        self.high = high
        self.encode = encode

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.encode is not None:  # Discrete observations: an index (or [B] indices)
            idx = np.asarray(obs)
            x = np.stack([self.encode(o) for o in idx.reshape(-1)])
            x = x[0] if idx.ndim == 0 else x
        else:
            x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        xb = x[None, None, :] if single else x[None, :, :]
        a = np.clip(self.act(xb)[0], self.low, self.high)
        return a[0] if single else a
