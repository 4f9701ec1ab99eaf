"""What every off-policy algorithm of kspin.deep shares (SB3's ``off_policy_algorithm.py`` is
the model): a replay D1 per seed (uniform or prioritised), the D2 buffer and the running
episodes that feed it, one generator per seed, and the step loop with its update cadence.

Per environment step of every seed (lockstep), :meth:`OffPolicyAlgorithm.iterate`:

1. an action: uniform in the action bounds during the first ``learning_starts`` steps,
   else :meth:`OffPolicyAlgorithm.policy_action` (the algorithm's exploration), executed
   clipped to the bounds;
2. the transition goes to the seed's replay D1 (``kspin/deep/replay.py``; with
   ``prioritized_replay`` its priority to the sum tree), the step to the running episode; a
   finished episode's best windows go to D2 (Sec. 4.1), unless it began during the warm-up
   (its uniform actions are not samples of the policy);
3. every ``train_freq`` steps once ``learning_starts`` transitions are stored,
   ``gradient_steps`` calls of :meth:`OffPolicyAlgorithm.update`.

An algorithm on this base is its networks and optimisers (built in ``__init__`` after the
base's), its config fields, :meth:`~OffPolicyAlgorithm.policy_action`,
:meth:`~OffPolicyAlgorithm.update`, the statistics it accumulates (``update_stats``) and
how they become metrics (:meth:`~OffPolicyAlgorithm.update_metrics`), and its own part of
the checkpoint (:meth:`~OffPolicyAlgorithm.learner_state`). Randomness per seed: one
``numpy.random.Generator`` (``derive_seed(seed, 2)``) draws, in a fixed order, the warm-up
actions, the algorithm's exploration, the replay samples and the D2 windows.
"""

from __future__ import annotations

import os
import shutil
from abc import abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from kspin.deep.algorithm import Algorithm
from kspin.deep.config import HTermConfig, RunConfig, is_int, is_num
from kspin.deep.d2_buffer import D2Buffer, EpisodeTracker
from kspin.deep.envs import STREAM_POLICY, derive_seed
from kspin.deep.networks import update_precision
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
class ReplayConfig(RunConfig):
    """Replay D1 and the step cadence that every off-policy learner shares (DQN on tabular
    tasks; the continuous-control algorithms through :class:`OffPolicyConfig`). A config
    may redeclare a field to change its default."""

    buffer_size: int = 1_000_000
    """Replay D1 slots per seed; at most ``total_steps`` are allocated."""
    batch_size: int = 256
    """Transitions per update."""
    learning_starts: int = 25_000
    """Uniform random actions for the first steps; updates start once this many transitions
    are stored (CleanRL: 25,000)."""
    train_freq: int = 1
    """Updates happen every ``train_freq`` env steps."""
    steps_per_iteration: int = 1000
    """Env steps per seed per iteration (one metrics row; checkpoints count iterations)."""

    MIN_LEARNING_STARTS: ClassVar[int] = 1
    """The smallest ``learning_starts`` the algorithm accepts."""

    @property
    def iteration_steps(self) -> int:
        return self.steps_per_iteration

    @property
    def replay_capacity(self) -> int:
        """Slots allocated per seed: ``min(buffer_size, total_steps)``."""
        return min(self.buffer_size, self.run_steps)

    def _validate_replay(self) -> None:
        """The fields above (and ``num_envs``, ``total_steps``), then the learner's
        (``_validate_learner``)."""
        need = self.need
        need(self.num_envs == 1, "num_envs",
             f"1 ({self.algo} steps one env per seed; batch seeds for parallel envs)")
        need(is_int(self.steps_per_iteration) and self.steps_per_iteration >= 1,
             "steps_per_iteration", "an int >= 1")
        need(is_int(self.total_steps) and self.total_steps >= self.steps_per_iteration,
             "total_steps", f"an int >= steps_per_iteration = {self.steps_per_iteration}")
        self._validate_learner()
        need(is_int(self.buffer_size) and self.buffer_size >= 1, "buffer_size", "an int >= 1")
        need(is_int(self.batch_size) and self.batch_size >= 1, "batch_size", "an int >= 1")
        low = self.MIN_LEARNING_STARTS
        last = self.run_steps - 1 if is_int(self.total_steps) else self.total_steps
        need(is_int(self.learning_starts) and low <= self.learning_starts <= last,
             "learning_starts", f"an int in [{low}, {last}]: below the {last + 1} env steps "
             "per seed the run takes (whole iterations), so that it updates at least once")
        need(is_int(self.train_freq) and self.train_freq >= 1, "train_freq", "an int >= 1")


@dataclass
class OffPolicyConfig(HTermConfig, ReplayConfig):
    """The replay, cadence and prioritised-replay fields of an off-policy algorithm with the
    H-term (an algorithm's config derives from this and may redeclare a field to change its
    default)."""

    gradient_steps: int = 1
    """Updates each time."""
    prioritized_replay: bool = False
    """Sample the transitions proportionally to priority (Schaul et al. 2016, proportional)."""
    per_alpha: float = 0.6
    """Priority exponent alpha (Schaul et al.: 0.6 for proportional)."""
    per_beta0: float = 0.4
    """Importance-sampling exponent beta at step 0, annealed linearly to 1 at the end."""
    per_eps: float = 1e-6
    """Priority ``|TD error| + per_eps`` (keeps every transition sampleable)."""

    @property
    def h_minibatch_samples(self) -> int:
        return self.batch_size

    def _validate_fields(self) -> None:
        need = self.need
        self._validate_replay()
        need(is_int(self.gradient_steps) and self.gradient_steps >= 1, "gradient_steps",
             "an int >= 1")
        need(is_num(self.per_alpha) and 0 <= self.per_alpha <= 1, "per_alpha",
             "a float in [0, 1]")
        need(is_num(self.per_beta0) and 0 <= self.per_beta0 <= 1, "per_beta0",
             "a float in [0, 1]")
        need(is_num(self.per_eps) and self.per_eps > 0, "per_eps", "a float > 0")

    def _validate_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        super()._validate_env(obs_space, act_space)
        if len(act_space.shape) != 1:
            raise ValueError(f"env_id: {self.env_id!r} has action space {act_space}, accepted: "
                             f"an env with a 1-D Box of actions ({self.algo}'s actor outputs a "
                             "vector)")
        if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))
                and np.all(act_space.high > act_space.low)):
            raise ValueError(f"env_id: {self.env_id!r} has action space {act_space}, accepted: "
                             f"an env with finite action bounds, high > low in every dimension "
                             f"({self.algo}'s actor is tanh-scaled)")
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


class OffPolicyAlgorithm(Algorithm):
    """The shared part of an off-policy algorithm of ``S`` seeds (module docstring).

    Sets torch's intra-op thread count to ``cfg.torch_threads`` (resolved) for the whole
    iteration (the action forwards are too small to be split either way), and flushes
    denormal floats to zero during an iteration (``torch.set_flush_denormal``; restored to
    off after it): as ReLU networks train, denormal values appear in the matmuls and slow
    them (docs/deep.md, Performance notes); values below 1.2e-38 read as 0 change nothing
    that matters to training.
    """

    scalar_metrics: ClassVar[tuple[str, ...]] = ("charts/replay_size", "charts/per_beta")
    ROLLOUT_METRICS: ClassVar[tuple[str, ...]] = (
        "charts/episodic_return", "charts/episodic_length", "charts/episodes",
        "charts/hvalue", "charts/d2_size")
    """The per-seed metrics of the step loop; an algorithm's ``per_seed_metrics`` are these
    and its losses."""
    update_stats: ClassVar[tuple[str, ...]] = ()
    """Per-seed accumulators ``[S]`` that :meth:`update` adds to, zeroed each iteration."""

    def __init__(self, cfg: OffPolicyConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.cfg: OffPolicyConfig = cfg
        n_s = len(cfg.seeds)
        d, a = self.envs.obs_dim, self.envs.act_dim
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in cfg.seeds]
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
        self.t = 0  # env steps per seed so far
        self.n_updates = 0  # updates so far
        self.raw_obs = self.envs.reset_all()[:, 0]  # [S, d]

    # ------------------------------------------------------------------ the algorithm's part
    @abstractmethod
    def policy_action(self) -> np.ndarray:
        """The exploration action of every seed after the warm-up, ``[S, act_dim]`` (before
        clipping), for the observations ``self.raw_obs``; random draws from ``self.rngs``."""

    @abstractmethod
    def update(self, stats: dict[str, torch.Tensor]) -> None:
        """One update of every seed (sample with :meth:`sample_batch`); adds to ``stats``."""

    @abstractmethod
    def update_metrics(self, stats: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        """The iteration's per-seed loss metrics from ``stats`` (and ``self.metric_counts``
        where a metric averages a number of updates that may be 0)."""

    @abstractmethod
    def learner_state(self) -> dict[str, Any]:
        """The algorithm's own part of the checkpoint (networks, optimisers)."""

    @abstractmethod
    def load_learner_state(self, st: dict[str, Any]) -> None: ...

    def update_modules(self) -> tuple[torch.nn.Module, ...]:
        """The networks the updates run (``--precision bf16`` applies to them)."""
        return tuple(m for m in vars(self).values() if isinstance(m, torch.nn.Module))

    # ------------------------------------------------------------------ shared machinery
    def sample_batch(self) -> tuple[dict[str, torch.Tensor], np.ndarray, np.ndarray | None]:
        """``batch_size`` transitions of every seed from D1: ``(batch, idx [S, B], w)``; the
        batch's tensors ``[S, B, ...]`` on the device; ``w [S, B]`` the importance weights of
        prioritised replay (``None`` for uniform sampling)."""
        cfg = self.cfg
        if self.per is not None:
            beta = beta_schedule(self.t, cfg.run_steps, cfg.per_beta0)
            idx, w = self.per.sample(self.rngs, cfg.batch_size, self.replay.size, beta)
        else:
            idx, w = self.replay.sample_indices(self.rngs, cfg.batch_size), None
        batch = {k: torch.as_tensor(v, device=self.device)
                 for k, v in self.replay.gather(idx).items()}
        return batch, idx, w

    def update_priorities(self, idx: np.ndarray, td_abs: torch.Tensor) -> None:
        """Prioritised replay: the sampled slots get priority ``|TD error| + eps``. A
        non-finite TD error is a seed diverging (its loss stops it after this iteration,
        ``kspin/deep/divergence.py``): its priorities fall to the minimum so that its
        sampling stays defined until then; the other seeds' are untouched."""
        if self.per is None:
            return
        td_np = td_abs.cpu().numpy().astype(np.float64)
        self.per.update(idx, np.where(np.isfinite(td_np), td_np, 0.0))

    def state_dict(self) -> dict[str, Any]:
        cfg = self.cfg
        upcoming = cfg.checkpoint_every * cfg.steps_per_iteration
        return {
            **self.learner_state(),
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
        self.load_learner_state(st)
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

    def _explore(self) -> np.ndarray:
        """Step 1 of the module docstring for every seed: ``[S, act_dim]`` (before clipping)."""
        lo, hi = self.envs.low, self.envs.high
        if self.t < self.cfg.learning_starts:
            return np.stack([r.uniform(lo, hi) for r in self.rngs])
        return self.policy_action()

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
        stats = {k: zero.clone() for k in self.update_stats}
        ep_returns: list[list[float]] = [[] for _ in range(n_s)]
        ep_lengths: list[list[int]] = [[] for _ in range(n_s)]
        lo, hi = self.envs.low, self.envs.high
        modules = self.update_modules()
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
            # D2 holds episodes of the policy only: one that began in the warm-up (uniform
            # random actions, first step t - pos < learning_starts) is not stored
            self.episodes.finish(sorted(final), pos, self.d2, ep_returns, ep_lengths,
                                 to_d2=self.t - pos >= cfg.learning_starts)
            self.raw_obs = next_raw[:, 0]
            self.t += 1
            if self.t >= cfg.learning_starts and self.t % cfg.train_freq == 0:
                with update_precision(cfg.precision, *modules):
                    for _ in range(cfg.gradient_steps):
                        self.update(stats)
        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_returns], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_lengths], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_returns], dtype=np.float64),
            "charts/hvalue": self.d2.h_values(cfg.resolved_h_gamma,
                                              minmax=cfg.h_reward_norm == "minmax"),
            "charts/d2_size": self.d2.size.astype(np.float64),
            **self.update_metrics(stats),
        }
        beta = (beta_schedule(self.t, cfg.run_steps, cfg.per_beta0)
                if self.per is not None else float("nan"))
        return {"charts/replay_size": float(self.replay.size), "charts/per_beta": beta}, per_seed


def module_state(m: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A network's state dict as CPU copies (for a checkpoint or policy.pt)."""
    return {k: v.detach().cpu().clone() for k, v in m.state_dict().items()}


def seed_slice(state: dict[str, torch.Tensor], s: int) -> dict[str, torch.Tensor]:
    """Seed ``s``'s slice of a stacked actor's state dict (a 1-seed actor loads it); the
    action bounds (``action_*`` buffers) are shared by every seed."""
    return {k: (v if k.startswith("action_") else v[s : s + 1].clone()) for k, v in state.items()}


def mean_per_update(total: torch.Tensor, n: np.ndarray) -> np.ndarray:
    """An accumulated statistic ``[S]`` divided by its update counts ``n [S]`` (NaN where a
    seed had no update this iteration)."""
    v = total.cpu().numpy().astype(np.float64)
    return np.where(n > 0, v / np.maximum(n, 1), np.nan)
