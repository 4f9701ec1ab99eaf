"""PPO and PPO+H (Algorithm 1 of the paper, Table 6): config, rollout, update.

One iteration is one rollout of ``n_steps`` steps of every env of every seed in lockstep,
GAE, and ``update_epochs`` epochs of minibatch PPO (CleanRL's ``ppo_continuous_action.py``
loss, :func:`kspin.deep.ppo_update.ppo_update`) with the H-term of eq. (17) on D2 windows
when ``lam > 0``.

Randomness per seed: one ``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws, in a
fixed order, the action noise, the minibatch permutations and the D2 samples; the networks
are initialised from ``derive_seed(seed, 3)``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from kspin.deep.algorithm import ActFn, Algorithm, register
from kspin.deep.config import HTermConfig, RunConfig, is_int, is_num
from kspin.deep.d2_buffer import D2Buffer, EpisodeTracker, HBatch
from kspin.deep.envs import STREAM_INIT, STREAM_POLICY, derive_seed
from kspin.deep.gae import compute_gae
from kspin.deep.networks import StackedActorCritic, update_precision
from kspin.deep.normalize import ObsNormalizer, RewardNormalizer
from kspin.deep.ppo_update import STAT_NAMES, RolloutBatch, ppo_update

VALUE_PASS_ROWS = 65536
"""Most observations (all seeds together) in one pass of the rollout's batched critic."""


@dataclass
class PPOConfig(HTermConfig, RunConfig):
    """All settings of one run of PPO (``lam = 0``) or PPO+H (``lam > 0``).

    Defaults follow Table 6 of the paper where it gives a value and CleanRL's
    ``ppo_continuous_action.py`` where it is silent; each field's docstring says which.
    Presets: ``paper`` (default; Table 6, "Mini-batch size 32" read as 32 *samples* per
    minibatch, see ``docs/deep.md``) and ``cleanrl`` (32 minibatches of 64 samples, 2 x 64
    networks). Both bootstrap a time-limit truncation as SB3 does (``bootstrap_truncated``),
    where CleanRL's file ends the return there; ``bootstrap_truncated=False`` is CleanRL's.
    """

    algo: ClassVar[str] = "ppo"
    BF16: ClassVar[bool] = True
    H_REWARD_NORMS: ClassVar[tuple[str, ...]] = ("none", "minmax", "scaled")
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "cleanrl": {"minibatch_size": 64, "hidden_sizes": (64, 64)},
    }

    # --- PPO (Table 6 where given, CleanRL otherwise) --------------------------------------
    learning_rate: float = 3e-4
    """Adam step size (Table 6)."""
    anneal_lr: bool = True
    """Linear decay of the learning rate to 0 over the run (CleanRL)."""
    adam_eps: float = 1e-5
    """Adam epsilon (CleanRL)."""
    gamma: float = 0.99
    """Discount (Table 6)."""
    gae_lambda: float = 0.95
    """GAE parameter (Table 6)."""
    n_steps: int = 2048
    """Rollout length per environment per update (CleanRL ``num_steps``)."""
    minibatch_size: int = 32
    """Samples per minibatch. Table 6 "Mini-batch size 32" read as samples (CleanRL: 64)."""
    update_epochs: int = 10
    """Passes over each rollout (CleanRL)."""
    clip_coef: float = 0.2
    """PPO surrogate clipping range (CleanRL)."""
    clip_vloss: bool = True
    """Clipped value loss (CleanRL)."""
    ent_coef: float = 0.0
    """Entropy bonus weight (CleanRL)."""
    vf_coef: float = 0.5
    """Value loss weight (CleanRL)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, applied per seed (CleanRL)."""
    norm_adv: bool = True
    """Normalise advantages per minibatch (CleanRL)."""
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Hidden layers of actor and critic (Table 6: 3 x 256 for all networks)."""
    activation: str = "tanh"
    """Hidden activation, ``tanh`` (CleanRL) or ``relu``."""
    normalize_obs: bool = True
    """Running mean/std observation normalisation (gymnasium ``NormalizeObservation``)."""
    clip_obs: float = 10.0
    """Clip normalised observations to [-clip_obs, clip_obs] (CleanRL)."""
    normalize_reward: bool = True
    """Scale rewards by the running std of the discounted return (``NormalizeReward``)."""
    clip_reward: float = 10.0
    """Clip scaled rewards to [-clip_reward, clip_reward] (CleanRL)."""
    bootstrap_truncated: bool = True
    """On a time-limit truncation add gamma * V(final obs) to the reward (SB3; CleanRL: no)."""

    # ----------------------------------------------------------------------------------------
    @property
    def batch_size(self) -> int:
        """Samples per seed per rollout: ``n_steps * num_envs``."""
        return self.n_steps * self.num_envs

    @property
    def iteration_steps(self) -> int:
        """One rollout: ``n_steps * num_envs`` env steps per seed."""
        return self.batch_size

    @property
    def num_updates(self) -> int:
        """Number of rollout + update iterations: ``total_steps // batch_size``."""
        return self.num_iterations

    @property
    def h_minibatch_samples(self) -> int:
        return self.minibatch_size

    def _validate_fields(self) -> None:
        need = self.need
        need(is_int(self.n_steps) and self.n_steps >= 1, "n_steps", "an int >= 1")
        need(is_int(self.total_steps) and self.total_steps >= self.n_steps * self.num_envs,
             "total_steps", f"an int >= n_steps * num_envs = {self.n_steps * self.num_envs}")
        self._validate_learner()
        need(is_num(self.gae_lambda) and 0 <= self.gae_lambda <= 1, "gae_lambda",
             "a float in [0, 1]")
        mb_min = 2 if self.norm_adv is True else 1  # a std needs two samples
        need(is_int(self.minibatch_size) and mb_min <= self.minibatch_size <= self.batch_size,
             "minibatch_size", f"an int in [{mb_min}, n_steps * num_envs = {self.batch_size}]"
             + (" (norm_adv divides by the minibatch's advantage std)" if mb_min == 2 else ""))
        need(self.batch_size % self.minibatch_size == 0, "minibatch_size",
             f"a divisor of n_steps * num_envs = {self.batch_size}")
        need(is_int(self.update_epochs) and self.update_epochs >= 1, "update_epochs",
             "an int >= 1")
        need(is_num(self.clip_coef) and self.clip_coef > 0, "clip_coef", "a float > 0")
        need(is_num(self.ent_coef) and self.ent_coef >= 0, "ent_coef", "a float >= 0")
        need(is_num(self.vf_coef) and self.vf_coef >= 0, "vf_coef", "a float >= 0")
        need(is_num(self.max_grad_norm) and self.max_grad_norm > 0, "max_grad_norm",
             "a float > 0")
        need(is_num(self.clip_obs) and self.clip_obs > 0, "clip_obs", "a float > 0")
        need(is_num(self.clip_reward) and self.clip_reward > 0, "clip_reward", "a float > 0")
        need(not (self.lam > 0 and self.h_reward_norm == "scaled"
                  and self.normalize_reward is not True), "h_reward_norm",
             "'none' or 'minmax' with normalize_reward off ('scaled' divides the H-term's "
             "rewards by the reward normaliser's return scale, as the learner's are)")
        need(self.k <= self.n_steps, "k", f"an int in [1, n_steps = {self.n_steps}] (a "
             "window of the H-term at most one rollout long: with longer ones every window "
             "spans rollouts of older policies)")


class PPO(Algorithm):
    """PPO (+H) of ``S`` seeds: stacked actor-critic, one fused Adam, per-seed normalisers,
    generators and D2.

    Sets torch's intra-op thread count, process-wide as ``torch.set_num_threads`` does: 1
    during rollouts, ``cfg.torch_threads`` (resolved) during updates.
    """

    config_class = PPOConfig
    policy_description = "deterministic (Gaussian mean)"
    scalar_metrics = ("charts/learning_rate",)
    per_seed_metrics = (
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/episodes",
        "charts/hvalue",
        "charts/d2_size",
        *(f"losses/{k}" for k in STAT_NAMES),
        "losses/explained_variance",
    )
    loss_metrics = ("losses/policy_loss", "losses/value_loss", "losses/entropy",
                    "losses/hterm")
    gradient_metrics = ("losses/grad_norm",)

    def __init__(self, cfg: PPOConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: PPOConfig = cfg
        seeds = cfg.seeds
        n_s, n_e = len(seeds), cfg.num_envs
        d, a = self.envs.obs_dim, self.envs.act_dim
        self.model = StackedActorCritic(
            n_s, d, a, cfg.hidden_sizes, cfg.activation,
            [derive_seed(s, STREAM_INIT) for s in seeds],
        ).to(self.device)
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps, fused=True
        )
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in seeds]
        self.obs_norm = ObsNormalizer(n_s, d, cfg.clip_obs, enabled=cfg.normalize_obs)
        self.rew_norm = RewardNormalizer(n_s, n_e, cfg.gamma, cfg.clip_reward,
                                         enabled=cfg.normalize_reward)
        # lam = 0: D2 feeds Fig. 6's H value only, from the windows' rewards
        self.d2 = D2Buffer(n_s, cfg.d2_capacity, cfg.k, d, a, cfg.keep_fraction,
                           rewards_only=cfg.lam == 0)
        self.episodes = EpisodeTracker(n_s, n_e, self.t_max, d, a, rewards_only=cfg.lam == 0)
        raw = self.envs.reset_all()
        self.obs_norm.update(raw)
        self.raw_obs = raw
        self.obs = self.obs_norm.normalize(raw)

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {
            "model": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "obs_norm": self.obs_norm.rms.state_dict(),
            "rew_norm": self.rew_norm.state_dict(),
            "d2": self.d2.state_dict(),
            "episodes": self.episodes.state_dict(),
            "raw_obs": self.raw_obs.copy(),
            "obs": self.obs.copy(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.model.load_state_dict(st["model"])
        self.optimizer.load_state_dict(st["optimizer"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        self.obs_norm.rms.load_state_dict(st["obs_norm"])
        self.rew_norm.load_state_dict(st["rew_norm"])
        self.d2.load_state_dict(st["d2"])
        self.episodes.load_state_dict(st["episodes"])
        self.raw_obs = st["raw_obs"]
        self.obs = st["obs"]

    # ------------------------------------------------------------------------------ rollout
    @torch.no_grad()
    def rollout(self) -> tuple[RolloutBatch, list[list[float]], list[list[int]]]:
        """``n_steps`` steps of every env; returns the batch and finished episodes per seed.

        Only the actor runs at each step; the critic values ``V(o_t)`` of the whole rollout
        are batched passes at the end, ``VALUE_PASS_ROWS`` observations at most each (the
        critic does not change during a rollout), and the bootstrap values of truncated
        episodes' final observations one pass per step that has any.
        """
        cfg, dev = self.cfg, self.device
        n_s, n_e, t_len = len(cfg.seeds), cfg.num_envs, cfg.n_steps
        d, a = self.envs.obs_dim, self.envs.act_dim
        obs_buf = torch.zeros((t_len, n_s, n_e, d), device=dev)
        act_buf = torch.zeros((t_len, n_s, n_e, a), device=dev)
        logp_buf = torch.zeros((t_len, n_s, n_e), device=dev)
        rew_buf = np.zeros((t_len, n_s, n_e), dtype=np.float32)
        end_buf = np.zeros((t_len, n_s, n_e), dtype=np.float32)
        ep_returns: list[list[float]] = [[] for _ in range(n_s)]
        ep_lengths: list[list[int]] = [[] for _ in range(n_s)]
        model = self.model
        for t in range(t_len):
            obs_t = torch.as_tensor(self.obs, device=dev)
            mean, logstd = model.mean_logstd(obs_t)
            noise = np.stack([r.standard_normal((n_e, a)) for r in self.rngs]).astype(np.float32)
            action = mean + logstd.exp() * torch.as_tensor(noise, device=dev)
            logp = model.log_prob(mean, logstd, action)
            obs_buf[t], act_buf[t], logp_buf[t] = obs_t, action, logp
            act_np = action.cpu().numpy()

            pos = self.envs.ep_len.copy()  # step index within the running episode
            next_raw, r, term, trunc, final = self.envs.step(act_np.astype(np.float64))
            self.episodes.record(pos, self.raw_obs, act_np, r)
            ends = term | trunc
            r_norm = self.rew_norm(r, ends)
            if cfg.bootstrap_truncated and trunc.any():
                fin = np.zeros_like(self.raw_obs)
                for (s, e), o in final.items():
                    fin[s, e] = o
                v_fin = model.value(torch.as_tensor(self.obs_norm.normalize(fin), device=dev))
                r_norm = r_norm + cfg.gamma * v_fin.cpu().numpy().astype(np.float64) * trunc
            self.episodes.finish(sorted(final), pos, self.d2, ep_returns, ep_lengths)
            rew_buf[t] = r_norm
            end_buf[t] = ends
            self.obs_norm.update(next_raw)
            self.raw_obs = next_raw
            self.obs = self.obs_norm.normalize(next_raw)

        # V(o_t) for every step, batched: [T, S, E, d] -> [S, T'*E, d] -> [T', S, E] per chunk
        # of T' steps (at most VALUE_PASS_ROWS rows per pass, to bound the activations' memory)
        chunk = max(1, VALUE_PASS_ROWS // (n_s * n_e))
        val_buf = torch.cat([
            model.value(obs_buf[t0:t0 + chunk].transpose(0, 1).reshape(n_s, -1, d))
            .view(n_s, -1, n_e).transpose(0, 1)
            for t0 in range(0, t_len, chunk)
        ])
        last_v = model.value(torch.as_tensor(self.obs, device=dev))
        rew_t = torch.as_tensor(rew_buf, device=dev)
        adv, ret = compute_gae(rew_t, val_buf, torch.as_tensor(end_buf, device=dev), last_v,
                               cfg.gamma, cfg.gae_lambda)

        def flat(x: torch.Tensor) -> torch.Tensor:  # [T, S, E, ...] -> [S, T*E, ...]
            x = x.transpose(0, 1)
            return x.reshape(n_s, t_len * n_e, *x.shape[3:])

        batch = RolloutBatch(flat(obs_buf), flat(act_buf), flat(logp_buf), flat(val_buf),
                             flat(adv), flat(ret))
        return batch, ep_returns, ep_lengths

    def h_batch(self, n_minibatches: int) -> HBatch:
        """Sample ``B'`` D2 windows per minibatch for every seed (Alg. 1 line 13)."""
        cfg = self.cfg
        return self.d2.h_batch(self.rngs, n_minibatches, cfg.resolved_windows_per_minibatch,
                               cfg.resolved_h_gamma, cfg.h_reward_norm == "minmax",
                               self.obs_norm.normalize, self.device, *self._h_reward_scale())

    def _h_reward_scale(self) -> tuple[np.ndarray | None, float]:
        """``h_reward_norm == "scaled"``: the reward normaliser's divisors and clip."""
        if self.cfg.h_reward_norm != "scaled":
            return None, math.inf
        return self.rew_norm.scale(), self.cfg.clip_reward

    # ------------------------------------------------------------------------------ one update
    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """One rollout + PPO(+H) update."""
        cfg = self.cfg
        lr = cfg.learning_rate
        if cfg.anneal_lr:
            lr = (1.0 - (iteration - 1.0) / cfg.num_updates) * cfg.learning_rate
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        torch.set_num_threads(1)  # the rollout's forwards are too small for threads
        batch, ep_ret, ep_len = self.rollout()
        torch.set_num_threads(self.update_threads)
        n = cfg.batch_size
        perms = np.stack([np.stack([r.permutation(n) for r in self.rngs])
                          for _ in range(cfg.update_epochs)])  # [epochs, S, N]
        hb = None
        if cfg.lam > 0:
            hb = self.h_batch(cfg.update_epochs * (n // cfg.minibatch_size))
        with update_precision(cfg.precision, self.model):
            stats = ppo_update(
                self.model, self.optimizer, batch, perms, cfg.minibatch_size, cfg.clip_coef,
                cfg.clip_vloss, cfg.ent_coef, cfg.vf_coef, cfg.max_grad_norm, cfg.norm_adv,
                lam=cfg.lam, hbatch=hb,
            )
        with torch.no_grad():
            y = batch.returns
            var_y = y.var(1)
            ev = 1.0 - (y - batch.values).var(1) / var_y
            ev = torch.where(var_y == 0, torch.full_like(ev, float("nan")), ev)
        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_ret], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_len], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_ret], dtype=np.float64),
            "charts/hvalue": self.d2.h_values(cfg.resolved_h_gamma,
                                              cfg.h_reward_norm == "minmax",
                                              *self._h_reward_scale()),
            "charts/d2_size": self.d2.size.astype(np.float64),
        }
        for key, val in stats.items():
            per_seed[f"losses/{key}"] = val.cpu().numpy().astype(np.float64)
        per_seed["losses/explained_variance"] = ev.cpu().numpy().astype(np.float64)
        return {"charts/learning_rate": lr}, per_seed

    # ------------------------------------------------------------------------------ policy
    @torch.no_grad()
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        """The Gaussian mean, observations normalised with the current (final) statistics."""
        obs_t = torch.as_tensor(self.obs_norm.normalize(raw_obs), device=self.device)
        return self.model.actor_mean(obs_t).cpu().numpy().astype(np.float64)

    def policy_state(self) -> dict[str, Any]:
        return {
            "model": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "obs_norm": {k: torch.as_tensor(v)
                         for k, v in self.obs_norm.rms.state_dict().items()},
        }

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        assert isinstance(cfg, PPOConfig)
        s = seed_index
        model = StackedActorCritic(1, obs_dim, act_dim, cfg.hidden_sizes, cfg.activation, [0])
        model.load_state_dict({k: v[s : s + 1].clone() for k, v in state["model"].items()})
        model.eval()
        norm = ObsNormalizer(len(cfg.seeds), obs_dim, cfg.clip_obs, enabled=cfg.normalize_obs)
        norm.rms.load_state_dict({k: v.numpy() for k, v in state["obs_norm"].items()})
        one = ObsNormalizer(1, obs_dim, cfg.clip_obs, enabled=cfg.normalize_obs)
        one.rms = norm.rms.select(s)

        @torch.no_grad()
        def act(raw_obs: np.ndarray) -> np.ndarray:
            z = torch.as_tensor(one.normalize(raw_obs))
            return model.actor_mean(z).numpy().astype(np.float64)

        return act


register(PPO)
