"""DHN, the Hamiltonian policy network (Appendix I.1, Algorithm 3): the H-term of eq. (17) as
the *only* loss of a softmax policy network.

Algorithm 3 as implemented, per iteration (one "episode" of Alg. 3) and per seed:

1. **Simulation** (lines 4-9): each of the seed's ``num_envs`` envs takes ``T`` steps with
   actions sampled from the current stochastic policy ``pi_theta(.|s) = softmax(f_theta(s))``
   (one uniform per env and step from the seed's generator, inverse CDF). ``T`` is
   ``steps_per_episode`` (default: the env's time limit, 200 on FrozenLake 8x8, 100 on the
   Gridworld). Episodes end on termination or at the time limit and the env is reset at once,
   so the T steps of an env may span several episodes (lockstep seeds end episodes at
   different steps; the schedule is counted in steps).
2. **D** (line 9, "Implementation of replay buffer D"): each *finished* episode of length T'
   is cut into its T'-K+1 windows of length K, ranked by cumulative reward, and the top 80%
   are kept in the seed's :class:`kspin.deep.d2_buffer.D2Buffer` (the same buffer as PPO+H's
   D2: capacity ``d2_capacity``, oldest evicted first; episodes shorter than K give none).
3. **Learning** (lines 10-13): ``G = gradient_steps`` times, B windows drawn uniformly from D
   and one Adam step on

       loss = -hterm_objective(log pi_theta(a_j | s_j) of the windows, rewards, gamma)

   (:func:`dhn_loss`): ``grad loss = grad H_hat`` of eq. (17), so the step is Alg. 3 line
   12, ``theta <- theta - alpha grad H_hat``. Nothing else is in the loss (no entropy, no
   baseline, no clipping). A seed whose D is still empty gets a zero loss.

Where the paper is silent: ``gamma`` 0.99 (as DQN); ``G = 1`` update per iteration (the
smallest G of Alg. 3; one update of B x K = 1600 transitions per T = 200 FrozenLake steps is
8 per env step, close to DQN's 100 per 10 steps); B = 100 windows (App. I.2's batch size
100, read as windows of length K for DHN); network and optimiser as DQN's
(App. I.2: "the same"): 4 linear layers of 256, relu, Adam 1e-3, output gain 0.01 (a near
uniform initial policy, CleanRL's actor init).

Randomness per seed: one ``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws the
action uniforms, then the D samples; the network is initialised from ``derive_seed(seed, 3)``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from kspin.deep.algorithm import register
from kspin.deep.config import D2Config, RunConfig, is_int
from kspin.deep.d2_buffer import D2Buffer, EpisodeTracker
from kspin.deep.envs import STREAM_INIT, STREAM_POLICY, derive_seed
from kspin.deep.hterm import hterm_objective, masked_hterm
from kspin.deep.networks import StackedMLP
from kspin.deep.tabular import (
    TabularAlgorithm,
    TabularEvalConfig,
    stacked_net,
)
from kspin.validation import invalid


def window_logp(net: StackedMLP, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``log pi_theta(a_j | s_j)`` of windows: ``obs [S, W, K, d]`` (one-hot), ``actions
    [S, W, K]`` (indices) -> ``[S, W, K]``."""
    n_s, w, k, d = obs.shape
    logits = net(obs.reshape(n_s, w * k, d))
    logp = torch.log_softmax(logits, dim=-1)
    return logp.gather(-1, actions.reshape(n_s, w * k, 1).long()).view(n_s, w, k)


def dhn_loss(net: StackedMLP, obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
             gamma: float) -> torch.Tensor:
    """Alg. 3's loss per seed ``[S]``: exactly ``-hterm_objective(logp, rewards, gamma)``,
    whose gradient is eq. (17)'s ``grad H_hat`` (``rewards [S, W, K]``)."""
    return -hterm_objective(window_logp(net, obs, actions), rewards, gamma)


@dataclass
class DHNConfig(TabularEvalConfig, D2Config, RunConfig):
    """All settings of one DHN run (Alg. 3) on a tabular task. App. I.2 where it gives a
    value (Adam 1e-3, batch 100, the 4-layer network shared with DQN), the H-term's K = 16
    (Tables 6, 7), keep 80% (App. I.1): D2's fields (``k``, ``d2_capacity``, ``keep_fraction``,
:class:`~kspin.deep.config.D2Config`); the rest is said in each field's docstring."""

    algo: ClassVar[str] = "dhn"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}

    env_id: str = "FrozenLake8x8-v1"
    """Gymnasium id of an env with Discrete observation and action spaces whose tabular
    model kspin reads (toy-text envs, ``kspin/Gridworld-v0``)."""
    total_steps: int = 500_000
    """Environment steps per seed (as DQN's, CleanRL ``total_timesteps``)."""

    batch_windows: int = 100
    """B, windows per minibatch (App. I.2: batch size 100)."""
    gradient_steps: int = 1
    """G, updates per iteration (Alg. 3 line 10, G >= 1; paper silent: the smallest)."""
    steps_per_episode: int | None = None
    """T, steps of every env per iteration (Alg. 3 line 5); ``None``: the time limit."""
    gamma: float = 0.99
    """Discount inside the H-term (paper silent; 0.99 as DQN)."""
    learning_rate: float = 1e-3
    """Adam step size (App. I.2)."""
    adam_eps: float = 1e-8
    """Adam epsilon (PyTorch's default)."""
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Hidden layers: 4 linear layers, as DQN's (App. I.2: the same network for both)."""
    activation: str = "relu"
    """Hidden activation, ``relu`` (as DQN) or ``tanh``."""

    @property
    def resolved_steps_per_episode(self) -> int:
        """T (the time limit when ``steps_per_episode`` is None)."""
        if self.steps_per_episode is not None:
            return self.steps_per_episode
        return self.resolved_max_episode_steps()

    @property
    def iteration_steps(self) -> int:
        """``T * num_envs`` env steps per seed."""
        return self.resolved_steps_per_episode * self.num_envs

    def default_out(self) -> str:
        return f"runs/{self.env_id.replace('/', '-')}-dhn-k{self.k}"

    def _validate_fields(self) -> None:
        need = self.need
        need(self.steps_per_episode is None
             or (is_int(self.steps_per_episode) and self.steps_per_episode >= 1),
             "steps_per_episode", "None or an int >= 1")
        need(is_int(self.total_steps) and self.total_steps >= 1, "total_steps", "an int >= 1")
        self._validate_learner()
        need(is_int(self.batch_windows) and self.batch_windows >= 1, "batch_windows",
             "an int >= 1")
        need(is_int(self.gradient_steps) and self.gradient_steps >= 1, "gradient_steps",
             "an int >= 1")
        self._validate_tabular_fields()

    def _validate_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        self._validate_tabular_env(obs_space, act_space)
        it = self.iteration_steps
        if self.total_steps < it:
            raise invalid("total_steps", self.total_steps,
                          f"an int >= steps_per_episode * num_envs = {it}")

    def _resolved_fields(self) -> dict[str, Any]:
        return {**super()._resolved_fields(),
                "steps_per_episode": self.resolved_steps_per_episode}


class DHN(TabularAlgorithm):
    """DHN of ``S`` seeds: stacked softmax policy network, one fused Adam, per-seed D and
    generators."""

    config_class = DHNConfig
    policy_description = "deterministic (argmax of the softmax policy)"
    policy_kind = "softmax of the policy network (the stochastic policy it trains)"
    scalar_metrics = ("charts/transitions_learned",)
    per_seed_metrics = (
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/episodes",
        "charts/d2_size",
        "charts/hvalue",
        "losses/dhn_loss",
        "eval/exact",
        "eval/mc",
    )
    loss_metrics = ("losses/dhn_loss",)

    def __init__(self, cfg: DHNConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: DHNConfig = cfg
        dev = self.device
        seeds = cfg.seeds
        n_s, n_e = len(seeds), cfg.num_envs
        self.net = stacked_net(n_s, self.envs.obs_dim, cfg.hidden_sizes, self.n_actions,
                               cfg.activation, 0.01,
                               [derive_seed(s, STREAM_INIT) for s in seeds]).to(dev)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=cfg.learning_rate,
                                          eps=cfg.adam_eps, fused=True)
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in seeds]
        # D and the running episodes hold state *indices* (one-hot when used) and actions
        self.d2 = D2Buffer(n_s, cfg.d2_capacity, cfg.k, 1, 1, cfg.keep_fraction)
        self.episodes = EpisodeTracker(n_s, n_e, self.t_max, 1, 1)
        self.eye = torch.eye(self.envs.obs_dim, device=dev)
        self.transitions_learned = 0
        self.state = self.envs.reset_all().argmax(-1)  # [S, E]

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {
            "net": {k: v.detach().cpu().clone() for k, v in self.net.state_dict().items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "d2": self.d2.state_dict(),
            "episodes": self.episodes.state_dict(),
            "transitions_learned": self.transitions_learned,
            "state": self.state.copy(),
            "eval": self.eval_state(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.net.load_state_dict(st["net"])
        self.optimizer.load_state_dict(st["optimizer"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        self.d2.load_state_dict(st["d2"])
        self.episodes.load_state_dict(st["episodes"])
        self.transitions_learned = int(st["transitions_learned"])
        self.state = np.asarray(st["state"]).copy()
        self.load_eval_state(st["eval"])

    # ------------------------------------------------------------------------------ steps
    @torch.no_grad()
    def _sample(self) -> np.ndarray:
        """Actions ``[S, E]`` sampled from the softmax policy (Alg. 3 line 6)."""
        x = self.eye[torch.as_tensor(self.state, device=self.device)]
        probs = torch.softmax(self.net(x), dim=-1).double().cpu().numpy()  # [S, E, A]
        u = np.stack([r.random(self.cfg.num_envs) for r in self.rngs])  # [S, E]
        cdf = np.cumsum(probs, axis=-1)
        return np.minimum((u[..., None] >= cdf).sum(-1), self.n_actions - 1)

    def windows(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """B windows per seed from D (Alg. 3 line 11): one-hot obs ``[S, B, K, d]``,
        actions ``[S, B, K]``, rewards ``[S, B, K]``, mask ``[S]`` (0 where D is empty)."""
        cfg, dev = self.cfg, self.device
        idx = self.d2.sample_indices(self.rngs, cfg.batch_windows)
        obs, act, rew = self.d2.gather(idx)
        obs_t = self.eye[torch.as_tensor(obs[..., 0], device=dev).long()]
        return (obs_t, torch.as_tensor(act[..., 0], device=dev),
                torch.as_tensor(rew, dtype=torch.float32, device=dev),
                torch.as_tensor((self.d2.size > 0).astype(np.float32), device=dev))

    def gradient_step(self) -> np.ndarray:
        """One update (Alg. 3 lines 11-12): B windows per seed from D, one Adam step on
        :func:`dhn_loss` masked to zero for seeds with an empty D (:func:`masked_hterm`). Returns
        the loss per seed ``[S]``."""
        cfg = self.cfg
        obs, act, rew, mask = self.windows()
        loss = -masked_hterm(window_logp(self.net, obs, act), rew, cfg.gamma, mask)  # [S]
        self.optimizer.zero_grad(set_to_none=True)
        loss.sum().backward()
        self.optimizer.step()
        self.transitions_learned += cfg.batch_windows * cfg.k
        return loss.detach().cpu().numpy().astype(np.float64)

    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        cfg = self.cfg
        n_s = len(cfg.seeds)
        torch.set_num_threads(1)
        ep_ret: list[list[float]] = [[] for _ in range(n_s)]
        ep_len: list[list[int]] = [[] for _ in range(n_s)]
        for _ in range(cfg.resolved_steps_per_episode):  # Alg. 3 lines 4-9
            a = self._sample()
            pos = self.envs.ep_len.copy()
            next_oh, r, _term, _trunc, final = self.envs.step(a[..., None].astype(np.float64))
            self.episodes.record(pos, self.state[..., None], a[..., None], r)
            self.episodes.finish(sorted(final), pos, self.d2, ep_ret, ep_len)
            self.state = next_oh.argmax(-1)
        torch.set_num_threads(self.update_threads)
        losses = np.zeros(n_s)
        for _ in range(cfg.gradient_steps):  # Alg. 3 lines 10-13
            losses += self.gradient_step()
        empty = self.d2.size == 0
        self.metric_counts = {"losses/dhn_loss": (~empty).astype(np.int64)}
        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_ret], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_len], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_ret], dtype=np.float64),
            "charts/d2_size": self.d2.size.astype(np.float64),
            "charts/hvalue": self.d2.h_values(cfg.gamma),
            "losses/dhn_loss": np.where(empty, np.nan, losses / cfg.gradient_steps),
            **self.eval_metrics(iteration, self.transitions_learned),
        }
        return {"charts/transitions_learned": float(self.transitions_learned)}, per_seed

    # ------------------------------------------------------------------------------ policy
    network_key = "net"

    @staticmethod
    def table_of(outputs: np.ndarray) -> np.ndarray:
        return softmax_rows(outputs)


def softmax_rows(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax in float64 (rows sum to 1 to round-off)."""
    z = logits - logits.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


register(DHN)
