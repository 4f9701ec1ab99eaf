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
``derive_seed(seed, 3)`` (the actor) and ``derive_seed(seed, 3, 1)`` (the critic; the targets
are copies).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from kspin.deep.algorithm import ActFn, register
from kspin.deep.config import RunConfig, is_int, is_num
from kspin.deep.envs import STREAM_INIT, derive_seed
from kspin.deep.hterm import masked_hterm
from kspin.deep.networks import (
    StackedDeterministicActor,
    StackedQCritic,
    gaussian_log_prob,
    soft_update,
)
from kspin.deep.off_policy import (
    OffPolicyAlgorithm,
    OffPolicyConfig,
    mean_per_update,
    module_state,
    seed_slice,
)


@dataclass
class DDPGConfig(OffPolicyConfig):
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
    def _validate_fields(self) -> None:
        super()._validate_fields()
        need = self.need
        need(is_num(self.tau) and 0 < self.tau <= 1, "tau", "a float in (0, 1]")
        need(is_num(self.exploration_noise) and self.exploration_noise >= 0,
             "exploration_noise", "a float >= 0")
        need(is_int(self.policy_frequency) and self.policy_frequency >= 1, "policy_frequency",
             "an int >= 1")
        if self.lam > 0:
            need(self.exploration_noise > 0, "exploration_noise",
                 "a float > 0 when lam > 0 (the H-term's Gaussian has std delta)")


class DDPG(OffPolicyAlgorithm):
    """DDPG (+PER, +H) of ``S`` seeds: stacked actor, critic and their targets, two fused
    Adams, on the off-policy base (per-seed replay D1 and priorities, D2, generators, the
    step loop: ``kspin/deep/off_policy.py``).
    """

    config_class = DDPGConfig
    policy_description = "deterministic (the actor's output)"
    per_seed_metrics = (
        *OffPolicyAlgorithm.ROLLOUT_METRICS,
        "losses/qf_loss",
        "losses/qf_values",
        "losses/actor_loss",
        "losses/hterm",
        "losses/td_abs",
    )
    loss_metrics = ("losses/qf_loss", "losses/actor_loss", "losses/hterm")
    update_stats = ("qf_loss", "qf_values", "td_abs", "actor_loss", "hterm", "n_critic",
                    "n_actor")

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
        # exploration: std delta in units of the action half-range (eq. (16)'s Gaussian)
        self.noise_std = (cfg.exploration_noise * (self.envs.high - self.envs.low) / 2)
        self.h_logstd = torch.as_tensor(np.log(np.maximum(self.noise_std, 1e-12)),
                                        dtype=torch.float32, device=dev)

    # ------------------------------------------------------------------------------ state
    def learner_state(self) -> dict[str, Any]:
        return {
            "actor": module_state(self.actor),
            "critic": module_state(self.critic),
            "actor_target": module_state(self.actor_target),
            "critic_target": module_state(self.critic_target),
            "actor_opt": copy.deepcopy(self.actor_opt.state_dict()),
            "critic_opt": copy.deepcopy(self.critic_opt.state_dict()),
        }

    def load_learner_state(self, st: dict[str, Any]) -> None:
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.actor_target.load_state_dict(st["actor_target"])
        self.critic_target.load_state_dict(st["critic_target"])
        self.actor_opt.load_state_dict(st["actor_opt"])
        self.critic_opt.load_state_dict(st["critic_opt"])

    # ------------------------------------------------------------------------------ acting
    @torch.no_grad()
    def policy_action(self) -> np.ndarray:
        """Alg. 2 line 6 for every seed after the warm-up: ``eta(s) + eps``, ``[S, act_dim]``."""
        lo = self.envs.low
        mean = self.actor(torch.as_tensor(self.raw_obs[:, None], dtype=torch.float32,
                                          device=self.device))[:, 0]
        noise = np.stack([r.standard_normal(lo.shape) for r in self.rngs]) * self.noise_std
        return mean.cpu().numpy().astype(np.float64) + noise

    # ------------------------------------------------------------------------------ update
    def update(self, stats: dict[str, torch.Tensor]) -> None:
        """One critic update (and, every ``policy_frequency``, one actor + target update)."""
        cfg, dev = self.cfg, self.device
        b, idx, w = self.sample_batch()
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
        self.update_priorities(idx, td_abs)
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
            h = masked_hterm(logp, hb.rewards[:, 0], hb.gamma, hb.mask)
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

    def update_metrics(self, stats: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        n_s = len(self.cfg.seeds)
        n_c = stats.pop("n_critic").cpu().numpy()
        n_a = stats.pop("n_actor").cpu().numpy()
        lam = self.cfg.lam
        self.metric_counts = {"losses/qf_loss": n_c, "losses/actor_loss": n_a,
                              "losses/hterm": n_a if lam > 0 else np.ones(n_s)}
        return {
            "losses/qf_loss": mean_per_update(stats["qf_loss"], n_c),
            "losses/qf_values": mean_per_update(stats["qf_values"], n_c),
            "losses/actor_loss": mean_per_update(stats["actor_loss"], n_a),
            "losses/hterm": mean_per_update(stats["hterm"], n_a) if lam > 0 else np.zeros(n_s),
            "losses/td_abs": mean_per_update(stats["td_abs"], n_c),
        }

    # ------------------------------------------------------------------------------ policy
    @torch.no_grad()
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(raw_obs, dtype=torch.float32, device=self.device)
        return self.actor(obs).cpu().numpy().astype(np.float64)

    def policy_state(self) -> dict[str, Any]:
        return {"actor": module_state(self.actor)}

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        assert isinstance(cfg, DDPGConfig)
        s = seed_index
        sd = state["actor"]
        actor = StackedDeterministicActor(1, obs_dim, act_dim, cfg.hidden_sizes,
                                          cfg.activation, torch.zeros(act_dim),
                                          torch.zeros(act_dim), [0])
        actor.load_state_dict(seed_slice(sd, s))
        actor.eval()

        @torch.no_grad()
        def act(raw_obs: np.ndarray) -> np.ndarray:
            return actor(torch.as_tensor(raw_obs, dtype=torch.float32)).numpy().astype(
                np.float64)

        return act


register(DDPG, aliases={"ddpg-per": {"prioritized_replay": True}})
