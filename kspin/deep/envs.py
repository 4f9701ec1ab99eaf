"""The environments of a run: ``S`` seeds x ``E`` envs, stepped in lockstep, restorable exactly.

We step the *unwrapped* Gymnasium environments (no wrapper overhead) and apply the spec's
time limit ourselves; an ended episode (terminated, or truncated at the time limit) is
reset at once (same-step autoreset, as SB3 and gymnasium < 1.0) and its final observation
returned separately. Env ``e`` of run seed ``seed`` is first reset with
``derive_seed(seed, STREAM_ENV, e)``; later resets continue the env's own ``np_random``.

``get_state`` / ``set_state`` capture everything a later step depends on: the env's
``np_random`` bit-generator state, the episode step counter and, for MuJoCo envs, the whole
``mujoco.MjData`` (pickled: positions, velocities, time, warm-start, derived quantities),
so that a run resumed from a checkpoint continues bit-identically. Other envs are restored
from a pickle of their instance ``__dict__`` (works for the classic-control ones).
"""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np

STREAM_ENV = 1
STREAM_POLICY = 2
STREAM_INIT = 3
STREAM_EVAL = 4


def derive_seed(seed: int, *keys: int) -> int:
    """A 32-bit seed derived from ``(seed, *keys)`` by ``numpy.random.SeedSequence``."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, np.uint32)[0])


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The unwrapped environment ``gymnasium.make(env_id, **env_kwargs)`` (time limit and
    autoreset are handled by :class:`EnvSet`)."""
    return gym.make(env_id, disable_env_checker=True, **(env_kwargs or {})).unwrapped


class EnvSet:
    """``S x E`` environments.

    Args:
        env_id: Gymnasium id.
        seeds: run seeds (length ``S``).
        num_envs: envs per seed ``E``.
        max_episode_steps: time limit.
        env_kwargs: keyword arguments of ``gymnasium.make``.
    """

    def __init__(self, env_id: str, seeds: tuple[int, ...], num_envs: int, max_episode_steps: int,
                 env_kwargs: dict[str, Any] | None = None):
        self.n_seeds = len(seeds)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.envs = [make_env(env_id, env_kwargs) for _ in range(self.n_seeds * num_envs)]
        space = self.envs[0].action_space
        self.low = np.asarray(space.low, dtype=np.float64)
        self.high = np.asarray(space.high, dtype=np.float64)
        self.obs_dim = int(np.prod(self.envs[0].observation_space.shape))
        self.act_dim = int(np.prod(space.shape))
        self.seeds = seeds
        self.ep_len = np.zeros((self.n_seeds, num_envs), dtype=np.int64)

    def reset_all(self) -> np.ndarray:
        """First reset of every env with its derived seed; raw obs ``[S, E, obs_dim]``."""
        out = np.zeros((self.n_seeds, self.num_envs, self.obs_dim))
        for i, env in enumerate(self.envs):
            s, e = divmod(i, self.num_envs)
            obs, _ = env.reset(seed=derive_seed(self.seeds[s], STREAM_ENV, e))
            out[s, e] = obs
        self.ep_len[:] = 0
        return out

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[tuple[int, int], np.ndarray]]:
        """Step every env with ``actions [S, E, act_dim]`` (clipped to the action bounds here).

        Returns:
            ``(next_obs [S, E, d], rewards [S, E], terminated [S, E], truncated [S, E],
            final_obs)`` where ``next_obs`` is the reset observation for envs whose episode
            ended and ``final_obs[(s, e)]`` their last observation.
        """
        a = np.clip(actions, self.low, self.high)
        n_s, n_e = self.n_seeds, self.num_envs
        next_obs = np.zeros((n_s, n_e, self.obs_dim))
        rewards = np.zeros((n_s, n_e))
        term = np.zeros((n_s, n_e), dtype=bool)
        trunc = np.zeros((n_s, n_e), dtype=bool)
        final: dict[tuple[int, int], np.ndarray] = {}
        self.ep_len += 1
        for i, env in enumerate(self.envs):
            s, e = divmod(i, n_e)
            obs, r, te, tr, _ = env.step(a[s, e])
            tr = bool(tr) or self.ep_len[s, e] >= self.max_episode_steps
            rewards[s, e] = r
            if te or tr:
                term[s, e] = bool(te)
                trunc[s, e] = not te
                final[(s, e)] = np.asarray(obs, dtype=np.float64)
                obs, _ = env.reset()
                self.ep_len[s, e] = 0
            next_obs[s, e] = obs
        return next_obs, rewards, term, trunc, final

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue stepping exactly (see module docstring)."""
        states = []
        for env in self.envs:
            st: dict[str, Any] = {"np_random": env.np_random.bit_generator.state}
            data = getattr(env, "data", None)
            if data is not None and type(data).__name__ == "MjData":
                st["mjdata"] = pickle.dumps(data)
            else:
                d = {k: v for k, v in env.__dict__.items() if k not in ("_np_random",)}
                st["dict"] = pickle.dumps(d)
            states.append(st)
        return {"envs": states, "ep_len": self.ep_len.copy()}

    def set_state(self, state: dict[str, Any]) -> None:
        for env, st in zip(self.envs, state["envs"], strict=True):
            if "mjdata" in st:
                env.data = pickle.loads(st["mjdata"])
            else:
                env.__dict__.update(pickle.loads(st["dict"]))
            env.np_random.bit_generator.state = st["np_random"]
        self.ep_len[...] = state["ep_len"]

    def close(self) -> None:
        for env in self.envs:
            env.close()
