"""DQN, the baseline of Appendix I (FrozenLake 8x8, the 10x10 Gridworld; Fig. 9).

App. I.2 gives: a 4-layer fully connected network, Adam with learning rate 1e-3, batch size
100. "4-layer" is read as four fully connected (linear) layers, i.e. three hidden layers;
their width is not given: 256, as the 3 x 256 networks of Tables 6 and 7. Everything else
is CleanRL's ``dqn.py`` (each field's docstring says so): replay of 10,000 transitions,
gamma 0.99, epsilon-greedy with epsilon decayed linearly from 1.0 to 0.05 over the first
half of the run (CleanRL's ``linear_schedule`` with ``exploration_fraction = 0.5``), 10,000
warm-up steps, an update every 10 steps, the target network copied every 500 steps
(``tau = 1``), the squared TD error ``(r + gamma (1 - term) max_a' Q'(s', a') - Q(s, a))^2``
(a time-limit truncation bootstraps).

Observations are one-hot (``kspin/deep/envs.py``); the replay stores state and action
indices. Per environment step of every seed (lockstep, one env per seed): epsilon-greedy
action; the transition to the seed's replay (``kspin/deep/replay.py``, on disk in the run
directory); every ``train_freq`` steps after ``learning_starts``, one update on
``batch_size`` transitions; every ``target_network_frequency`` steps the target moves
(``tau = 1``: a copy).

Randomness per seed: one ``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws, every
step, one uniform (explore or not) and one random action (used when exploring), then the
replay indices; the network is initialised from ``derive_seed(seed, 3)``.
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
from kspin.deep.config import is_int, is_num
from kspin.deep.envs import STREAM_INIT, STREAM_POLICY, derive_seed
from kspin.deep.networks import soft_update
from kspin.deep.off_policy import ReplayConfig
from kspin.deep.replay import ReplayBuffer
from kspin.deep.tabular import (
    TabularAlgorithm,
    TabularEvalConfig,
    greedy_table,
    stacked_net,
)

REPLAY_DIR = "replay"
"""Subdirectory of the run directory holding the replay arrays."""


def linear_schedule(start_e: float, end_e: float, duration: float, t: int) -> float:
    """CleanRL's ``linear_schedule``: ``max(start_e + (end_e - start_e) t / duration, end_e)``."""
    if duration <= 0:
        return end_e
    slope = (end_e - start_e) / duration
    return max(slope * t + start_e, end_e)


@dataclass
class DQNConfig(TabularEvalConfig, ReplayConfig):
    """All settings of one DQN run on a tabular task (App. I.2 where it gives a value,
    CleanRL's ``dqn.py`` otherwise). Presets: ``paper`` (default) and ``cleanrl``
    (CleanRL's learning rate 2.5e-4, batch 128 and 120-84 network)."""

    algo: ClassVar[str] = "dqn"
    MIN_LEARNING_STARTS: ClassVar[int] = 0
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "cleanrl": {"learning_rate": 2.5e-4, "batch_size": 128, "hidden_sizes": (120, 84)},
    }

    env_id: str = "FrozenLake8x8-v1"
    """Gymnasium id of an env with Discrete observation and action spaces whose tabular
    model kspin reads (toy-text envs, ``kspin/Gridworld-v0``)."""
    total_steps: int = 500_000
    """Environment steps per seed (CleanRL ``total_timesteps``)."""

    learning_rate: float = 1e-3
    """Adam step size (App. I.2: 1e-3; CleanRL 2.5e-4)."""
    adam_eps: float = 1e-8
    """Adam epsilon (PyTorch's default, as CleanRL)."""
    gamma: float = 0.99
    """Discount of the TD target (CleanRL)."""
    buffer_size: int = 10_000
    """Replay slots per seed (CleanRL); at most ``total_steps`` are allocated."""
    batch_size: int = 100
    """Transitions per update (App. I.2: 100; CleanRL 128)."""
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Hidden layers: App. I.2's "4-layer fully connected network" read as 4 linear layers
    (3 hidden); width not given, 256 as Tables 6 and 7 (CleanRL: 120, 84)."""
    activation: str = "relu"
    """Hidden activation (CleanRL: relu) or ``tanh``."""
    start_e: float = 1.0
    """Epsilon at step 0 (CleanRL)."""
    end_e: float = 0.05
    """Final epsilon (CleanRL)."""
    exploration_fraction: float = 0.5
    """Share of ``total_steps`` over which epsilon decays linearly to ``end_e`` (CleanRL)."""
    learning_starts: int = 10_000
    """Steps before the first update (CleanRL); epsilon-greedy from the start."""
    train_freq: int = 10
    """An update every N env steps (CleanRL)."""
    target_network_frequency: int = 500
    """Target network update every N env steps (CleanRL)."""
    tau: float = 1.0
    """Target update rate: ``target <- (1 - tau) target + tau Q`` (CleanRL: 1, a copy)."""
    steps_per_iteration: int = 1000
    """Env steps per seed per iteration (one metrics row; checkpoints count iterations)."""

    def default_out(self) -> str:
        return f"runs/{self.env_id.replace('/', '-')}-dqn"

    def _validate_fields(self) -> None:
        need = self.need
        self._validate_replay()
        for name in ("start_e", "end_e"):
            need(is_num(getattr(self, name)) and 0 <= getattr(self, name) <= 1, name,
                 "a float in [0, 1]")
        need(is_num(self.exploration_fraction) and 0 <= self.exploration_fraction <= 1,
             "exploration_fraction", "a float in [0, 1]")
        need(is_int(self.target_network_frequency) and self.target_network_frequency >= 1,
             "target_network_frequency", "an int >= 1")
        need(is_num(self.tau) and 0 < self.tau <= 1, "tau", "a float in (0, 1]")
        self._validate_tabular_fields()

    def _validate_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        self._validate_tabular_env(obs_space, act_space)


class DQN(TabularAlgorithm):
    """DQN of ``S`` seeds: stacked Q network and target, one fused Adam, per-seed replay and
    generators."""

    config_class = DQNConfig
    policy_description = "deterministic (greedy in Q)"
    policy_kind = "greedy in Q (ties split evenly)"
    scalar_metrics = ("charts/epsilon", "charts/transitions_learned", "charts/replay_size")
    per_seed_metrics = (
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/episodes",
        "losses/td_loss",
        "losses/q_values",
        "eval/exact",
        "eval/mc",
    )
    loss_metrics = ("losses/td_loss",)

    def __init__(self, cfg: DQNConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: DQNConfig = cfg
        dev = self.device
        seeds = cfg.seeds
        n_s = len(seeds)
        self.q = stacked_net(n_s, self.envs.obs_dim, cfg.hidden_sizes, self.n_actions,
                             cfg.activation, 1.0,
                             [derive_seed(s, STREAM_INIT) for s in seeds]).to(dev)
        self.q_target = copy.deepcopy(self.q)
        for p in self.q_target.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.q.parameters(), lr=cfg.learning_rate,
                                          eps=cfg.adam_eps, fused=True)
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in seeds]
        run_dir.mkdir(parents=True, exist_ok=True)
        self.replay = ReplayBuffer(n_s, cfg.replay_capacity, 1, 1, run_dir / REPLAY_DIR)
        self.eye = torch.eye(self.envs.obs_dim, device=dev)
        self.t = 0
        self.transitions_learned = 0
        self.run_ret = np.zeros(n_s)  # return of each seed's running episode
        self.state = self.envs.reset_all()[:, 0].argmax(-1)  # [S] state indices

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        def params(m: torch.nn.Module) -> dict[str, torch.Tensor]:
            return {k: v.detach().cpu().clone() for k, v in m.state_dict().items()}

        cfg = self.cfg
        return {
            "q": params(self.q),
            "q_target": params(self.q_target),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "replay": self.replay.state_dict(cfg.checkpoint_every * cfg.steps_per_iteration),
            "t": self.t,
            "transitions_learned": self.transitions_learned,
            "state": self.state.copy(),
            "run_ret": self.run_ret.copy(),
            "eval": self.eval_state(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.q.load_state_dict(st["q"])
        self.q_target.load_state_dict(st["q_target"])
        self.optimizer.load_state_dict(st["optimizer"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        self.replay.load_state_dict(st["replay"])
        self.t = int(st["t"])
        self.transitions_learned = int(st["transitions_learned"])
        self.state = np.asarray(st["state"]).copy()
        self.run_ret = np.asarray(st["run_ret"], dtype=np.float64).copy()
        self.load_eval_state(st["eval"])

    def before_checkpoint(self, final: bool) -> None:
        self.replay.flush()

    # ------------------------------------------------------------------------------ steps
    def _onehot(self, idx: np.ndarray | torch.Tensor) -> torch.Tensor:
        return self.eye[torch.as_tensor(idx, device=self.device).long()]

    @torch.no_grad()
    def _act(self, eps: float) -> np.ndarray:
        """Epsilon-greedy action index of every seed ``[S]``."""
        u = np.array([r.random() for r in self.rngs])
        rand = np.array([r.integers(self.n_actions) for r in self.rngs])
        q = self.q(self._onehot(self.state)[:, None])[:, 0]  # [S, A]
        greedy = q.argmax(-1).cpu().numpy()
        return np.where(u < eps, rand, greedy)

    def _update(self, stats: dict[str, np.ndarray]) -> None:
        cfg = self.cfg
        idx = self.replay.sample_indices(self.rngs, cfg.batch_size)
        b = self.replay.gather(idx)
        obs = self._onehot(b["obs"][..., 0])
        nxt = self._onehot(b["next_obs"][..., 0])
        act = torch.as_tensor(b["act"][..., 0], device=self.device).long()
        rew = torch.as_tensor(b["rew"], device=self.device)
        term = torch.as_tensor(b["term"], device=self.device)
        with torch.no_grad():
            target = rew + cfg.gamma * (1.0 - term) * self.q_target(nxt).max(-1).values
        q_sa = self.q(obs).gather(-1, act[..., None])[..., 0]  # [S, B]
        loss = (q_sa - target).pow(2).mean(1)  # [S]
        self.optimizer.zero_grad(set_to_none=True)
        loss.sum().backward()
        self.optimizer.step()
        self.transitions_learned += cfg.batch_size
        stats["td_loss"] += loss.detach().cpu().numpy()
        stats["q_values"] += q_sa.detach().mean(1).cpu().numpy()
        stats["n"] += 1

    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        cfg = self.cfg
        torch.set_num_threads(self.update_threads)
        n_s = len(cfg.seeds)
        stats = {k: np.zeros(n_s) for k in ("td_loss", "q_values", "n")}
        ep_ret: list[list[float]] = [[] for _ in range(n_s)]
        ep_len: list[list[int]] = [[] for _ in range(n_s)]
        run_ret = self.run_ret
        eps = cfg.start_e
        for _ in range(cfg.steps_per_iteration):
            eps = linear_schedule(cfg.start_e, cfg.end_e,
                                  cfg.exploration_fraction * cfg.total_steps, self.t)
            a = self._act(eps)
            pos = self.envs.ep_len.copy()
            next_oh, r, term, _trunc, final = self.envs.step(a[:, None, None].astype(np.float64))
            nxt = next_oh[:, 0].argmax(-1)
            real_next = nxt.copy()
            for (s, _e), o in final.items():
                real_next[s] = int(np.argmax(o))
            self.replay.add(self.state[:, None], a[:, None], r[:, 0], real_next[:, None],
                            term[:, 0])
            run_ret = run_ret + r[:, 0]
            for (s, _e) in sorted(final):
                ep_ret[s].append(float(run_ret[s]))
                ep_len[s].append(int(pos[s, 0]) + 1)
                run_ret[s] = 0.0
            self.state = nxt
            self.t += 1
            if self.t > cfg.learning_starts and self.t % cfg.train_freq == 0:
                self._update(stats)
            if self.t > cfg.learning_starts and self.t % cfg.target_network_frequency == 0:
                soft_update(self.q_target, self.q, cfg.tau)
        self.run_ret = run_ret
        n = stats["n"]
        self.metric_counts = {"losses/td_loss": n}
        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_ret], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_len], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_ret], dtype=np.float64),
            "losses/td_loss": np.where(n > 0, stats["td_loss"] / np.maximum(n, 1), np.nan),
            "losses/q_values": np.where(n > 0, stats["q_values"] / np.maximum(n, 1), np.nan),
            **self.eval_metrics(iteration, self.transitions_learned),
        }
        return {"charts/epsilon": eps,
                "charts/transitions_learned": float(self.transitions_learned),
                "charts/replay_size": float(self.replay.size)}, per_seed

    # ------------------------------------------------------------------------------ policy
    network_key = "q"

    @staticmethod
    def table_of(outputs: np.ndarray) -> np.ndarray:
        return greedy_table(outputs)


register(DQN)
