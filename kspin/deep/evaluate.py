"""Deterministic evaluation (Gaussian mean action) and ``load_policy``.

Episode ``j`` of run seed ``seed`` starts from ``env.reset(seed=derive_seed(seed, 4, j))``
(the same test episodes for PPO and PPO+H runs of the same seed). Observations are
normalised with the run's final statistics, frozen. Up to ``parallel`` episodes per seed run
side by side (one batched forward for all seeds); each episode's return does not depend on
which others run beside it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kspin.deep.checkpoint import CHECKPOINT, CONFIG, POLICY
from kspin.deep.config import PPOConfig
from kspin.deep.envs import STREAM_EVAL, derive_seed, make_env
from kspin.deep.networks import StackedActorCritic
from kspin.deep.normalize import ObsNormalizer


@torch.no_grad()
def evaluate(
    model: StackedActorCritic,
    obs_norm: ObsNormalizer,
    cfg: PPOConfig,
    n_episodes: int,
    parallel: int = 10,
) -> dict[str, Any]:
    """Run ``n_episodes`` deterministic test episodes per seed.

    Returns:
        ``{"seeds": {str(seed): {"returns": [...], "lengths": [...], "reset_seeds": [...],
        "mean": m, "std": s}}, "mean_of_seed_means": ..., "std_of_seed_means": ...}``
        (``std`` with ``ddof=0``; the means and stds are ``None`` when ``n_episodes == 0``).
        Episode ``j`` of a seed starts from ``reset_seeds[j]``, so its return depends only on
        the policy and ``j``, up to float32 round-off of the batched actor pass (at most
        ``parallel`` episodes of a seed run side by side; :func:`load_policy` runs one).
    """
    n_s = len(cfg.seeds)
    t_max = cfg.resolved_max_episode_steps()
    par = max(1, min(parallel, n_episodes))
    envs = [[make_env(cfg.env_id) for _ in range(par)] for _ in range(n_s)]
    low = np.asarray(envs[0][0].action_space.low, dtype=np.float64)
    high = np.asarray(envs[0][0].action_space.high, dtype=np.float64)
    obs_dim = obs_norm.rms.mean.shape[1]
    device = next(model.parameters()).device
    raw = np.zeros((n_s, par, obs_dim))
    ep_of = np.full((n_s, par), -1, dtype=np.int64)  # episode index a slot runs, -1 = idle
    ret = np.zeros((n_s, par))
    length = np.zeros((n_s, par), dtype=np.int64)
    returns = np.zeros((n_s, n_episodes))
    lengths = np.zeros((n_s, n_episodes), dtype=np.int64)
    next_ep = np.zeros(n_s, dtype=np.int64)

    def start(s: int, e: int) -> None:
        j = int(next_ep[s])
        if j >= n_episodes:
            ep_of[s, e] = -1
            return
        next_ep[s] += 1
        ep_of[s, e] = j
        obs, _ = envs[s][e].reset(seed=derive_seed(cfg.seeds[s], STREAM_EVAL, j))
        raw[s, e] = obs
        ret[s, e] = 0.0
        length[s, e] = 0

    for s in range(n_s):
        for e in range(par):
            start(s, e)
    while (ep_of >= 0).any():
        obs_t = torch.as_tensor(obs_norm.normalize(raw), device=device)
        act = model.actor_mean(obs_t).cpu().numpy().astype(np.float64)
        act = np.clip(act, low, high)
        for s in range(n_s):
            for e in range(par):
                if ep_of[s, e] < 0:
                    continue
                obs, r, term, trunc, _ = envs[s][e].step(act[s, e])
                ret[s, e] += r
                length[s, e] += 1
                raw[s, e] = obs
                if term or trunc or length[s, e] >= t_max:
                    returns[s, ep_of[s, e]] = ret[s, e]
                    lengths[s, ep_of[s, e]] = length[s, e]
                    start(s, e)
    for row in envs:
        for env in row:
            env.close()
    per_seed = {}
    for s, seed in enumerate(cfg.seeds):
        per_seed[str(seed)] = {
            "returns": [float(x) for x in returns[s]],
            "lengths": [int(x) for x in lengths[s]],
            "reset_seeds": [derive_seed(seed, STREAM_EVAL, j) for j in range(n_episodes)],
            "mean": float(returns[s].mean()) if n_episodes else None,  # JSON null
            "std": float(returns[s].std()) if n_episodes else None,
        }
    means = np.array([v["mean"] for v in per_seed.values()], dtype=np.float64)
    return {
        "env_id": cfg.env_id,
        "episodes_per_seed": n_episodes,
        "policy": "deterministic (Gaussian mean), clipped to the action bounds",
        "seeds": per_seed,
        "mean_of_seed_means": float(means.mean()) if n_episodes else None,
        "std_of_seed_means": float(means.std()) if n_episodes else None,
    }


class Policy:
    """Deterministic policy of one seed: raw observation(s) -> action(s), normalisation included.

    Call with ``obs`` of shape ``[obs_dim]`` or ``[B, obs_dim]``; returns a float64 action of
    shape ``[act_dim]`` or ``[B, act_dim]`` (Gaussian mean, clipped to the action bounds).
    """

    def __init__(
        self,
        model: StackedActorCritic,
        obs_norm: ObsNormalizer,
        low: np.ndarray,
        high: np.ndarray,
    ) -> None:
        self.model = model
        self.obs_norm = obs_norm
        self.low = low
        self.high = high

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        xb = x[None, None, :] if single else x[None, :, :]
        z = torch.as_tensor(self.obs_norm.normalize(xb))
        a = self.model.actor_mean(z)[0].numpy().astype(np.float64)
        a = np.clip(a, self.low, self.high)
        return a[0] if single else a


def load_policy(run_dir: str | Path, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The trained deterministic policy of run seed ``seed`` in ``run_dir``.

    Reads ``policy.pt`` (written at the end of a run) or, for an unfinished run, the latest
    ``checkpoint.pt``. Returns a :class:`Policy`.
    """
    run_dir = Path(run_dir)
    cfg_path = run_dir / CONFIG
    if not cfg_path.exists():
        raise ValueError(f"run_dir: {run_dir} has no {CONFIG}; accepted: a kspin.deep run dir")
    cfg = PPOConfig.from_dict(json.loads(cfg_path.read_text()))
    if seed not in cfg.seeds:
        raise ValueError(f"seed: got {seed}, accepted: one of the run's seeds {list(cfg.seeds)}")
    path = run_dir / POLICY if (run_dir / POLICY).exists() else run_dir / CHECKPOINT
    if not path.exists():
        raise ValueError(f"run_dir: {run_dir} has neither {POLICY} nor {CHECKPOINT}")
    state = torch.load(path, map_location="cpu", weights_only=False)
    s = cfg.seeds.index(seed)
    env = make_env(cfg.env_id)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    env.close()
    model = StackedActorCritic(1, obs_dim, act_dim, cfg.hidden_sizes, cfg.activation, [0])
    model.load_state_dict({k: v[s : s + 1].clone() for k, v in state["model"].items()})
    model.eval()
    norm = ObsNormalizer(1, obs_dim, cfg.clip_obs, enabled=cfg.normalize_obs)
    full = ObsNormalizer(len(cfg.seeds), obs_dim, cfg.clip_obs)
    full.rms.load_state_dict(state["obs_norm"])
    norm.rms = full.rms.select(s)
    return Policy(model, norm, low, high)
