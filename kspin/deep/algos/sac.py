"""SAC and SAC+H: soft actor-critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and
Applications": twin critics, target networks, a squashed-Gaussian actor, automatic entropy
tuning) on the off-policy base, with the H-term of eq. (17) on D2 windows (``lam > 0``).

The defaults are Stable-Baselines3's ``SAC`` (preset ``sb3``, the default): Adam 3e-4 for
actor, critics and entropy coefficient, gamma 0.99, tau 0.005, replay 1e6, batch 256, 100
uniform warm-up steps, one update per env step, 2 x 256 relu networks, log std clipped to
[-20, 2], the entropy coefficient learnt from 1.0 towards the target entropy ``-act_dim``.
Preset ``cleanrl`` takes CleanRL's ``sac_continuous_action.py`` values where they differ
(critic and entropy learning rate 1e-3, 5,000 warm-up steps, two actor updates every second
critic update, log std squashed by tanh into [-5, 2]); the order of one update is SB3's for
both presets.

One update of every seed (SB3's ``SAC.train`` step, eqs. (5), (7), (17)-(18) of Haarnoja et
al.), from ``B`` transitions of D1 (uniform, or prioritised with ``prioritized_replay``):

1. ``a~ ~ pi(.|s)`` reparameterised, ``log pi(a~|s)``; with automatic tuning, the entropy
   coefficient's step on ``-log alpha * (log pi(a~|s) + target_entropy)`` (its value before
   the step is the ``alpha`` of this update);
2. the critics' step on ``0.5 sum_i (Q_i(s, a) - y)^2``,
   ``y = r + gamma (1 - term) (min_i Q'_i(s', a') - alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``;
3. every ``policy_frequency`` updates, ``policy_frequency`` actor steps (the first with the
   ``a~`` and ``alpha`` of step 1, later ones with fresh samples, their own entropy steps and
   the ``alpha`` the previous step's entropy step left, as CleanRL's) on

       L_actor = mean_B (alpha log pi(a~|s) - min_i Q_i(s, a~)) - lam * h,
       h = hterm_objective(log pi(a_j | s_j) over B' D2 windows, their rewards)

   where ``log pi(a_j | s_j)`` is the squashed-Gaussian density of the stored action of each
   window step (the action SAC took: the H-term reads SAC's own stochastic policy, as for
   PPO+H, eq. (17)), not DDPG's Gaussian around a deterministic action;
4. every ``target_network_frequency`` updates, the target critics move by ``tau``.

Randomness per seed: one ``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws, in a
fixed order, the warm-up actions and the exploration noise, then per update the replay
sample, the actor's noise, the D2 windows (``lam > 0`` only: ``lam = 0`` draws exactly what
plain SAC draws) and the next actions' noise; the networks are initialised from
``derive_seed(seed, 3)`` (actor), ``(seed, 3, 1)`` and ``(seed, 3, 2)`` (the two critics; the
targets are copies).
"""

from __future__ import annotations

import copy
import math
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
    LOG_STD_SQUASHES,
    StackedSquashedGaussianActor,
    StackedTwinQ,
    soft_update,
)
from kspin.deep.off_policy import (
    OffPolicyAlgorithm,
    OffPolicyConfig,
    mean_per_update,
    module_state,
    seed_slice,
)

DENSITY = "unit"
"""Where SAC's log-densities are measured, as its checkpoints record it: the squashed value
in ``[-1, 1]`` (:class:`~kspin.deep.networks.StackedSquashedGaussianActor`). Checkpoints
without the key measured them in the env's bounds; on bounds ``[-1, 1]`` that is the same."""


@dataclass
class SACConfig(OffPolicyConfig):
    """All settings of one run of SAC or SAC+H (``lam > 0``); defaults: Stable-Baselines3's
    ``SAC`` (each field says where a value comes from). Presets: ``sb3`` (default) and
    ``cleanrl``."""

    algo: ClassVar[str] = "sac"
    BF16: ClassVar[bool] = True
    DEFAULT_PRESET: ClassVar[str] = "sb3"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "sb3": {},
        "cleanrl": {"q_learning_rate": 1e-3, "learning_starts": 5000, "policy_frequency": 2,
                    "log_std_min": -5.0, "log_std_squash": "tanh"},
    }

    lam: float = 0.0
    """H-term temperature lambda; 0 is plain SAC."""
    learning_rate: float = 3e-4
    """Adam step size of the actor (and, with ``q_learning_rate = None``, of the critics and
    the entropy coefficient: SB3's one learning rate)."""
    q_learning_rate: float | None = None
    """Adam step size of the critics and the entropy coefficient; ``None``: ``learning_rate``
    (SB3). CleanRL: 1e-3."""
    adam_eps: float = 1e-8
    """Adam epsilon (PyTorch's default, as SB3 and CleanRL)."""
    gamma: float = 0.99
    """Discount (SB3, CleanRL)."""
    tau: float = 0.005
    """Target critics' update rate (SB3, CleanRL)."""
    buffer_size: int = 1_000_000
    """Replay D1 slots per seed (SB3, CleanRL); at most ``total_steps`` are allocated."""
    batch_size: int = 256
    """Transitions per update (SB3, CleanRL)."""
    learning_starts: int = 100
    """Uniform random actions for the first steps; updates start once this many transitions
    are stored (SB3: 100; CleanRL: 5,000)."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layers of the actor and of each critic (SB3, CleanRL)."""
    activation: str = "relu"
    """Hidden activation (SB3, CleanRL: relu) or ``tanh``."""
    ent_coef: float | None = None
    """The entropy coefficient alpha: ``None`` learns it (automatic tuning, SB3's
    ``"auto"``, CleanRL's ``autotune``), a float > 0 fixes it."""
    ent_coef_init: float = 1.0
    """alpha at the start of automatic tuning (SB3 and CleanRL: 1.0)."""
    target_entropy: float | None = None
    """The entropy automatic tuning aims at; ``None``: ``-act_dim`` (SB3, CleanRL)."""
    log_std_min: float = -20.0
    """Lower bound of the actor's log std (SB3: -20; CleanRL: -5)."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log std (SB3, CleanRL: 2)."""
    log_std_squash: str = "clip"
    """How the log std is bounded: ``clip`` (SB3) or ``tanh`` (CleanRL)."""
    policy_frequency: int = 1
    """Every N critic updates, N actor (and entropy) updates (SB3: 1; CleanRL: 2)."""
    target_network_frequency: int = 1
    """Target critics move every N critic updates (SB3, CleanRL: 1)."""

    @property
    def resolved_q_learning_rate(self) -> float:
        return self.learning_rate if self.q_learning_rate is None else self.q_learning_rate

    def default_out(self) -> str:
        name = f"{self.env_id}-sac" + (f"-lam{self.lam:g}-k{self.k}" if self.lam > 0 else "")
        return str(Path("runs") / name)

    def _validate_fields(self) -> None:
        super()._validate_fields()
        need = self.need
        need(is_num(self.tau) and 0 < self.tau <= 1, "tau", "a float in (0, 1]")
        need(self.q_learning_rate is None
             or (is_num(self.q_learning_rate) and self.q_learning_rate > 0),
             "q_learning_rate", "None (= learning_rate) or a float > 0")
        need(self.ent_coef is None or (is_num(self.ent_coef) and self.ent_coef > 0),
             "ent_coef", "None (learnt) or a float > 0")
        need(is_num(self.ent_coef_init) and self.ent_coef_init > 0, "ent_coef_init",
             "a float > 0")
        need(self.target_entropy is None
             or (is_num(self.target_entropy) and math.isfinite(self.target_entropy)),
             "target_entropy", "None (= -act_dim) or a finite float")
        need(self.ent_coef is None or self.target_entropy is None, "target_entropy",
             f"None with a fixed ent_coef (= {self.ent_coef}): only automatic tuning reads it")
        need(is_num(self.log_std_min) and math.isfinite(self.log_std_min), "log_std_min",
             "a finite float")
        need(is_num(self.log_std_max) and math.isfinite(self.log_std_max)
             and self.log_std_max > self.log_std_min, "log_std_max",
             f"a finite float > log_std_min = {self.log_std_min}")
        need(self.log_std_squash in LOG_STD_SQUASHES, "log_std_squash",
             " or ".join(repr(x) for x in LOG_STD_SQUASHES))
        need(is_int(self.policy_frequency) and self.policy_frequency >= 1, "policy_frequency",
             "an int >= 1")
        need(is_int(self.target_network_frequency) and self.target_network_frequency >= 1,
             "target_network_frequency", "an int >= 1")


class SAC(OffPolicyAlgorithm):
    """SAC (+H) of ``S`` seeds: a stacked squashed-Gaussian actor, twin critics stacked as
    ``2 S`` networks and their targets, per-seed entropy coefficients, fused Adams, on the
    off-policy base (``kspin/deep/off_policy.py``)."""

    config_class = SACConfig
    policy_description = "deterministic (tanh of the actor's mean)"
    per_seed_metrics = (
        *OffPolicyAlgorithm.ROLLOUT_METRICS,
        "losses/qf_loss",
        "losses/qf_values",
        "losses/actor_loss",
        "losses/hterm",
        "losses/alpha",
        "losses/alpha_loss",
        "losses/entropy",
    )
    loss_metrics = ("losses/qf_loss", "losses/actor_loss", "losses/hterm", "losses/alpha_loss")
    update_stats = ("qf_loss", "qf_values", "actor_loss", "hterm", "alpha", "alpha_loss",
                    "entropy", "n_critic", "n_actor")

    def __init__(self, cfg: SACConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: SACConfig = cfg
        dev = self.device
        seeds = cfg.seeds
        n_s = len(seeds)
        d, a = self.envs.obs_dim, self.envs.act_dim
        low = torch.as_tensor(self.envs.low, dtype=torch.float32)
        high = torch.as_tensor(self.envs.high, dtype=torch.float32)
        self.actor = StackedSquashedGaussianActor(
            n_s, d, a, cfg.hidden_sizes, cfg.activation, low, high,
            (cfg.log_std_min, cfg.log_std_max), cfg.log_std_squash,
            [derive_seed(s, STREAM_INIT) for s in seeds]).to(dev)
        self.critic = StackedTwinQ(
            n_s, d, a, cfg.hidden_sizes, cfg.activation,
            [derive_seed(s, STREAM_INIT, q) for q in (1, 2) for s in seeds]).to(dev)
        self.critic_target = copy.deepcopy(self.critic)
        for p in self.critic_target.parameters():
            p.requires_grad_(False)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        q_lr = cfg.resolved_q_learning_rate
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.learning_rate,
                                          eps=cfg.adam_eps, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=q_lr, eps=cfg.adam_eps,
                                           fused=True)
        self.target_entropy = float(-a if cfg.target_entropy is None else cfg.target_entropy)
        init = math.log(cfg.ent_coef if cfg.ent_coef is not None else cfg.ent_coef_init)
        self.log_alpha = torch.full((n_s,), init, dtype=torch.float32, device=dev,
                                    requires_grad=cfg.ent_coef is None)
        self.alpha_opt = (torch.optim.Adam([self.log_alpha], lr=q_lr, eps=cfg.adam_eps)
                          if cfg.ent_coef is None else None)

    def seed_tensors(self) -> list[torch.Tensor]:
        """Every network parameter with the seed on axis 0 (the twin critics' ``2 S``
        networks as ``[S, 2, ...]``) and the entropy coefficients."""
        n_s = len(self.cfg.seeds)

        def by_seed(m: torch.nn.Module) -> list[torch.Tensor]:
            return [p.view(2, n_s, *p.shape[1:]).transpose(0, 1) for p in m.parameters()]

        return [*self.actor.parameters(), *by_seed(self.critic), *by_seed(self.critic_target),
                self.log_alpha]

    # ------------------------------------------------------------------------------ state
    def learner_state(self) -> dict[str, Any]:
        return {
            "actor": module_state(self.actor),
            "critic": module_state(self.critic),
            "critic_target": module_state(self.critic_target),
            "actor_opt": copy.deepcopy(self.actor_opt.state_dict()),
            "critic_opt": copy.deepcopy(self.critic_opt.state_dict()),
            "log_alpha": self.log_alpha.detach().cpu().clone(),
            "alpha_opt": (copy.deepcopy(self.alpha_opt.state_dict())
                          if self.alpha_opt is not None else None),
            "density": DENSITY,
        }

    def load_learner_state(self, st: dict[str, Any]) -> None:
        unit_bounds = bool(torch.all(self.actor.action_scale == 1.0)
                           and torch.all(self.actor.action_bias == 0.0))
        if st.get("density", "env") != DENSITY and not unit_bounds:
            raise ValueError(
                "checkpoint: got a SAC checkpoint whose log-densities include the bounds' "
                "log scale (written before they were measured in [-1, 1]) on "
                f"{self.cfg.env_id}, whose action bounds are not [-1, 1]: resumed, its entropy "
                "tuning would change mid-run; accepted: a checkpoint written since, or an env "
                "with bounds [-1, 1] (where both compute the same numbers)")
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.critic_target.load_state_dict(st["critic_target"])
        self.actor_opt.load_state_dict(st["actor_opt"])
        self.critic_opt.load_state_dict(st["critic_opt"])
        with torch.no_grad():
            self.log_alpha.copy_(st["log_alpha"])
        if self.alpha_opt is not None:
            self.alpha_opt.load_state_dict(st["alpha_opt"])

    # ------------------------------------------------------------------------------ acting
    def _noise(self, n: int) -> torch.Tensor:
        """``[S, n, act_dim]`` standard normals, each seed's from its own generator."""
        a = self.envs.act_dim
        return torch.as_tensor(np.stack([r.standard_normal((n, a)) for r in self.rngs]),
                               dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def policy_action(self) -> np.ndarray:
        """An action of every seed's stochastic policy, ``[S, act_dim]``."""
        obs = torch.as_tensor(self.raw_obs[:, None], dtype=torch.float32, device=self.device)
        mu, log_std = self.actor.mean_logstd(obs)
        action, _ = self.actor.sample(mu, log_std, self._noise(1))
        return action[:, 0].cpu().numpy().astype(np.float64)

    # ------------------------------------------------------------------------------ update
    def _actor_pass(self, obs: torch.Tensor, with_h: bool):
        """The actor on the batch (and, ``with_h``, on B' D2 windows in the same pass):
        ``(a~, log pi(a~|s), h or None)`` with ``h`` the H-term of eq. (17)."""
        cfg, n_b = self.cfg, obs.shape[1]
        noise = self._noise(n_b)
        if not with_h:
            mu, log_std = self.actor.mean_logstd(obs)
            return (*self.actor.sample(mu, log_std, noise), None)
        hb = self.d2.h_batch(self.rngs, 1, cfg.resolved_windows_per_minibatch,
                             cfg.resolved_h_gamma, cfg.h_reward_norm == "minmax",
                             lambda x: x.astype(np.float32), self.device)
        mu, log_std = self.actor.mean_logstd(torch.cat([obs, hb.obs[:, 0]], dim=1))
        act, logp = self.actor.sample(mu[:, :n_b], log_std[:, :n_b], noise)
        logp_h = self.actor.log_prob(mu[:, n_b:], log_std[:, n_b:], hb.actions[:, 0])
        return act, logp, masked_hterm(logp_h, hb.rewards[:, 0], hb.gamma, hb.mask)

    def _alpha_step(self, logp: torch.Tensor, stats: dict[str, torch.Tensor]) -> None:
        """The entropy coefficient's step (automatic tuning; SB3's loss on ``log alpha``)."""
        if self.alpha_opt is None:
            return
        alpha_loss = -(self.log_alpha[:, None] * (logp.detach() + self.target_entropy)).mean(1)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.sum().backward()
        self.alpha_opt.step()
        stats["alpha_loss"] += alpha_loss.detach()

    def update(self, stats: dict[str, torch.Tensor]) -> None:
        """One SAC update of every seed (module docstring, steps 1-4)."""
        cfg = self.cfg
        b, idx, w = self.sample_batch()
        actor_turn = self.n_updates % cfg.policy_frequency == 0
        alpha = self.log_alpha.detach().exp()  # [S], before this update's entropy step
        with_h = cfg.lam > 0
        if actor_turn:  # step 1
            act_pi, logp_pi, h = self._actor_pass(b["obs"], with_h)
            self._alpha_step(logp_pi, stats)
        with torch.no_grad():  # step 2
            mu, log_std = self.actor.mean_logstd(b["next_obs"])
            next_act, next_logp = self.actor.sample(mu, log_std, self._noise(cfg.batch_size))
            next_q = self.critic_target(b["next_obs"], next_act).min(0).values
            y = b["rew"] + cfg.gamma * (1.0 - b["term"]) * (next_q - alpha[:, None] * next_logp)
        q = self.critic(b["obs"], b["act"])  # [2, S, B]
        td = q - y
        per_sample = 0.5 * td.pow(2).sum(0)  # [S, B]
        if w is not None:
            per_sample = torch.as_tensor(w, dtype=torch.float32, device=self.device) * per_sample
        qf_loss = per_sample.mean(1)
        self.critic_opt.zero_grad(set_to_none=True)
        qf_loss.sum().backward()
        self.critic_opt.step()
        self.update_priorities(idx, td.detach().abs().mean(0))  # both critics' mean |TD|
        stats["qf_loss"] += qf_loss.detach()
        stats["qf_values"] += q.detach().mean((0, 2))
        stats["n_critic"] += 1
        if actor_turn:  # step 3
            for j in range(cfg.policy_frequency):
                if j > 0:  # alpha after the previous step's entropy step (CleanRL's order)
                    alpha = self.log_alpha.detach().exp()
                    act_pi, logp_pi, h = self._actor_pass(b["obs"], with_h)
                    self._alpha_step(logp_pi, stats)
                self._actor_step(b["obs"], act_pi, logp_pi, h, alpha, stats)
        self.n_updates += 1
        if self.n_updates % cfg.target_network_frequency == 0:  # step 4
            soft_update(self.critic_target, self.critic, cfg.tau)

    def _actor_step(self, obs: torch.Tensor, act_pi: torch.Tensor, logp_pi: torch.Tensor,
                    h: torch.Tensor | None, alpha: torch.Tensor,
                    stats: dict[str, torch.Tensor]) -> None:
        for p in self.critic_params:  # dQ/da flows through the critics; their weight
            p.requires_grad_(False)  # gradients are not needed
        try:
            min_q = self.critic(obs, act_pi).min(0).values
        finally:
            for p in self.critic_params:
                p.requires_grad_(True)
        actor_loss = (alpha[:, None] * logp_pi - min_q).mean(1)  # [S]
        loss = actor_loss if h is None else actor_loss - self.cfg.lam * h
        grads = torch.autograd.grad(loss.sum(), self.actor_params)
        for p, g in zip(self.actor_params, grads, strict=True):
            p.grad = g
        self.actor_opt.step()
        stats["actor_loss"] += actor_loss.detach()
        stats["entropy"] += -logp_pi.detach().mean(1)
        stats["alpha"] += alpha
        if h is not None:
            stats["hterm"] += h.detach()
        stats["n_actor"] += 1

    def update_metrics(self, stats: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        n_s = len(self.cfg.seeds)
        n_c = stats.pop("n_critic").cpu().numpy()
        n_a = stats.pop("n_actor").cpu().numpy()
        lam, tuned = self.cfg.lam, self.alpha_opt is not None
        ones = np.ones(n_s)
        self.metric_counts = {"losses/qf_loss": n_c, "losses/actor_loss": n_a,
                              "losses/hterm": n_a if lam > 0 else ones,
                              "losses/alpha_loss": n_a if tuned else ones}
        return {
            "losses/qf_loss": mean_per_update(stats["qf_loss"], n_c),
            "losses/qf_values": mean_per_update(stats["qf_values"], n_c),
            "losses/actor_loss": mean_per_update(stats["actor_loss"], n_a),
            "losses/hterm": mean_per_update(stats["hterm"], n_a) if lam > 0 else np.zeros(n_s),
            "losses/alpha": mean_per_update(stats["alpha"], n_a),
            "losses/alpha_loss": (mean_per_update(stats["alpha_loss"], n_a) if tuned
                                  else np.zeros(n_s)),
            "losses/entropy": mean_per_update(stats["entropy"], n_a),
        }

    # ------------------------------------------------------------------------------ policy
    @torch.no_grad()
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(raw_obs, dtype=torch.float32, device=self.device)
        return self.actor.deterministic(obs).cpu().numpy().astype(np.float64)

    def policy_state(self) -> dict[str, Any]:
        return {"actor": module_state(self.actor)}

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        assert isinstance(cfg, SACConfig)
        s = seed_index
        actor = StackedSquashedGaussianActor(
            1, obs_dim, act_dim, cfg.hidden_sizes, cfg.activation, torch.zeros(act_dim),
            torch.ones(act_dim), (cfg.log_std_min, cfg.log_std_max), cfg.log_std_squash, [0])
        actor.load_state_dict(seed_slice(state["actor"], s))
        actor.eval()

        @torch.no_grad()
        def act(raw_obs: np.ndarray) -> np.ndarray:
            return actor.deterministic(torch.as_tensor(raw_obs, dtype=torch.float32)).numpy(
            ).astype(np.float64)

        return act


register(SAC)
