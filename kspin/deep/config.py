"""Typed, documented configuration of a PPO / PPO+H run (Table 6 of the paper).

Every hyperparameter is a field of :class:`PPOConfig`. Defaults follow Table 6 of the paper
where it gives a value and CleanRL's ``ppo_continuous_action.py`` where it is silent; each
field's comment says which. :meth:`PPOConfig.validate` checks every field (and that the
environment exists, has a ``Box`` action space and episodes at least ``k`` steps long) and
raises one :class:`ValueError` naming the field and its accepted range, before any work.

Presets (``--preset``):

- ``paper`` (default): Table 6; "Mini-batch size 32" read as 32 *samples* per minibatch
  (64 minibatches per 2048-sample rollout), see ``docs/deep.md``.
- ``cleanrl``: CleanRL's ``ppo_continuous_action.py`` defaults for the fields Table 6 sets
  differently: 32 minibatches of 64 samples (``minibatch_size=64``) and 2 x 64 networks.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "cleanrl": {"minibatch_size": 64, "hidden_sizes": (64, 64)},
}


@dataclass
class PPOConfig:
    """All settings of one run of PPO (``lam = 0``) or PPO+H (``lam > 0``).

    ``total_steps`` counts environment steps *per seed*. All seeds train in one process as
    one batched computation (networks stacked on a leading seed axis), each with its own
    environments, RNG streams, observation/reward normalisers, optimiser state and D2 buffer.
    """

    # --- task and seeds ---------------------------------------------------------------------
    env_id: str = "Hopper-v5"
    """Gymnasium id of any environment with a ``Box`` action space."""
    seeds: tuple[int, ...] = (0,)
    """Run seeds (distinct, >= 0). Seed i's result does not depend on the other seeds (to
    float32 round-off: a batched matmul may round differently for another batch size)."""
    total_steps: int = 1_000_000
    """Environment steps per seed; rounded down to whole rollouts (``n_steps * num_envs``)."""
    num_envs: int = 1
    """Environments per seed, stepped in lockstep (CleanRL default 1)."""
    max_episode_steps: int | None = None
    """Time limit; ``None`` takes ``gymnasium.spec(env_id).max_episode_steps`` (1000 for MuJoCo)."""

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

    # --- H-term and buffer D2 (Sec. 4.1-4.2, Alg. 1, eq. (17)) ------------------------------
    lam: float = 0.125
    """H-term temperature lambda (Table 6: 2^-3). 0 is plain PPO: D2 is never sampled."""
    k: int = 16
    """Window length K of the H-term (Table 6: 16); at most the episode time limit."""
    d2_capacity: int = 1000
    """Windows held by each seed's D2 (Sec. 5.5: 1000); oldest evicted first."""
    keep_fraction: float = 0.8
    """Fraction of each episode's T-K+1 windows kept, best by cumulative reward (Sec. 4.1)."""
    windows_per_minibatch: int | None = None
    """B', windows per minibatch; ``None`` -> max(1, minibatch_size // k) (READING.md)."""
    h_gamma: float | None = None
    """Discount inside the H-term; ``None`` uses ``gamma`` (paper). Authors' code: 0.8."""
    h_reward_norm: str = "none"
    """``none`` (paper) or ``minmax``: per-step rewards min-max scaled to [0, 1] over D2."""

    # --- run bookkeeping --------------------------------------------------------------------
    eval_episodes: int = 10
    """Deterministic test episodes per seed at the end (paper: 100)."""
    checkpoint_every: int = 10
    """Write a checkpoint every N updates (and always after the last); 0 = only at the end."""
    tensorboard: bool = False
    """Also write TensorBoard event files under ``RUN_DIR/tb``."""
    device: str = "cpu"
    """Torch device of the networks."""
    torch_threads: int = 1
    """Intra-op threads of the PPO update (``torch.set_num_threads``); the rollout's small
    forwards always use 1. 0 = the CPUs this process may use (filled in by
    :meth:`resolved`; a resumed run keeps the recorded count). 2 threads gave the same
    parameters as 1 (within 1e-6) in the tests here, but reductions may round differently
    with other counts or machines; measure with ``benchmarks/time_update_phases.py``."""
    out: str | None = None
    """Run directory; ``None`` -> ``runs/<env>-lam<lam>-k<k>``."""
    quiet: bool = False
    """No progress bar."""

    # ----------------------------------------------------------------------------------------
    @property
    def batch_size(self) -> int:
        """Samples per seed per rollout: ``n_steps * num_envs``."""
        return self.n_steps * self.num_envs

    @property
    def num_updates(self) -> int:
        """Number of rollout + update iterations: ``total_steps // batch_size``."""
        return self.total_steps // self.batch_size

    @property
    def resolved_windows_per_minibatch(self) -> int:
        """B' (default ``max(1, minibatch_size // k)``)."""
        if self.windows_per_minibatch is not None:
            return self.windows_per_minibatch
        return max(1, self.minibatch_size // self.k)

    @property
    def resolved_h_gamma(self) -> float:
        """Discount used inside the H-term."""
        return self.gamma if self.h_gamma is None else self.h_gamma

    @property
    def resolved_torch_threads(self) -> int:
        """``torch_threads``, with 0 replaced by the number of CPUs this process may use."""
        return self.torch_threads if self.torch_threads > 0 else available_cpus()

    def resolved_max_episode_steps(self) -> int:
        """Time limit in steps (from the env spec when not set)."""
        if self.max_episode_steps is not None:
            return self.max_episode_steps
        spec = gym.spec(self.env_id)
        if spec.max_episode_steps is None:
            raise ValueError(
                f"max_episode_steps: env {self.env_id!r} has no time limit in its spec; "
                "pass max_episode_steps (an int >= 1)"
            )
        return int(spec.max_episode_steps)

    # ----------------------------------------------------------------------------------------
    def validate(self) -> PPOConfig:
        """Check every field; raise ``ValueError`` naming the field and its accepted range.

        Also checks that ``env_id`` is registered, has a ``Box`` action space (one throwaway
        instance is created for this) and that ``k`` fits in one episode. Returns ``self``.
        """

        def need(cond: bool, name: str, accepted: str) -> None:
            if not cond:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, accepted: {accepted}")

        def is_int(x: Any) -> bool:
            return isinstance(x, int) and not isinstance(x, bool)

        def is_num(x: Any) -> bool:
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

        # types of the flags, then numbers (cheap), then the environment
        for f in dataclasses.fields(self):
            if f.type in (bool, "bool"):
                need(isinstance(getattr(self, f.name), bool), f.name, "True or False")
        need(self.out is None or (isinstance(self.out, str) and len(self.out) > 0), "out",
             "None or a non-empty directory path")
        need(isinstance(self.seeds, tuple) and len(self.seeds) >= 1, "seeds",
             "a non-empty tuple of distinct ints >= 0")
        need(all(is_int(s) and 0 <= s < 2**31 for s in self.seeds), "seeds",
             "ints in [0, 2**31)")
        need(len(set(self.seeds)) == len(self.seeds), "seeds", "distinct ints (no repeats)")
        need(is_int(self.num_envs) and self.num_envs >= 1, "num_envs", "an int >= 1")
        need(is_int(self.n_steps) and self.n_steps >= 1, "n_steps", "an int >= 1")
        need(is_int(self.total_steps) and self.total_steps >= self.n_steps * self.num_envs,
             "total_steps", f"an int >= n_steps * num_envs = {self.n_steps * self.num_envs}")
        need(self.max_episode_steps is None
             or (is_int(self.max_episode_steps) and self.max_episode_steps >= 1),
             "max_episode_steps", "None or an int >= 1")
        need(is_num(self.learning_rate) and self.learning_rate > 0, "learning_rate",
             "a float > 0")
        need(is_num(self.adam_eps) and self.adam_eps > 0, "adam_eps", "a float > 0")
        need(is_num(self.gamma) and 0 < self.gamma <= 1, "gamma", "a float in (0, 1]")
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
        need(isinstance(self.hidden_sizes, tuple) and len(self.hidden_sizes) >= 1
             and all(is_int(h) and h >= 1 for h in self.hidden_sizes), "hidden_sizes",
             "a non-empty tuple of ints >= 1")
        need(self.activation in ("tanh", "relu"), "activation", "'tanh' or 'relu'")
        need(is_num(self.clip_obs) and self.clip_obs > 0, "clip_obs", "a float > 0")
        need(is_num(self.clip_reward) and self.clip_reward > 0, "clip_reward", "a float > 0")
        need(is_num(self.lam) and self.lam >= 0, "lam", "a float >= 0 (0 = plain PPO)")
        need(is_int(self.k) and self.k >= 1, "k", "an int >= 1")
        need(is_int(self.d2_capacity) and self.d2_capacity >= 1, "d2_capacity", "an int >= 1")
        need(is_num(self.keep_fraction) and 0 < self.keep_fraction <= 1, "keep_fraction",
             "a float in (0, 1]")
        need(self.windows_per_minibatch is None
             or (is_int(self.windows_per_minibatch) and self.windows_per_minibatch >= 1),
             "windows_per_minibatch", "None or an int >= 1")
        need(self.h_gamma is None or (is_num(self.h_gamma) and 0 < self.h_gamma <= 1),
             "h_gamma", "None or a float in (0, 1]")
        need(self.h_reward_norm in ("none", "minmax"), "h_reward_norm", "'none' or 'minmax'")
        need(is_int(self.eval_episodes) and self.eval_episodes >= 0, "eval_episodes",
             "an int >= 0")
        need(is_int(self.checkpoint_every) and self.checkpoint_every >= 0, "checkpoint_every",
             "an int >= 0 (0 = only at the end)")
        need(is_int(self.torch_threads) and self.torch_threads >= 0, "torch_threads",
             "an int >= 0 (0 = all CPUs this process may use)")
        need(isinstance(self.device, str) and _device_ok(self.device), "device",
             "a torch device string that exists here, e.g. 'cpu', 'cuda' or 'cuda:0'")

        # the environment: registered, Box actions, episodes long enough for K
        need(isinstance(self.env_id, str) and len(self.env_id) > 0, "env_id",
             "a registered Gymnasium id such as 'Hopper-v5'")
        try:
            gym.spec(self.env_id)
        except gym.error.Error as exc:
            raise ValueError(
                f"env_id: got {self.env_id!r}, accepted: a registered Gymnasium id "
                f"such as 'Hopper-v5' ({exc})"
            ) from None
        try:
            env = gym.make(self.env_id, disable_env_checker=True)
        except Exception as exc:  # missing extras (Box2D, Atari ...), bad kwargs, ...
            raise ValueError(
                f"env_id: {self.env_id!r} is registered but could not be created "
                f"({type(exc).__name__}: {exc}); accepted: an env that gymnasium.make builds "
                "here"
            ) from None
        try:
            act_space, obs_space = env.action_space, env.observation_space
        finally:
            env.close()
        if not isinstance(act_space, gym.spaces.Box):
            raise ValueError(
                f"env_id: {self.env_id!r} has action space {act_space}, accepted: an env "
                "with a continuous gymnasium.spaces.Box action space"
            )
        if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(
                f"env_id: {self.env_id!r} has observation space {obs_space}, accepted: an "
                "env with a flat (1-D) gymnasium.spaces.Box observation space"
            )
        t_max = self.resolved_max_episode_steps()
        if self.k > t_max:
            raise ValueError(
                f"k: got {self.k}, accepted: an int in [1, {t_max}] (an episode of "
                f"{self.env_id} lasts at most {t_max} steps, a window cannot be longer)"
            )
        return self

    # ----------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of all fields (tuples as lists)."""
        d = dataclasses.asdict(self)
        d["seeds"] = list(self.seeds)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PPOConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"config: unknown fields {sorted(unknown)}, accepted: {sorted(names)}")
        d = dict(d)
        for key in ("seeds", "hidden_sizes"):  # JSON lists -> tuples; anything else is left
            if isinstance(d.get(key), list):  # for validate() to reject by name
                d[key] = tuple(d[key])
        return cls(**d)

    def resolved(self, out: str) -> PPOConfig:
        """A copy with every value that means "derived" (``None``, ``torch_threads=0``)
        replaced by the value the run uses.

        ``max_episode_steps``, ``windows_per_minibatch``, ``h_gamma`` and ``torch_threads``
        take the values the run uses, ``out`` the run directory; the run behaves the same.
        A resumed run keeps these values, the thread count included. This is what a run
        writes to ``config.json``. Call on a validated config.
        """
        return dataclasses.replace(
            self,
            max_episode_steps=self.resolved_max_episode_steps(),
            windows_per_minibatch=self.resolved_windows_per_minibatch,
            h_gamma=self.resolved_h_gamma,
            torch_threads=self.resolved_torch_threads,
            out=out,
        )

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> PPOConfig:
        """A config from a named preset (``paper`` or ``cleanrl``) plus overrides."""
        if name not in PRESETS:
            raise ValueError(f"preset: got {name!r}, accepted: one of {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _device_ok(device: str) -> bool:
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        return False
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        return n > 0 and (dev.index is None or dev.index < n)
    return dev.type == "cpu"


FIELD_DOCS: dict[str, str] = {}
"""Field name -> its docstring, filled below from the source (used by ``--help`` and docs)."""


def _collect_field_docs() -> None:
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(PPOConfig))
    body = tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            FIELD_DOCS[node.target.id] = nxt.value.value


_collect_field_docs()
