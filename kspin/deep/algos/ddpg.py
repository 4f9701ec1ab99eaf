"""DDPG, DDPG+PER and DDPG+H (Algorithm 2 of the paper, eqs. (16), (58), Table 7).

DDPG (Lillicrap et al. 2016) with Table 7's settings: Adam 5e-4 for actor and critic, target
rate tau 1e-3, gamma 0.995, replay 1e6, 3 x 256 networks, batch 64. Where Table 7 is silent
the DDPG paper or CleanRL's ``ddpg_continuous_action.py`` decides, as each field's
docstring says. Per environment step of every seed (lockstep):

1. action ``a = eta(s) + eps``, ``eps ~ N(0, (delta * scale)^2)`` (Alg. 2 line 6; the first
   ``learning_starts`` steps: uniform random actions), executed clipped to the bounds;
2. the transition goes to the seed's replay D1 (``kspin/deep/replay.py``), the step to
   the running episode; a finished episode's best windows go to D2 (Sec. 4.1, as for PPO+H),
   unless it began during the warm-up (its random actions are not samples of pi~);
3. every ``train_freq`` steps (once ``learning_starts`` transitions are stored),
   ``gradient_steps`` updates, each (Alg. 2 lines 12-15): B transitions from D1 (uniform,
   or proportional to priority for DDPG+PER), critic step on
   ``(Q(s, a) - y)^2`` with ``y = r + gamma (1 - term) Q'(s', eta'(s'))``; every
   ``policy_frequency`` updates an actor step on

       L_actor = -mean_B Q(s, eta(s)) - lam * hterm_objective(log pi~(windows), rewards)

   where ``log pi~(a_j | s_j) = log N(a_j; eta(s_j), (delta * scale)^2)`` is the
   exploration Gaussian of eq. (16) at the stored (pre-clipping) actions of B' D2 windows,
   in the env's action space (the actor's output and the stored actions are both there),
   then both target networks move by tau.

Alg. 2 updates G times after each episode of T steps. With seeds in lockstep, episodes end
at different steps in different seeds, so the schedule is counted in environment steps:
``--train-freq T --gradient-steps G`` is Alg. 2 for episodes of T steps (MuJoCo episodes
that reach the time limit: T = 1000). The default, one update per step, is DDPG's.

Randomness per seed: one ``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws, in a
fixed order, the warm-up and exploration noise, the replay samples (uniform indices or PER's
stratified uniforms) and the D2 windows; the networks are initialised from
``derive_seed(seed, 3)`` (actor, then critic; the targets are copies).
"""

from __future__ import annotations

import copy
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from kspin.deep.algorithm import ActFn, Algorithm, register
from kspin.deep.config import HTermConfig, RunConfig, is_int, is_num
from kspin.deep.d2_buffer import D2Buffer, EpisodeTracker
from kspin.deep.envs import STREAM_INIT, STREAM_POLICY, derive_seed
from kspin.deep.hterm import hterm_objective
from kspin.deep.networks import (
    StackedDeterministicActor,
    StackedQCritic,
    gaussian_log_prob,
    soft_update,
    update_precision,
)
from kspin.deep.prioritized import PrioritizedSampler, beta_schedule
from kspin.deep.replay import ReplayBuffer, replay_nbytes

REPLAY_DIR = "replay"
"""Subdirectory of the run directory holding the replay arrays."""


def available_memory() -> int:
    """Bytes of memory available to a new allocation (``MemAvailable`` on Linux)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def _gib(n: int) -> str:
    return f"{n / 2**30:.2f} GiB"


@dataclass
class DDPGConfig(HTermConfig, RunConfig):
    """All settings of one run of DDPG, DDPG+PER (``prioritized_replay``) or DDPG+H
    (``lam > 0``).

    Defaults: Table 7 where it gives a value, else the DDPG paper or CleanRL (each field
    says which). ``lam`` defaults to 0 (plain DDPG; Table 7's DDPG+H value is
    ``--lam 0.125``), so that ``--algo ddpg`` and ``--algo ddpg-per`` are the paper's two
    baselines. Presets: ``paper`` (default) and ``cleanrl`` (CleanRL's DDPG values).
    """

    algo: ClassVar[str] = "ddpg"
    BF16: ClassVar[bool] = True
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "cleanrl": {"learning_rate": 3e-4, "tau": 0.005, "gamma": 0.99, "batch_size": 256,
                    "hidden_sizes": (256, 256), "policy_frequency": 2},
    }

    lam: float = 0.0
    """H-term temperature lambda; 0 is plain DDPG (Table 7's DDPG+H: 2^-3 = 0.125)."""

    # --- DDPG (Table 7 where given) ------------------------------------------------------------
    learning_rate: float = 5e-4
    """Adam step size of actor and critic (Table 7)."""
    adam_eps: float = 1e-8
    """Adam epsilon (PyTorch's default, as CleanRL)."""
    gamma: float = 0.995
    """Discount (Table 7)."""
    tau: float = 1e-3
    """Target network update rate (Table 7; the DDPG paper's 0.001)."""
    buffer_size: int = 1_000_000
    """Replay D1 slots per seed (Table 7: 10^6); at most ``total_steps`` are allocated."""
    batch_size: int = 64
    """Transitions per update (Table 7; the DDPG paper's 64)."""
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Hidden layers of actor and critic (Table 7: 3 x 256)."""
    activation: str = "relu"
    """Hidden activation (DDPG paper and CleanRL: relu) or ``tanh``."""
    exploration_noise: float = 0.1
    """delta: std of the Gaussian exploration noise, in units of the action half-range
    (CleanRL 0.1; Table 7 silent; the DDPG paper uses Ornstein-Uhlenbeck noise)."""
    learning_starts: int = 25_000
    """Uniform random actions for the first steps; updates start once this many transitions
    are stored (CleanRL 25,000; the DDPG paper has no warm-up)."""
    train_freq: int = 1
    """Updates happen every ``train_freq`` env steps (DDPG: 1; Alg. 2: T, an episode)."""
    gradient_steps: int = 1
    """Updates each time (DDPG: 1; Alg. 2: G)."""
    policy_frequency: int = 1
    """Actor and target updates every N critic updates (DDPG paper: 1; CleanRL: 2)."""
    steps_per_iteration: int = 1000
    """Env steps per seed per iteration (one metrics row; checkpoints count iterations)."""

    # --- DDPG+PER (Schaul et al. 2016, proportional) -------------------------------------------
    prioritized_replay: bool = False
    """Sample the critic's transitions proportionally to priority (``--algo ddpg-per``)."""
    per_alpha: float = 0.6
    """Priority exponent alpha (Schaul et al.: 0.6 for proportional)."""
    per_beta0: float = 0.4
    """Importance-sampling exponent beta at step 0, annealed linearly to 1 at the end."""
    per_eps: float = 1e-6
    """Priority ``|TD error| + per_eps`` (keeps every transition sampleable)."""

    # ----------------------------------------------------------------------------------------
    @property
    def iteration_steps(self) -> int:
        return self.steps_per_iteration

    @property
    def h_minibatch_samples(self) -> int:
        return self.batch_size

    @property
    def replay_capacity(self) -> int:
        """Slots allocated per seed: ``min(buffer_size, total_steps)``."""
        return min(self.buffer_size, self.run_steps)

    def _validate_fields(self) -> None:
        need = self.need
        need(self.num_envs == 1, "num_envs",
             "1 (DDPG steps one env per seed; batch seeds for parallel envs)")
        need(is_int(self.steps_per_iteration) and self.steps_per_iteration >= 1,
             "steps_per_iteration", "an int >= 1")
        need(is_int(self.total_steps) and self.total_steps >= self.steps_per_iteration,
             "total_steps", f"an int >= steps_per_iteration = {self.steps_per_iteration}")
        self._validate_learner()
        need(is_num(self.tau) and 0 < self.tau <= 1, "tau", "a float in (0, 1]")
        need(is_int(self.buffer_size) and self.buffer_size >= 1, "buffer_size", "an int >= 1")
        need(is_int(self.batch_size) and self.batch_size >= 1, "batch_size", "an int >= 1")
        need(is_num(self.exploration_noise) and self.exploration_noise >= 0,
             "exploration_noise", "a float >= 0")
        need(is_int(self.learning_starts) and 1 <= self.learning_starts <= self.total_steps,
             "learning_starts", f"an int in [1, total_steps = {self.total_steps}]")
        need(is_int(self.train_freq) and self.train_freq >= 1, "train_freq", "an int >= 1")
        need(is_int(self.gradient_steps) and self.gradient_steps >= 1, "gradient_steps",
             "an int >= 1")
        need(is_int(self.policy_frequency) and self.policy_frequency >= 1, "policy_frequency",
             "an int >= 1")
        need(is_num(self.per_alpha) and 0 <= self.per_alpha <= 1, "per_alpha",
             "a float in [0, 1]")
        need(is_num(self.per_beta0) and 0 <= self.per_beta0 <= 1, "per_beta0",
             "a float in [0, 1]")
        need(is_num(self.per_eps) and self.per_eps > 0, "per_eps", "a float > 0")
        self._validate_hterm()
        if self.lam > 0:
            need(self.exploration_noise > 0, "exploration_noise",
                 "a float > 0 when lam > 0 (the H-term's Gaussian has std delta)")

    def _validate_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        super()._validate_env(obs_space, act_space)
        if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
            raise ValueError(f"env_id: {self.env_id!r} has action space {act_space}, accepted: "
                             "an env with finite action bounds (DDPG's actor is tanh-scaled)")
        self._validate_k_fits()
        self._validate_memory(int(np.prod(obs_space.shape)), int(np.prod(act_space.shape)))

    def memory_bytes(self, obs_dim: int, act_dim: int) -> int:
        """Bytes of the run's replay buffers (and PER sum trees)."""
        n_s, cap = len(self.seeds), self.replay_capacity
        total = replay_nbytes(n_s, cap, obs_dim, act_dim)
        if self.prioritized_replay:
            total += n_s * 2 * (1 << max(cap - 1, 0).bit_length()) * 8
        return total

    def _validate_memory(self, obs_dim: int, act_dim: int) -> None:
        need_b, have = self.memory_bytes(obs_dim, act_dim), available_memory()
        if need_b > have:
            raise ValueError(
                f"buffer_size: got {self.buffer_size}, accepted: a size whose replay buffers "
                f"fit in memory: {len(self.seeds)} seeds x {self.replay_capacity} transitions "
                f"of {self.env_id} need {need_b} bytes ({_gib(need_b)}), {have} bytes "
                f"({_gib(have)}) are available; reduce --buffer-size (or --seeds)")

    def _resolved_fields(self) -> dict[str, Any]:
        return {**super()._resolved_fields(), **self._hterm_resolved_fields()}


class DDPG(Algorithm):
    """DDPG (+PER, +H) of ``S`` seeds: stacked actor, critic and their targets, two fused
    Adams, per-seed replay D1 (and priorities), D2 and generators.

    Sets torch's intra-op thread count to ``cfg.torch_threads`` (resolved) for the whole
    iteration (the action forwards are too small to be split either way), and flushes
    denormal floats to zero during an iteration (``torch.set_flush_denormal``; restored to
    off after it): as the ReLU networks train, denormal values appear in the
    matmuls and slowed an 8-seed HalfCheetah run from 15 to 24 ms per step here; values
    below 1.2e-38 read as 0 change nothing that matters to training.
    """

    config_class = DDPGConfig
    policy_description = "deterministic (the actor's output)"
    scalar_metrics = ("charts/replay_size", "charts/per_beta")
    per_seed_metrics = (
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/episodes",
        "charts/hvalue",
        "charts/d2_size",
        "losses/qf_loss",
        "losses/qf_values",
        "losses/actor_loss",
        "losses/hterm",
        "losses/td_abs",
    )
    loss_metrics = ("losses/qf_loss", "losses/actor_loss", "losses/hterm")

    def __init__(self, cfg: DDPGConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: DDPGConfig = cfg
        dev = self.device
        seeds = cfg.seeds
        n_s = len(seeds)
        d, a = self.envs.obs_dim, self.envs.act_dim
        low = torch.as_tensor(self.envs.low, dtype=torch.float32)
        high = torch.as_tensor(self.envs.high, dtype=torch.float32)
        init = [derive_seed(s, STREAM_INIT) for s in seeds]
        self.actor = StackedDeterministicActor(n_s, d, a, cfg.hidden_sizes, cfg.activation,
                                               low, high, init).to(dev)
        self.critic = StackedQCritic(n_s, d, a, cfg.hidden_sizes, cfg.activation,
                                     [derive_seed(s, STREAM_INIT, 1) for s in seeds]).to(dev)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.learning_rate,
                                          eps=cfg.adam_eps, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=cfg.learning_rate,
                                           eps=cfg.adam_eps, fused=True)
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in seeds]
        cap = cfg.replay_capacity
        replay_dir = run_dir / REPLAY_DIR
        need_b = cfg.memory_bytes(d, a)
        run_dir.mkdir(parents=True, exist_ok=True)
        free = shutil.disk_usage(run_dir).free
        existing = sum(f.stat().st_size for f in replay_dir.glob("*.npy")) \
            if replay_dir.exists() else 0
        if need_b > free + existing:
            raise ValueError(
                f"buffer_size: got {cfg.buffer_size}, accepted: a size whose replay buffers fit "
                f"on the disk of {run_dir}: they need {need_b} bytes ({_gib(need_b)}), "
                f"{free} bytes ({_gib(free)}) are free; reduce --buffer-size (or --seeds)")
        self.replay = ReplayBuffer(n_s, cap, d, a, replay_dir)
        self.per = (PrioritizedSampler(n_s, cap, cfg.per_alpha, cfg.per_eps)
                    if cfg.prioritized_replay else None)
        # lam = 0: D2 feeds Fig. 6's H value only, from the windows' rewards
        self.d2 = D2Buffer(n_s, cfg.d2_capacity, cfg.k, d, a, cfg.keep_fraction,
                           rewards_only=cfg.lam == 0)
        self.episodes = EpisodeTracker(n_s, 1, self.t_max, d, a, rewards_only=cfg.lam == 0)
        # exploration: std delta in units of the action half-range (eq. (16)'s Gaussian)
        self.noise_std = (cfg.exploration_noise * (self.envs.high - self.envs.low) / 2)
        self.h_logstd = torch.as_tensor(np.log(np.maximum(self.noise_std, 1e-12)),
                                        dtype=torch.float32, device=dev)
        self.t = 0  # env steps per seed so far
        self.n_updates = 0  # critic updates so far
        self.raw_obs = self.envs.reset_all()[:, 0]  # [S, d]

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        def params(m: torch.nn.Module) -> dict[str, torch.Tensor]:
            return {k: v.detach().cpu().clone() for k, v in m.state_dict().items()}

        cfg = self.cfg
        upcoming = cfg.checkpoint_every * cfg.steps_per_iteration
        return {
            "actor": params(self.actor),
            "critic": params(self.critic),
            "actor_target": params(self.actor_target),
            "critic_target": params(self.critic_target),
            "actor_opt": copy.deepcopy(self.actor_opt.state_dict()),
            "critic_opt": copy.deepcopy(self.critic_opt.state_dict()),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "replay": self.replay.state_dict(upcoming),
            "per": self.per.state_dict() if self.per is not None else None,
            "d2": self.d2.state_dict(),
            "episodes": self.episodes.state_dict(),
            "t": self.t,
            "n_updates": self.n_updates,
            "raw_obs": self.raw_obs.copy(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.actor_target.load_state_dict(st["actor_target"])
        self.critic_target.load_state_dict(st["critic_target"])
        self.actor_opt.load_state_dict(st["actor_opt"])
        self.critic_opt.load_state_dict(st["critic_opt"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        self.replay.load_state_dict(st["replay"])
        if self.per is not None:
            self.per.load_state_dict(st["per"])
        self.d2.load_state_dict(st["d2"])
        self.episodes.load_state_dict(st["episodes"])
        self.t = int(st["t"])
        self.n_updates = int(st["n_updates"])
        self.raw_obs = st["raw_obs"]

    def before_checkpoint(self, final: bool) -> None:
        self.replay.flush()

    # ------------------------------------------------------------------------------ acting
    @torch.no_grad()
    def _explore(self) -> np.ndarray:
        """Alg. 2 line 6 for every seed: ``[S, act_dim]`` (before clipping)."""
        lo, hi = self.envs.low, self.envs.high
        if self.t < self.cfg.learning_starts:
            return np.stack([r.uniform(lo, hi) for r in self.rngs])
        mean = self.actor(torch.as_tensor(self.raw_obs[:, None], dtype=torch.float32,
                                          device=self.device))[:, 0]
        noise = np.stack([r.standard_normal(lo.shape) for r in self.rngs]) * self.noise_std
        return mean.cpu().numpy().astype(np.float64) + noise

    # ------------------------------------------------------------------------------ update
    def _update(self, stats: dict[str, torch.Tensor]) -> None:
        """One critic update (and, every ``policy_frequency``, one actor + target update)."""
        cfg, dev = self.cfg, self.device
        n_s = len(cfg.seeds)
        if self.per is not None:
            beta = beta_schedule(self.t, cfg.run_steps, cfg.per_beta0)
            idx, w = self.per.sample(self.rngs, cfg.batch_size, self.replay.size, beta)
        else:
            idx, w = self.replay.sample_indices(self.rngs, cfg.batch_size), None
        b = {k: torch.as_tensor(v, device=dev) for k, v in self.replay.gather(idx).items()}
        with torch.no_grad():
            next_q = self.critic_target(b["next_obs"], self.actor_target(b["next_obs"]))
            y = b["rew"] + cfg.gamma * (1.0 - b["term"]) * next_q
        q = self.critic(b["obs"], b["act"])
        td = q - y
        if w is None:
            qf_loss = td.pow(2).mean(1)  # [S]
        else:
            qf_loss = (torch.as_tensor(w, dtype=torch.float32, device=dev) * td.pow(2)).mean(1)
        self.critic_opt.zero_grad(set_to_none=True)
        qf_loss.sum().backward()
        self.critic_opt.step()
        td_abs = td.detach().abs()
        if self.per is not None:
            td_np = td_abs.cpu().numpy().astype(np.float64)
            # a non-finite TD error is a seed diverging (its loss stops it after this
            # iteration, kspin/deep/divergence.py): its priorities fall to the minimum so that
            # its sampling stays defined until then; the other seeds' are untouched
            self.per.update(idx, np.where(np.isfinite(td_np), td_np, 0.0))
        self.n_updates += 1
        stats["qf_loss"] += qf_loss.detach()
        stats["qf_values"] += q.detach().mean(1)
        stats["td_abs"] += td_abs.mean(1)
        stats["n_critic"] += 1
        if self.n_updates % cfg.policy_frequency:
            return

        if cfg.lam > 0:  # Alg. 2 line 13: B' windows from D2, one actor pass with the batch
            hb = self.d2.h_batch(self.rngs, 1, cfg.resolved_windows_per_minibatch,
                                 cfg.resolved_h_gamma, cfg.h_reward_norm == "minmax",
                                 lambda x: x.astype(np.float32), dev)
            eta_all = self.actor(torch.cat([b["obs"], hb.obs[:, 0]], dim=1))
            eta = eta_all[:, :cfg.batch_size]
        else:
            eta = self.actor(b["obs"])
        for p in self.critic_params:  # dQ/da flows through the critic; its weight gradients
            p.requires_grad_(False)  # are not needed (and cost three matmuls)
        actor_loss = -self.critic(b["obs"], eta).mean(1)  # [S]
        for p in self.critic_params:
            p.requires_grad_(True)
        if cfg.lam > 0:
            logp = gaussian_log_prob(eta_all[:, cfg.batch_size:], self.h_logstd,
                                     hb.actions[:, 0])  # eq. (16)'s pi~ at the stored actions
            rew = hb.rewards[:, 0]  # [S, B', K]
            h = hterm_objective(logp.view(n_s, *rew.shape[1:]), rew, hb.gamma) * hb.mask
            # Alg. 2 line 14: eq. (56) with eq. (17)'s estimator, theta += alpha (grad J'
            # - lam grad H'), grad H' = -grad h (eq. (58) as printed drops that minus)
            loss = actor_loss - cfg.lam * h
            stats["hterm"] += h.detach()
        else:
            loss = actor_loss
        grads = torch.autograd.grad(loss.sum(), self.actor_params)
        for p, g in zip(self.actor_params, grads, strict=True):
            p.grad = g
        self.actor_opt.step()
        soft_update(self.actor_target, self.actor, cfg.tau)
        soft_update(self.critic_target, self.critic, cfg.tau)
        stats["actor_loss"] += actor_loss.detach()
        stats["n_actor"] += 1

    # ------------------------------------------------------------------------------ iteration
    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """``steps_per_iteration`` env steps of every seed and their updates."""
        torch.set_num_threads(self.update_threads)
        torch.set_flush_denormal(True)  # see the class docstring
        try:
            return self._iterate()
        finally:
            torch.set_flush_denormal(False)

    def _iterate(self) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        cfg = self.cfg
        n_s = len(cfg.seeds)
        zero = torch.zeros(n_s, device=self.device)
        stats = {k: zero.clone() for k in ("qf_loss", "qf_values", "td_abs", "actor_loss",
                                           "hterm", "n_critic", "n_actor")}
        ep_returns: list[list[float]] = [[] for _ in range(n_s)]
        ep_lengths: list[list[int]] = [[] for _ in range(n_s)]
        lo, hi = self.envs.low, self.envs.high
        for _ in range(cfg.steps_per_iteration):
            action = self._explore()
            executed = np.clip(action, lo, hi)
            pos = self.envs.ep_len.copy()
            next_raw, r, term, _trunc, final = self.envs.step(action[:, None])
            real_next = next_raw[:, 0].copy()
            for (s, _e), o in final.items():
                real_next[s] = o
            slot = self.replay.add(self.raw_obs, executed, r[:, 0], real_next, term[:, 0])
            if self.per is not None:
                self.per.add(np.full(n_s, slot))
            self.episodes.record(pos, self.raw_obs[:, None], action[:, None], r)
            # D2 holds episodes of pi~ only: one that began in the warm-up (uniform random
            # actions, first step t - pos < learning_starts) is not stored
            self.episodes.finish(sorted(final), pos, self.d2, ep_returns, ep_lengths,
                                 to_d2=self.t - pos >= cfg.learning_starts)
            self.raw_obs = next_raw[:, 0]
            self.t += 1
            if self.t >= cfg.learning_starts and self.t % cfg.train_freq == 0:
                with update_precision(cfg.precision, self.actor, self.critic,
                                      self.actor_target, self.critic_target):
                    for _ in range(cfg.gradient_steps):
                        self._update(stats)
        n_c = stats.pop("n_critic").cpu().numpy()
        n_a = stats.pop("n_actor").cpu().numpy()
        self.metric_counts = {"losses/qf_loss": n_c, "losses/actor_loss": n_a,
                              "losses/hterm": n_a if cfg.lam > 0 else np.ones(n_s)}

        def mean_of(key: str, n: np.ndarray) -> np.ndarray:
            v = stats[key].cpu().numpy().astype(np.float64)
            return np.where(n > 0, v / np.maximum(n, 1), np.nan)

        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_returns], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_lengths], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_returns], dtype=np.float64),
            "charts/hvalue": self.d2.h_values(cfg.resolved_h_gamma,
                                              minmax=cfg.h_reward_norm == "minmax"),
            "charts/d2_size": self.d2.size.astype(np.float64),
            "losses/qf_loss": mean_of("qf_loss", n_c),
            "losses/qf_values": mean_of("qf_values", n_c),
            "losses/actor_loss": mean_of("actor_loss", n_a),
            "losses/hterm": mean_of("hterm", n_a) if cfg.lam > 0 else np.zeros(n_s),
            "losses/td_abs": mean_of("td_abs", n_c),
        }
        beta = (beta_schedule(self.t, cfg.run_steps, cfg.per_beta0)
                if self.per is not None else float("nan"))
        return {"charts/replay_size": float(self.replay.size), "charts/per_beta": beta}, per_seed

    # ------------------------------------------------------------------------------ policy
    @torch.no_grad()
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(raw_obs, dtype=torch.float32, device=self.device)
        return self.actor(obs).cpu().numpy().astype(np.float64)

    def policy_state(self) -> dict[str, Any]:
        return {"actor": {k: v.detach().cpu().clone()
                          for k, v in self.actor.state_dict().items()}}

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        assert isinstance(cfg, DDPGConfig)
        s = seed_index
        sd = state["actor"]
        actor = StackedDeterministicActor(1, obs_dim, act_dim, cfg.hidden_sizes,
                                          cfg.activation, torch.zeros(act_dim),
                                          torch.zeros(act_dim), [0])
        actor.load_state_dict({k: (v if k.startswith("action_") else v[s : s + 1].clone())
                               for k, v in sd.items()})
        actor.eval()

        @torch.no_grad()
        def act(raw_obs: np.ndarray) -> np.ndarray:
            return actor(torch.as_tensor(raw_obs, dtype=torch.float32)).numpy().astype(
                np.float64)

        return act


register(DDPG, aliases={"ddpg-per": {"prioritized_replay": True}})
