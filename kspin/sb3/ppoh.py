"""PPO+H inside Stable-Baselines3: :class:`PPOH`, a ``stable_baselines3.PPO`` with the H-term.

The actor update of Alg. 1 line 15 is ``theta <- theta + alpha (grad J - lambda grad H)``:
gradient descent on ``ppo_loss - lam * h`` with ``h`` the objective of eq. (17) over windows
of K steps sampled from buffer D2 (:func:`kspin.deep.hterm.hterm_objective`). :class:`PPOH`
adds exactly that to SB3's PPO and nothing else:

* **D2** is kspin's :class:`~kspin.deep.d2_buffer.D2Buffer` (the windows of every finished
  episode, ranked by cumulative reward, the best ``keep_fraction`` kept, ``d2_capacity`` per
  buffer, oldest evicted first), filled after each rollout from SB3's own
  ``RolloutBuffer`` by :class:`~kspin.deep.d2_buffer.RolloutEpisodes`: episode boundaries
  from its ``episode_starts`` (and ``_last_episode_starts`` for the rollout's last step), the
  observations as the policy saw them, the sampled (pre-clipping) actions. An episode
  still running at a rollout's end is completed from the next rollout; no window crosses an
  episode boundary. All envs of the ``VecEnv`` feed one D2 (one seed, as kspin's trainer
  does with ``num_envs > 1``).
* **Rewards** of the windows are the env's per-step rewards, recorded as each step returns:
  before SB3 adds ``gamma * V(terminal obs)`` to a truncated step's reward, and before
  ``VecNormalize`` scales them (its ``get_original_reward()``). ``h_reward_norm`` then picks
  the reading: ``"none"`` raw (the paper), ``"minmax"`` min-max scaled to [0, 1] over D2
  (the authors' code, with ``h_gamma = 0.8``), ``"scaled"`` divided by ``VecNormalize``'s
  current return scale and clipped as it clips (the rewards the learner sees).
* **The update** is SB3's ``PPO.train()`` unchanged. For its duration the policy
  optimiser's ``zero_grad`` also back-propagates ``-lam * h`` on the minibatch's own D2
  windows (``B' = windows_per_minibatch``, default ``max(1, batch_size // k)``), so each
  minibatch's gradient is ``grad(ppo_loss - lam * h)`` before SB3 clips its norm and steps,
  as in kspin's PPO+H. The windows of all minibatches of one ``train()`` are drawn at once
  from the model's own ``numpy`` generator (seeded from ``seed``), so SB3's random streams
  are untouched: with ``lam = 0`` PPOH is SB3's PPO exactly (a test compares parameters),
  with D2 kept rewards-only for the ``train/h_value`` metric.
* **Logged** through SB3's logger: ``train/hterm`` (``h`` averaged over the minibatches)
  and ``train/h_value`` (Fig. 6's ``-mean_windows sum_k h_gamma^k r_k`` over D2).

One difference from kspin's own trainer: kspin stores raw observations in D2 and normalises
a window when it is used, with the current statistics; here a window's observations are the
rollout buffer's, normalised (under ``VecNormalize``) with the statistics of the step they
were collected at, as SB3's PPO loss itself sees them.

``save`` / ``PPOH.load`` are SB3's (its zip file); D2, the unfinished episodes and the
generator are saved with the model's other attributes, so a loaded model continues as the
saved one would. Loading trusts the file as SB3's ``load`` does (it unpickles): load only
files you made.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from kspin.deep.config import HTermConfig
from kspin.deep.d2_buffer import D2Buffer, HBatch, RolloutEpisodes
from kspin.deep.hterm import hterm_objective
from kspin.validation import invalid

D2_STREAM = 0x4B32
"""Second key of the D2 generator's seed (``default_rng([seed, D2_STREAM])``)."""


@dataclass
class HTermSettings(HTermConfig):
    """The H-term's arguments of :class:`PPOH`, checked by kspin's own H-term validation
    (the same fields, ranges and messages as ``--lam``, ``--k``, ... of kspin's trainer)."""

    H_REWARD_NORMS: ClassVar[tuple[str, ...]] = ("none", "minmax", "scaled")
    gamma: float = 0.99
    """PPO's discount (``h_gamma = None`` uses it)."""
    batch_size: int = 64
    """PPO's minibatch size (B' is derived from it)."""

    @property
    def h_minibatch_samples(self) -> int:
        return self.batch_size


class _StepRecorder:
    """A view of a ``VecEnv`` that records each step's rewards (before SB3 or
    ``VecNormalize`` change them); everything else is the env's."""

    def __init__(self, env: VecEnv, vec_normalize: Any) -> None:
        self._env = env
        self._vec_normalize = vec_normalize
        self.rewards: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)

    def step(self, actions: np.ndarray) -> Any:
        out = self._env.step(actions)
        raw = (out[1] if self._vec_normalize is None
               else self._vec_normalize.get_original_reward())
        self.rewards.append(np.array(raw, dtype=np.float64).reshape(-1))  # a copy
        return out


class PPOH(PPO):
    """Stable-Baselines3's PPO with the H-term of eq. (17) on D2 windows (module docstring).

    Args:
        policy: as ``stable_baselines3.PPO``.
        env: as ``stable_baselines3.PPO`` (a flat ``Box`` observation space, a ``Box`` action
            space).
        lam: H-term temperature lambda (Table 6: 2^-3); 0 is SB3's PPO exactly.
        k: window length K (Table 6: 16); at most the env's time limit.
        h_gamma: the H-term's discount; ``None`` uses ``gamma`` (the paper), the authors'
            code uses 0.8.
        h_reward_norm: ``"none"`` (raw rewards, the paper), ``"minmax"`` (the authors'
            code) or ``"scaled"`` (``VecNormalize``'s scaling; needs a
            ``VecNormalize(norm_reward=True)`` env).
        d2_capacity: windows kept in D2 (Sec. 5.5: 1000).
        keep_fraction: share of each episode's ``T - K + 1`` windows kept, best first.
        windows_per_minibatch: B'; ``None`` -> ``max(1, batch_size // k)``.
        **kwargs: every other argument of ``stable_baselines3.PPO``.
    """

    def __init__(self, policy: Any, env: Any, *, lam: float = 0.125, k: int = 16,
                 h_gamma: float | None = None, h_reward_norm: str = "none",
                 d2_capacity: int = 1000, keep_fraction: float = 0.8,
                 windows_per_minibatch: int | None = None, **kwargs: Any) -> None:
        self.hterm = HTermSettings(
            lam=lam, k=k, h_gamma=h_gamma, h_reward_norm=h_reward_norm,
            d2_capacity=d2_capacity, keep_fraction=keep_fraction,
            windows_per_minibatch=windows_per_minibatch,
            gamma=kwargs.get("gamma", 0.99), batch_size=kwargs.get("batch_size", 64))
        self.hterm._validate_d2()
        self.d2: D2Buffer | None = None
        self.d2_episodes: RolloutEpisodes | None = None
        self.d2_rng: np.random.Generator | None = None
        super().__init__(policy, env, **kwargs)

    @property
    def lam(self) -> float:
        """The H-term temperature."""
        return float(self.hterm.lam)

    # ------------------------------------------------------------------------- set-up
    #: The H-term's arguments of the constructor, which a loaded model keeps as saved.
    HTERM_ARGS: ClassVar[tuple[str, ...]] = ("lam", "k", "h_gamma", "h_reward_norm",
                                             "d2_capacity", "keep_fraction",
                                             "windows_per_minibatch")

    @classmethod
    def load(cls, path: Any, env: Any = None, device: Any = "auto",
             custom_objects: dict[str, Any] | None = None, print_system_info: bool = False,
             force_reset: bool = True, **kwargs: Any) -> PPOH:
        """SB3's ``load``. Keyword arguments change SB3's attributes as in SB3 (``gamma``,
        ``batch_size``, ... reach the H-term's derived values too); the H-term's own
        (:data:`HTERM_ARGS`) are refused by name: D2's windows were cut and ranked under the
        saved settings."""
        given = sorted(set(kwargs) & set(cls.HTERM_ARGS))
        if given:
            raise invalid(given[0], kwargs[given[0]], "no H-term argument to PPOH.load (a "
                          "loaded model keeps the H-term settings it was saved with, "
                          "model.hterm; train a new PPOH for others)")
        return super().load(path, env=env, device=device, custom_objects=custom_objects,
                            print_system_info=print_system_info, force_reset=force_reset,
                            **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.d2 is not None:  # PPOH.load: D2, its generator and episodes come from the file
            self.hterm.gamma, self.hterm.batch_size = self.gamma, self.batch_size  # load kwargs
            if self.env is not None:
                self._check_env_fits(self.env)
            if self.d2_episodes is None or self.d2_episodes.num_envs != self.n_envs:
                self.d2_episodes = RolloutEpisodes(self.n_envs)  # another env: no episode runs on
            return
        if not isinstance(self.observation_space, spaces.Box) or \
                len(self.observation_space.shape) != 1 or \
                not isinstance(self.action_space, spaces.Box):
            raise invalid("env", got=f"observation space {self.observation_space} and action "
                          f"space {self.action_space}", accepted="flat (1-D) Box observations "
                          "and Box actions (the H-term's log-densities of continuous actions; "
                          "D2 keeps observations as vectors)")
        self.hterm.gamma, self.hterm.batch_size = self.gamma, self.batch_size  # (checked in __init__)
        if self.env is not None:
            self._check_env_fits(self.env)
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        self.d2 = D2Buffer(1, self.hterm.d2_capacity, self.hterm.k, obs_dim, act_dim,
                           self.hterm.keep_fraction, rewards_only=self.lam == 0)
        self.d2_episodes = RolloutEpisodes(self.n_envs)
        self.d2_rng = np.random.default_rng(None if self.seed is None else [self.seed, D2_STREAM])

    def _check_env_fits(self, env: VecEnv) -> None:
        """``k`` at most the time limit; ``"scaled"`` only with a reward-scaling VecNormalize."""
        limits = [getattr(s, "max_episode_steps", None) for s in env.get_attr("spec")]
        limits = [t for t in limits if t is not None]
        if limits and self.hterm.k > min(limits):
            raise invalid("k", self.hterm.k, f"an int in [1, {min(limits)}] (an episode lasts at "
                          f"most {min(limits)} steps, a window cannot be longer)")
        vn = self._vec_normalize_env
        if self.hterm.h_reward_norm == "scaled" and (vn is None or not vn.norm_reward):
            raise invalid("h_reward_norm", "scaled", "'none' or 'minmax' ('scaled' divides by "
                          "VecNormalize's return scale: it needs a VecNormalize(norm_reward=True)"
                          " env)")

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._check_env_fits(self.env)

    # ------------------------------------------------------------------------- rollouts
    def collect_rollouts(self, env: VecEnv, callback: BaseCallback,
                         rollout_buffer: RolloutBuffer, n_rollout_steps: int) -> bool:
        """SB3's rollout, then its finished episodes into D2 (module docstring)."""
        assert self.d2 is not None and self.d2_episodes is not None
        recorder = _StepRecorder(env, self._vec_normalize_env)
        complete = super().collect_rollouts(recorder, callback, rollout_buffer, n_rollout_steps)  # type: ignore[arg-type]
        if not complete:  # a callback stopped it: these steps never reach the buffer
            self.d2_episodes.cut()
            return False
        full = not self.d2.rewards_only
        self.d2_episodes.add(
            self.d2, 0,
            rollout_buffer.observations if full else None,
            rollout_buffer.actions if full else None,
            np.stack(recorder.rewards), rollout_buffer.episode_starts,
            np.asarray(self._last_episode_starts))
        return True

    # ------------------------------------------------------------------------- update
    def _h_reward_scale(self) -> tuple[np.ndarray | None, float]:
        """Divisor and clip of the ``"scaled"`` reading (VecNormalize's current ones)."""
        if self.hterm.h_reward_norm != "scaled":
            return None, math.inf
        vn = self._vec_normalize_env
        assert vn is not None
        return np.array([math.sqrt(float(vn.ret_rms.var) + vn.epsilon)]), float(vn.clip_reward)

    def h_batch(self, n_minibatches: int) -> HBatch:
        """``B'`` D2 windows for each of ``n_minibatches`` minibatches (one draw)."""
        assert self.d2 is not None and self.d2_rng is not None
        scale, clip = self._h_reward_scale()
        return self.d2.h_batch(
            [self.d2_rng], n_minibatches, self.hterm.resolved_windows_per_minibatch,
            self.hterm.resolved_h_gamma, self.hterm.h_reward_norm == "minmax",
            lambda o: o.astype(np.float32), self.device, scale, clip)

    def hterm_of(self, hbatch: HBatch, m: int) -> th.Tensor:
        """``h`` (eq. (17)) of minibatch ``m``'s windows under the current policy: the
        log-densities of their stored actions, then :func:`hterm_objective`. Scalar, with
        gradient; 0 while D2 is empty."""
        obs = hbatch.obs[0, m]
        actions = hbatch.actions[0, m]
        logp = self.policy.get_distribution(obs).log_prob(actions)  # [B' * K]
        h = hterm_objective(logp.view(hbatch.rewards.shape[2:]), hbatch.rewards[0, m],
                            hbatch.gamma)
        return h * hbatch.mask[0]

    def _minibatches_per_train(self) -> int:
        per_epoch = math.ceil(self.rollout_buffer.buffer_size * self.rollout_buffer.n_envs
                              / self.batch_size)
        return self.n_epochs * per_epoch

    @contextlib.contextmanager
    def _hterm_in_each_step(self, hbatch: HBatch, values: list[float]) -> Iterator[None]:
        """For the ``with`` block, the optimiser's ``zero_grad`` also back-propagates
        ``-lam * h`` of the next minibatch's windows, so that SB3's ``loss.backward()`` adds
        its own gradient to it before the norm clip and the step."""
        optimizer = self.policy.optimizer
        plain_zero_grad = optimizer.zero_grad
        minibatch = iter(range(hbatch.obs.shape[1]))

        def zero_grad_with_hterm(set_to_none: bool = True) -> None:
            plain_zero_grad(set_to_none=set_to_none)
            h = self.hterm_of(hbatch, next(minibatch))
            (-self.lam * h).backward()
            values.append(float(h.detach()))

        optimizer.zero_grad = zero_grad_with_hterm  # type: ignore[method-assign]
        try:
            yield
        finally:
            del optimizer.zero_grad  # the class's method again

    def train(self) -> None:
        """SB3's PPO update, each minibatch's gradient with ``-lam * grad h`` added."""
        assert self.d2 is not None
        values: list[float] = []
        if self.lam > 0:
            with self._hterm_in_each_step(self.h_batch(self._minibatches_per_train()), values):
                super().train()
        else:
            super().train()
        self.logger.record("train/hterm", float(np.mean(values)) if values else 0.0)
        scale, clip = self._h_reward_scale()
        h_value = self.d2.h_values(self.hterm.resolved_h_gamma,
                                   self.hterm.h_reward_norm == "minmax", scale, clip)[0]
        if np.isfinite(h_value):
            self.logger.record("train/h_value", float(h_value))
