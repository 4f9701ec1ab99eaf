"""The environments of a run: ``S`` seeds x ``E`` envs, stepped in lockstep, restorable exactly.

We step the *unwrapped* Gymnasium environments (no wrapper overhead) and apply the spec's
time limit ourselves; an ended episode (terminated, or truncated at the time limit) is
reset at once (same-step autoreset, as SB3 and gymnasium < 1.0) and its final observation
returned separately. Env ``e`` of run seed ``seed`` is first reset with
``derive_seed(seed, STREAM_ENV, e)``; later resets continue the env's own ``np_random``.

``get_state`` / ``set_state`` capture everything a later step depends on, as data (numpy
arrays and plain values, never a pickle: a checkpoint loads with ``weights_only=True``):
the env's ``np_random`` bit-generator state, the episode step counter and, for MuJoCo envs,
every array of ``mujoco.MjData`` (positions, velocities, warm-start, the derived quantities
an env reads before it steps, such as Ant's body positions) and its time, copied into the
new env's own ``MjData``; arrays sized by the last step's contacts and constraints are
rebuilt by the next ``mj_step`` before anything reads them. A run resumed from a checkpoint
continues bit-identically (``tests/deep/test_safe_loading.py``, on the six MuJoCo tasks).
Other envs (classic control, toy text) are restored from their instance attributes that
are data (numbers, strings, arrays, plain containers); an attribute of any other kind that
is not a constant of the env (a space, the spec) makes the env's state unsavable, refused
when the run starts.

Discrete spaces (toy-text tasks such as FrozenLake, ``kspin/Gridworld-v0``): a
``Discrete(n)`` observation is one-hot encoded to a float vector of length ``n``
(:func:`obs_encoder`), and a ``Discrete(n)`` action space is ``act_dim = 1`` holding the
action index ``0..n-1`` as a float (bounds ``[0, n-1]``; the env receives
``space.start + int(index)``). Box spaces are handled exactly as before.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from kspin.validation import invalid

STREAM_ENV = 1
STREAM_POLICY = 2
STREAM_INIT = 3
STREAM_EVAL = 4


def derive_seed(seed: int, *keys: int) -> int:
    """A 32-bit seed derived from ``(seed, *keys)`` by ``numpy.random.SeedSequence``."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, np.uint32)[0])


def check_env_id(env_id: Any, name: str = "env_id") -> str:
    """``env_id`` if it is a Gymnasium id registered in this process, else a ``ValueError``
    naming ``name``. Nothing is imported: ``gymnasium.make("module:Env-v0")`` would import
    ``module``, so an id read from a run directory could run code; such ids are refused
    (import the module that registers the env first, then give its id)."""
    if not isinstance(env_id, str) or ":" in env_id or env_id not in gym.registry:
        raise invalid(name, env_id, "a Gymnasium id registered in this process, such as "
                      "'Hopper-v5' (ids of the form 'module:Env' are refused: making one "
                      "imports the module; import it yourself first)")
    return env_id


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The unwrapped environment ``gymnasium.make(env_id, **env_kwargs)`` (time limit and
    autoreset are handled by :class:`EnvSet`); ``env_id`` must be registered
    (:func:`check_env_id`)."""
    check_env_id(env_id)
    return gym.make(env_id, disable_env_checker=True, **(env_kwargs or {})).unwrapped


def _is_data(x: Any) -> bool:
    """A value a checkpoint stores as data: None, bool, number, str, bytes, a numpy array
    (not of objects) or scalar, or lists, tuples and dicts (plain keys) of those."""
    if x is None or isinstance(x, (bool, int, float, str, bytes, np.generic)):
        return not isinstance(x, np.generic) or x.dtype != object
    if isinstance(x, np.ndarray):
        return x.dtype != object
    if isinstance(x, (list, tuple)):
        return all(_is_data(v) for v in x)
    if isinstance(x, dict):
        return all(isinstance(k, (str, int)) and _is_data(v) for k, v in x.items())
    return False


_CONSTANT_TYPES = (gym.spaces.Space, gym.envs.registration.EnvSpec)
"""Attributes an env sets once at construction (its spaces and spec): not state."""


def mjdata_state(data: Any) -> dict[str, Any]:
    """Every array of a ``mujoco.MjData`` (copies) and its ``time``."""
    out: dict[str, Any] = {"time": float(data.time)}
    arrays = {}
    for name in dir(data):
        if name.startswith("_"):
            continue
        try:
            v = getattr(data, name)
        except Exception:  # noqa: S112 - an attribute MuJoCo does not expose here
            continue
        if isinstance(v, np.ndarray):
            arrays[name] = v.copy()
    out["arrays"] = arrays
    return out


def set_mjdata_state(data: Any, state: dict[str, Any]) -> None:
    """Copy :func:`mjdata_state`'s arrays into ``data``: each array of the same name and
    shape (those sized by the last step's contacts and constraints may differ; ``mj_step``
    rebuilds them first), then ``time``."""
    for name, v in state["arrays"].items():
        dst = getattr(data, name, None)
        if isinstance(dst, np.ndarray) and dst.shape == np.shape(v):
            np.copyto(dst, v)
    data.time = float(state["time"])


def env_attrs_state(attrs: dict[str, Any], owner: str) -> dict[str, Any]:
    """A non-MuJoCo env's state from its instance attributes ``attrs`` (its ``__dict__``):
    those that are data (module docstring); a ``ValueError`` naming the first attribute
    that is neither data nor a constant (``owner``: the env's class name, for the message)."""
    out = {}
    for k, v in attrs.items():
        if k in ("_np_random", "_np_random_seed") or isinstance(v, _CONSTANT_TYPES):
            continue
        if not _is_data(v):
            raise ValueError(f"attribute {k!r} of {owner} is a "
                             f"{type(v).__name__}, which a checkpoint cannot store as data")
        out[k] = v
    return out


def obs_encoder(space: gym.Space) -> tuple[int, Any]:
    """``(obs_dim, encode)`` of an observation space: a ``Discrete(n)`` observation becomes
    the one-hot float64 vector of length ``n`` (``encode(obs)``); for any other space
    ``encode`` is ``None`` (the observation is used as it is, flattened by assignment)."""
    if isinstance(space, gym.spaces.Discrete):
        n, start = int(space.n), int(space.start)
        eye = np.eye(n)

        def encode(obs: Any) -> np.ndarray:
            return eye[int(obs) - start]

        return n, encode
    return int(np.prod(space.shape)), None


def discrete_actions(space: gym.Space) -> tuple[int, int] | None:
    """``(n, start)`` of a ``Discrete`` action space, ``None`` for any other space."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.n), int(space.start)
    return None


def action_bounds(space: gym.Space) -> tuple[np.ndarray, np.ndarray, int]:
    """``(low, high, act_dim)`` of an action space as kspin.deep holds actions: a Box's own
    bounds; for ``Discrete(n)`` one float holding the index, in ``[0, n - 1]``."""
    disc = discrete_actions(space)
    if disc is None:
        return (np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64),
                int(np.prod(space.shape)))
    return np.zeros(1), np.full(1, float(disc[0] - 1)), 1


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
        self.discrete = discrete_actions(space)
        """``(n, start)`` of a ``Discrete`` action space, else ``None`` (Box)."""
        self.low, self.high, self.act_dim = action_bounds(space)
        self.obs_dim, self._encode = obs_encoder(self.envs[0].observation_space)
        self.seeds = seeds
        self.ep_len = np.zeros((self.n_seeds, num_envs), dtype=np.int64)
        self.stopped = np.zeros(self.n_seeds, dtype=bool)
        """Seeds whose envs are no longer stepped (:meth:`stop`)."""

    def stop(self, s: int) -> None:
        """Stop stepping seed index ``s``'s envs (its training diverged): from now on
        :meth:`step` returns zero observations and rewards and no episode end for them."""
        self.stopped[s] = True

    def reset_all(self) -> np.ndarray:
        """First reset of every env with its derived seed; raw obs ``[S, E, obs_dim]``."""
        out = np.zeros((self.n_seeds, self.num_envs, self.obs_dim))
        for i, env in enumerate(self.envs):
            s, e = divmod(i, self.num_envs)
            obs, _ = env.reset(seed=derive_seed(self.seeds[s], STREAM_ENV, e))
            out[s, e] = obs if self._encode is None else self._encode(obs)
        self.ep_len[:] = 0
        return out

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[tuple[int, int], np.ndarray]]:
        """Step every env with ``actions [S, E, act_dim]`` (clipped to the action bounds here;
        a discrete action is the index in ``actions[s, e, 0]``, truncated to an int).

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
        self.ep_len[~self.stopped] += 1
        for i, env in enumerate(self.envs):
            s, e = divmod(i, n_e)
            if self.stopped[s]:
                continue
            act = a[s, e] if self.discrete is None else self.discrete[1] + int(a[s, e, 0])
            obs, r, te, tr, _ = env.step(act)
            tr = bool(tr) or self.ep_len[s, e] >= self.max_episode_steps
            rewards[s, e] = r
            if te or tr:
                term[s, e] = bool(te)
                trunc[s, e] = not te
                final[(s, e)] = (np.asarray(obs, dtype=np.float64) if self._encode is None
                                 else self._encode(obs))
                obs, _ = env.reset()
                self.ep_len[s, e] = 0
            next_obs[s, e] = obs if self._encode is None else self._encode(obs)
        return next_obs, rewards, term, trunc, final

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue stepping exactly, as data (module docstring)."""
        states = []
        for env in self.envs:
            st: dict[str, Any] = {"np_random": env.np_random.bit_generator.state}
            data = getattr(env, "data", None)
            if data is not None and type(data).__name__ == "MjData":
                st["mujoco"] = mjdata_state(data)
            else:
                st["attrs"] = env_attrs_state(env.__dict__, type(env).__name__)
            states.append(st)
        return {"envs": states, "ep_len": self.ep_len.copy(), "stopped": self.stopped.copy()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`'s output (a state of these envs: the same task)."""
        for env, st in zip(self.envs, state["envs"], strict=True):
            if "mujoco" in st:
                set_mjdata_state(env.data, st["mujoco"])
            else:
                env.__dict__.update(st["attrs"])
            env.np_random.bit_generator.state = st["np_random"]
        self.ep_len[...] = state["ep_len"]
        self.stopped[...] = state.get("stopped", False)  # absent before divergence stops

    def close(self) -> None:
        for env in self.envs:
            env.close()
