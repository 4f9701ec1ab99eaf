"""Recording one episode of a MuJoCo policy: its state per step (:class:`Trace`).

:func:`record_trace` runs the same episode as the run's evaluation and keeps, per step,
``qpos``/``qvel``, the torso's position and up-axis, which geoms touch the floor, the action
and the reward; :class:`Trace` round-trips through a JSON-ready dict (:data:`FORMAT`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from kspin.deep.envs import check_env_id, make_env
from kspin.validation import invalid

__all__ = ["FORMAT", "Trace", "record_trace"]

FORMAT = 1
"""Version of :class:`Trace`'s dict form and of a seed's gait record in eval.json. The rule
set is not versioned by it: each label's ``rules`` entry names the conditions and thresholds
that decided it (docs/gaits.md has the rules and the thresholds revised after validation)."""


@dataclass
class Trace:
    """One recorded episode. ``T`` = number of steps; states are recorded after the reset
    (row 0) and after every step (rows 1..T).

    Attributes:
        env_id: Gymnasium id.
        dt: control time step ``env.unwrapped.dt`` (s).
        reset_seed: the seed of ``reset`` (``None`` if unseeded).
        max_steps: the time limit the episode ran under.
        qpos: ``[T+1, nq]`` ``data.qpos`` (m, rad; free joints: position + quaternion wxyz).
        qvel: ``[T+1, nv]`` ``data.qvel`` (m/s, rad/s).
        torso_pos: ``[T+1, 3]`` world position of the body ``torso`` (m).
        torso_up: ``[T+1, 3]`` the torso's body z-axis in world coordinates (unit vector).
        contact: ``[T+1, G]`` bool, geom ``g`` touches a floor geom (a geom of the world
            body) in ``data.contact`` (MuJoCo's active contacts, margin included).
        contact_geoms: ``G`` names of the non-floor geoms (``<body>_geom<i>`` if unnamed).
        contact_bodies: ``G`` names of their bodies (the geom's name if the body is unnamed).
        action: ``[T, act_dim]`` the action applied (clipped to the bounds).
        reward: ``[T]`` reward per step.
        terminated: ``[T]`` bool, the env's ``terminated`` (only the last can be true).
        truncated: ``[T]`` bool, the env's ``truncated`` or the time limit (last step only).
        health: the env's health settings where it has them (``healthy_z_range``,
            ``healthy_angle_range``: lists ``[lo, hi]``; ``terminate_when_unhealthy``).
    """

    env_id: str
    dt: float
    reset_seed: int | None
    max_steps: int
    qpos: np.ndarray
    qvel: np.ndarray
    torso_pos: np.ndarray
    torso_up: np.ndarray
    contact: np.ndarray
    contact_geoms: tuple[str, ...]
    contact_bodies: tuple[str, ...]
    action: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    health: dict[str, Any] = field(default_factory=dict)

    _ARRAYS = ("qpos", "qvel", "torso_pos", "torso_up", "contact", "action", "reward",
               "terminated", "truncated")

    @property
    def steps(self) -> int:
        """``T``, the number of steps."""
        return int(self.reward.shape[0])

    @property
    def duration(self) -> float:
        """``T * dt`` (s)."""
        return self.steps * self.dt

    @property
    def episode_return(self) -> float:
        """Sum of the rewards."""
        return float(self.reward.sum())

    def touching(self, *names: str) -> np.ndarray:
        """``[T+1]`` bool: any of the geoms or bodies ``names`` touches the floor."""
        cols = [i for i, (g, b) in enumerate(zip(self.contact_geoms, self.contact_bodies,
                                                  strict=True)) if g in names or b in names]
        known = set(self.contact_geoms) | set(self.contact_bodies)
        unknown = [n for n in names if n not in known]
        if unknown:
            raise invalid("names", unknown, f"geom or body names of {self.env_id}: "
                          f"{sorted(known)}")
        return self.contact[:, cols].any(axis=1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (arrays as nested lists, bools as 0/1)."""
        d: dict[str, Any] = {"format": FORMAT, "env_id": self.env_id, "dt": self.dt,
                             "reset_seed": self.reset_seed, "max_steps": self.max_steps,
                             "contact_geoms": list(self.contact_geoms),
                             "contact_bodies": list(self.contact_bodies),
                             "health": {k: _finite_or_none(v) for k, v in
                                        self.health.items()}}
        for name in self._ARRAYS:
            a = getattr(self, name)
            d[name] = a.astype(np.int8).tolist() if a.dtype == bool else a.tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Trace:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = f"format {d.get('format')!r}" if isinstance(d, dict) else type(d).__name__
            raise invalid("trace", got=got, accepted=f"a dict from Trace.to_dict "
                          f"(format {FORMAT})")
        arrays: dict[str, np.ndarray] = {}
        for name in cls._ARRAYS:
            a = np.asarray(d[name], dtype=np.float64)
            if name in ("contact", "terminated", "truncated"):
                a = a.astype(bool)
            arrays[name] = a
        n_steps = arrays["reward"].shape[0]
        for name in ("qpos", "qvel", "torso_pos", "torso_up", "contact"):
            if arrays[name].ndim == 1:  # an empty list of lists comes back flat
                arrays[name] = arrays[name].reshape(n_steps + 1, -1)
        if arrays["action"].ndim == 1:
            arrays["action"] = arrays["action"].reshape(n_steps, -1)
        return cls(env_id=d["env_id"], dt=float(d["dt"]), reset_seed=d["reset_seed"],
                   max_steps=int(d["max_steps"]), contact_geoms=tuple(d["contact_geoms"]),
                   contact_bodies=tuple(d["contact_bodies"]),
                   health={k: _none_to_inf(v) for k, v in d["health"].items()}, **arrays)


def _finite_or_none(v: Any) -> Any:
    """A health range ``[lo, hi]`` with infinite ends as ``None`` (strict JSON has no inf)."""
    if isinstance(v, list):
        return [x if math.isfinite(x) else None for x in v]
    return v


def _none_to_inf(v: Any) -> Any:
    if isinstance(v, list) and len(v) == 2:
        return [-math.inf if v[0] is None else v[0], math.inf if v[1] is None else v[1]]
    return v


def _health(env: gym.Env) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("healthy_z_range", "healthy_angle_range"):
        v = getattr(env, "_" + key, None)
        if v is not None:
            out[key] = [float(x) for x in v]
    v = getattr(env, "_terminate_when_unhealthy", None)
    if v is not None:
        out["terminate_when_unhealthy"] = bool(v)
    return out


class _Recorder:
    """Reads one state row (qpos, qvel, torso pose, floor contacts) from a MuJoCo env."""

    def __init__(self, env: gym.Env) -> None:
        model = env.model
        self.data_of = lambda: env.data  # the env may replace data (set_state of a checkpoint)
        try:
            self.torso = model.body("torso").id
        except KeyError:  # not one of the locomotion tasks: the first body after the world
            self.torso = 1
        body_of = np.asarray(model.geom_bodyid)
        self.floor = np.flatnonzero(body_of == 0)
        self.geoms = np.flatnonzero(body_of != 0)
        self.col = np.full(model.ngeom, -1, dtype=np.int64)
        self.col[self.geoms] = np.arange(len(self.geoms))
        names, bodies = [], []
        for g in self.geoms:
            b = model.body(int(body_of[g])).name
            gname = model.geom(int(g)).name or f"{b or 'body'}_geom{int(g)}"
            names.append(gname)
            bodies.append(b or gname)
        self.names, self.bodies = tuple(names), tuple(bodies)
        self.is_floor = np.zeros(model.ngeom, dtype=bool)
        self.is_floor[self.floor] = True

    def row(self) -> tuple[np.ndarray, ...]:
        d = self.data_of()
        contact = np.zeros(len(self.geoms), dtype=bool)
        if d.ncon:
            g1 = np.asarray(d.contact.geom1)
            g2 = np.asarray(d.contact.geom2)
            for a, b in ((g1, g2), (g2, g1)):
                hit = self.is_floor[a] & (self.col[b] >= 0)
                contact[self.col[b[hit]]] = True
        up = np.asarray(d.xmat[self.torso]).reshape(3, 3)[:, 2]
        return (np.array(d.qpos), np.array(d.qvel), np.array(d.xpos[self.torso]), up.copy(),
                contact)


def record_trace(
    env_id: str,
    act: Callable[[np.ndarray], np.ndarray],
    reset_seed: int | None,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
    *,
    env: gym.Env | None = None,
) -> Trace:
    """Run one episode of the unwrapped MuJoCo env and record its state per step.

    Same episode as the run's evaluation (``kspin.deep.evaluate``): ``reset(seed=
    reset_seed)``, then ``act(obs)`` clipped to the action bounds, until ``terminated`` or
    the time limit.

    Args:
        env_id: Gymnasium id of a MuJoCo task (with a body named ``torso``).
        act: raw observation ``[obs_dim]`` -> action ``[act_dim]`` (e.g.
            :func:`kspin.deep.load_policy`).
        reset_seed: seed of the reset (test episode ``j`` of run seed ``s``:
            ``derive_seed(s, 4, j)``).
        env_kwargs: keyword arguments of ``gymnasium.make``.
        max_steps: time limit; ``None`` -> ``gymnasium.spec(env_id).max_episode_steps``.
        env: an already made unwrapped env of ``env_id`` to use (e.g. one with a render
            mode); not closed here. ``None`` makes (and closes) one.

    Returns:
        The :class:`Trace`.
    """
    if max_steps is None:
        max_steps = gym.spec(check_env_id(env_id)).max_episode_steps
        if max_steps is None:
            raise invalid("max_steps", None, f"a positive int ({env_id} has no time limit)")
    if int(max_steps) < 1:
        raise invalid("max_steps", max_steps, "a positive int")
    max_steps = int(max_steps)
    own = env is None
    if env is None:
        env = make_env(env_id, env_kwargs)
    env = env.unwrapped
    try:
        if getattr(env, "data", None) is None or type(env.data).__name__ != "MjData":
            raise invalid("env_id", env_id, "a MuJoCo environment")
        low = np.asarray(env.action_space.low, dtype=np.float64)
        high = np.asarray(env.action_space.high, dtype=np.float64)
        obs, _ = env.reset(seed=reset_seed)
        rec = _Recorder(env)
        rows = [rec.row()]
        actions, rewards, terms, truncs = [], [], [], []
        for t in range(max_steps):
            a = np.clip(np.asarray(act(np.asarray(obs, dtype=np.float64)), dtype=np.float64),
                        low, high)
            obs, r, te, tr, _ = env.step(a)
            tr = bool(tr) or t + 1 >= max_steps
            rows.append(rec.row())
            actions.append(a)
            rewards.append(float(r))
            terms.append(bool(te))
            truncs.append(bool(tr) and not te)
            if te or tr:
                break
        cols = list(zip(*rows, strict=True))
        return Trace(
            env_id=env_id, dt=float(env.dt), reset_seed=reset_seed, max_steps=max_steps,
            qpos=np.stack(cols[0]), qvel=np.stack(cols[1]), torso_pos=np.stack(cols[2]),
            torso_up=np.stack(cols[3]), contact=np.stack(cols[4]),
            contact_geoms=rec.names, contact_bodies=rec.bodies,
            action=np.stack(actions), reward=np.asarray(rewards),
            terminated=np.asarray(terms, dtype=bool), truncated=np.asarray(truncs, dtype=bool),
            health=_health(env))
    finally:
        if own:
            env.close()

