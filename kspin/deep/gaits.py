"""What a trained MuJoCo policy does: rule-based gait labels ("policy types", paper Table 2).

The paper (Sec. 2.2, 5.4, Fig. 2, Table 2; Appx. B.2, Table 4) counts, per task and
algorithm, how many of 20 seeds converged to each policy type; the authors classified
rendered videos by eye. Here a test episode is recorded (:func:`record_trace`: MuJoCo state
per step), reduced to a few physical quantities (forward velocity, torso pitch and height,
time upside down, flight phases, which legs touch the floor, whether and how the robot
fell) and labelled by explicit threshold rules (:func:`classify`). A trace that fits no
rule is labelled ``other``, never forced into a paper label. :func:`label_seed` labels
several test episodes of one seed and takes the majority; ``python -m kspin.deep.gaits
RUN_DIR`` writes the labels of a finished run into its ``eval.json``.

Conventions (all tasks): forward is world ``+x`` (the direction the reward pays for);
``forward_velocity_m_s`` is the root's net x displacement over the episode divided by its
duration (m/s); ``pitch`` of the planar robots (Hopper, Walker2d, HalfCheetah) is the
``rooty`` hinge angle ``qpos[2]`` in rad, positive = torso top / nose rotated forward-down
(checked against the body frame: at ``+0.3`` rad the HalfCheetah's head is lower than its
torso, the Hopper's torso leans towards ``+x``); "upside down" = the torso's body z-axis
points below the horizon. The rules, their thresholds and the reasons for them are in
:data:`RULES` and ``docs/gaits.md``. The thresholds are a first calibration from the
physics of each task and the returns in Table 2; they have **not** yet been validated
against labels given by eye (see ``docs/gaits.md``).

Margin: every rule is a conjunction of conditions ``feature >= t`` or ``feature <= t``;
a condition's margin is its signed distance to the threshold relative to the threshold,
``(value - t) / |t|`` for ``>=`` and ``(t - value) / |t|`` for ``<=`` (``|t|`` replaced by 1
when ``t == 0``; a 0/1 flag such as ``survived`` against ``t = 0.5`` has margin +-1). A
rule that applies has the margin of its closest non-flag condition; one that does not is
as far from applying as its worst failing condition. :attr:`GaitLabel.margin` of a label is
the margin of the label's best applying rule, capped by the distance of the nearest rule of
another label with priority over it: how much, relative to its threshold, the deciding
quantity would have to change to change the label (0.2 = 20 % of the threshold; >= 1 = far
from every threshold). For ``other`` it is negative: minus the distance to the nearest rule.
:attr:`GaitLabel.rule` names the deciding condition.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from kspin.deep.checkpoint import EVAL, POLICY, atomic_write_json
from kspin.deep.envs import STREAM_EVAL, check_env_id, derive_seed, make_env
from kspin.deep.policy import load_policy
from kspin.deep.registry import read_config
from kspin.validation import invalid

FORMAT = 1
"""Version of :class:`Trace`'s dict form and of a seed's gait record in eval.json. The rule
set is not versioned by it: each label's ``rules`` entry names the conditions and thresholds
that decided it (docs/gaits.md has the rules and the thresholds revised after validation)."""

OTHER = "other"

# ----------------------------------------------------------------------------- recording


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


# ----------------------------------------------------------------------------- features


def _fraction(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else 0.0


def _fell(trace: Trace, unhealthy: np.ndarray) -> tuple[bool, int]:
    """(fell, index of the state where the final fall began).

    Fell = the env terminated the episode, or (termination switched off) the episode ends
    in an unhealthy state. The fall begins at the first state of the final unhealthy run.
    """
    last = trace.steps
    fell = bool(trace.terminated[-1]) or bool(unhealthy[-1])
    if not fell:
        return False, last
    t = last
    while t > 0 and unhealthy[t - 1]:
        t -= 1
    if not unhealthy[last]:  # terminated for another reason (e.g. the state range)
        t = last
    return True, t


def _runs(x: np.ndarray) -> list[int]:
    """Lengths of the runs of ``True`` in the bool array ``x``."""
    out, n = [], 0
    for v in x:
        if v:
            n += 1
        elif n:
            out.append(n)
            n = 0
    if n:
        out.append(n)
    return out


def _common(trace: Trace) -> dict[str, float]:
    x = trace.qpos[:, 0]
    dur = max(trace.duration, 1e-12)
    v = float(x[-1] - x[0]) / dur
    airborne = ~trace.contact[1:].any(axis=1)
    phases = _runs(airborne)
    return {
        "steps": float(trace.steps),
        "duration_s": float(trace.duration),
        "episode_return": trace.episode_return,
        "terminated": float(trace.terminated[-1]),
        "displacement_m": float(x[-1] - x[0]),
        "forward_velocity_m_s": v,
        "abs_forward_velocity_m_s": abs(v),
        "upside_down_fraction": _fraction(trace.torso_up[1:, 2] < 0.0),
        "flight_fraction": _fraction(airborne),
        "flight_phases": float(len(phases)),
        "flight_mean_s": float(np.mean(phases)) * trace.dt if phases else 0.0,
        "torso_height_median_m": float(np.median(trace.torso_pos[:, 2])),
    }


# default health ranges of the v5 tasks (used when a trace does not carry the env's own)
_DEFAULT_HEALTH = {
    "Hopper": {"healthy_z_range": [0.7, math.inf], "healthy_angle_range": [-0.2, 0.2]},
    "Walker2d": {"healthy_z_range": [0.8, 2.0], "healthy_angle_range": [-1.0, 1.0]},
    "Ant": {"healthy_z_range": [0.2, 1.0]},
    "Humanoid": {"healthy_z_range": [1.0, 2.0]},
}


def _health_of(task: str, trace: Trace) -> dict[str, Any]:
    h = dict(_DEFAULT_HEALTH.get(task, {}))
    h.update({k: v for k, v in trace.health.items() if k in ("healthy_z_range",
                                                             "healthy_angle_range")})
    return h


def _planar(task: str, trace: Trace) -> dict[str, float]:
    """Hopper, Walker2d, HalfCheetah (x, z, pitch = qpos[0], qpos[1], qpos[2])."""
    f = _common(trace)
    pitch = trace.qpos[:, 2]  # the hinge angle: it counts whole turns
    wrapped = np.angle(np.exp(1j * pitch))  # the torso's attitude, in (-pi, pi]
    f["pitch_median_rad"] = (float(np.median(wrapped[1:])) if trace.steps
                             else float(wrapped[0]))
    f["net_turns"] = float(pitch[-1] - pitch[0]) / (2 * math.pi)
    f["abs_net_turns"] = abs(f["net_turns"])
    h = _health_of(task, trace)
    if h:
        z = trace.qpos[:, 1]  # the envs' own health check reads qpos[1] (rootz)
        zlo, zhi = h["healthy_z_range"]
        alo, ahi = h["healthy_angle_range"]
        unhealthy = (z < zlo) | (z > zhi) | (pitch < alo) | (pitch > ahi)
        fell, t_fall = _fell(trace, unhealthy)
        f["fell"] = float(fell)
        f["survived"] = float(not fell)
        f["fall_time_s"] = t_fall * trace.dt if fell else f["duration_s"]
        f["fall_pitch_rad"] = float(wrapped[t_fall])
    return f


def _features_halfcheetah(trace: Trace) -> dict[str, float]:
    f = _planar("HalfCheetah", trace)
    f["head_contact_fraction"] = _fraction(trace.touching("head")[1:])
    return f


def _features_ant(trace: Trace) -> dict[str, float]:
    f = _common(trace)
    zlo, zhi = _health_of("Ant", trace)["healthy_z_range"]
    z = trace.qpos[:, 2]  # the env's own health check reads qpos[2] (root z)
    fell, _ = _fell(trace, (z < zlo) | (z > zhi))
    f["fell"] = float(fell)
    f["survived"] = float(not fell)
    f["jumped_out"] = float(fell and z[-1] > zhi)  # left the healthy range upwards
    return f


_GAP_S = 0.06  # a touchdown needs this long without contact before it (filters chatter)


def _touchdowns(c: np.ndarray, gap: int) -> int:
    """Rising edges of the contact signal ``c [T+1]`` preceded by >= ``gap`` free steps."""
    n, free = 0, 0
    for t in range(1, len(c)):
        if c[t]:
            if not c[t - 1] and free >= gap:
                n += 1
            free = 0
        else:
            free += 1
    return n


def _legs(trace: Trace, left: tuple[str, ...], right: tuple[str, ...]) -> dict[str, float]:
    """Touchdowns per leg (any of its bodies touching the floor) and their balance."""
    gap = max(1, round(_GAP_S / trace.dt))
    c_left, c_right = trace.touching(*left), trace.touching(*right)
    n_left, n_right = _touchdowns(c_left, gap), _touchdowns(c_right, gap)
    total = n_left + n_right
    return {
        "touchdowns_left": float(n_left),
        "touchdowns_right": float(n_right),
        "touchdowns_total": float(total),
        "touchdown_minor_share": min(n_left, n_right) / total if total else 0.0,
        "left_contact_fraction": _fraction(c_left[1:]),
        "right_contact_fraction": _fraction(c_right[1:]),
    }


def _features_walker(trace: Trace) -> dict[str, float]:
    f = _planar("Walker2d", trace)
    f.update(_legs(trace, ("thigh_left", "leg_left", "foot_left"), ("thigh", "leg", "foot")))
    return f


def _features_humanoid(trace: Trace) -> dict[str, float]:
    f = _common(trace)
    zlo, zhi = _health_of("Humanoid", trace)["healthy_z_range"]
    z = trace.qpos[:, 2]  # the env's own health check reads qpos[2] (root z)
    fell, _ = _fell(trace, (z < zlo) | (z > zhi))
    f["fell"] = float(fell)
    f["survived"] = float(not fell)
    f.update(_legs(trace, ("left_thigh", "left_shin", "left_foot"),
                   ("right_thigh", "right_shin", "right_foot")))
    return f


def _features_swimmer(trace: Trace) -> dict[str, float]:
    f = _common(trace)
    for k in ("upside_down_fraction", "flight_fraction", "flight_phases", "flight_mean_s",
              "torso_height_median_m"):
        f.pop(k)  # a swimmer lies in the plane: no up or down, no floor
    return f


# ----------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class Cond:
    """One condition ``feature >= threshold`` (``op='>='``) or ``feature <= threshold``."""

    feature: str
    op: str
    threshold: float

    def margin(self, features: dict[str, float]) -> float:
        """Signed relative distance to the threshold; >= 0 iff satisfied."""
        value = features[self.feature]
        scale = abs(self.threshold) or 1.0
        d = value - self.threshold if self.op == ">=" else self.threshold - value
        return d / scale

    def __str__(self) -> str:
        return f"{self.feature} {self.op} {self.threshold:g}"


@dataclass(frozen=True)
class Rule:
    """A label given when every condition holds; ``why`` says what it means physically."""

    label: str
    conds: tuple[Cond, ...]
    why: str


def _c(feature: str, op: str, threshold: float) -> Cond:
    return Cond(feature, op, threshold)


SURVIVED = _c("survived", ">=", 0.5)

FLAGS = frozenset({"fell", "survived", "jumped_out", "terminated"})
"""Features that are 0/1 flags (compared with 0.5: margin +-1)."""

LABELS: dict[str, tuple[str, ...]] = {
    "HalfCheetah": ("running", "flipping", "diving", "balancing"),
    "Ant": ("running", "jumping", "flipping"),
    "Humanoid": ("two-legs", "one-leg", "backward"),
    "Hopper": ("hopping", "diving", "balancing"),
    "Swimmer": ("moving", "balancing"),
    "Walker2d": ("walking", "diving", "balancing"),
}
"""Each task's labels in Table 2's order (the first is the paper's stationary one);
``other`` is added to every task."""

RULES: dict[str, tuple[Rule, ...]] = {
    "Hopper": (
        Rule("diving", (_c("fell", ">=", 0.5), _c("fall_pitch_rad", ">=", 0.1)),
             "falls forward: the episode ends in a fall (terminated: height < 0.7 m or "
             "abs(pitch) > 0.2 rad) with the torso pitched >= 0.1 rad forward-down when the fall "
             "begins (half the healthy 0.2 rad)"),
        Rule("balancing", (SURVIVED, _c("abs_forward_velocity_m_s", "<=", 0.25)),
             "stays up to the end (no fall) with abs(mean forward velocity) <= 0.25 m/s "
             "(< 2 m over the 8 s episode; a hopping policy makes ~2-3 m/s)"),
        Rule("hopping", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                         _c("flight_fraction", ">=", 0.05)),
             "stable gait: no fall, mean forward velocity >= 0.5 m/s and at least 5 % of "
             "the time with no part touching the floor (flight phases)"),
    ),
    "Walker2d": (
        Rule("diving", (_c("fell", ">=", 0.5), _c("fall_pitch_rad", ">=", 0.5)),
             "falls forward: the episode ends in a fall (height outside [0.8, 2] m or "
             "abs(pitch) > 1 rad) with the torso pitched >= 0.5 rad forward when it begins"),
        Rule("diving", (SURVIVED, _c("pitch_median_rad", ">=", 0.6),
                        _c("forward_velocity_m_s", ">=", 0.5)),
             "dives along: no fall, but moves forward (>= 0.5 m/s) with the torso pitched "
             "forward by a median >= 0.6 rad (~35 deg; the healthy limit is 1 rad)"),
        Rule("balancing", (SURVIVED, _c("abs_forward_velocity_m_s", "<=", 0.25)),
             "stands: stays up to the end with abs(mean forward velocity) <= 0.25 m/s"),
        Rule("balancing", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                           _c("touchdowns_total", ">=", 4.0),
                           _c("touchdown_minor_share", "<=", 0.25)),
             "balances on one leg: moves forward (>= 0.5 m/s) hopping on one leg, the other "
             "makes <= 25 % of the touchdowns (held up or dragged)"),
        Rule("walking", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5)),
             "stable gait: no fall, upright, mean forward velocity >= 0.5 m/s"),
    ),
    "HalfCheetah": (
        Rule("flipping", (_c("upside_down_fraction", ">=", 0.5),),
             "on its back: the torso's up-axis points down at least half of the time"),
        Rule("flipping", (_c("abs_net_turns", ">=", 2.0),),
             "somersaults: the torso turns over at least twice in the episode"),
        Rule("diving", (_c("pitch_median_rad", ">=", 0.35),),
             "nose down: median pitch >= 0.35 rad (~20 deg) forward-down, i.e. moves or "
             "stands on its front leg / head (tuned by eye: 0.5 at first)"),
        Rule("diving", (_c("head_contact_fraction", ">=", 0.25),),
             "head on the floor at least 25 % of the time"),
        Rule("balancing", (_c("pitch_median_rad", "<=", -0.7),),
             "reared up on the hind legs: median pitch <= -0.7 rad (~40 deg nose up)"),
        Rule("balancing", (_c("abs_forward_velocity_m_s", "<=", 0.5),),
             "stands: abs(mean forward velocity) <= 0.5 m/s (a running cheetah makes ~5 m/s)"),
        Rule("running", (_c("forward_velocity_m_s", ">=", 1.0),),
             "upright, mean forward velocity >= 1 m/s"),
    ),
    "Ant": (
        Rule("flipping", (_c("upside_down_fraction", ">=", 0.5),),
             "on its back: the torso's up-axis points down at least half of the time"),
        Rule("jumping", (_c("flight_fraction", ">=", 0.3),),
             "no leg touches the floor at least 30 % of the time (a four-legged run keeps "
             "a foot down most of the time)"),
        Rule("jumping", (_c("jumped_out", ">=", 0.5),),
             "the episode ends with the torso above the healthy height (1 m): jumped out"),
        Rule("running", (SURVIVED, _c("forward_velocity_m_s", ">=", 1.0)),
             "upright, no termination, mean forward velocity >= 1 m/s (trained ~3-4 m/s)"),
    ),
    "Humanoid": (
        Rule("backward", (SURVIVED, _c("forward_velocity_m_s", "<=", -0.3)),
             "no fall, mean forward velocity <= -0.3 m/s (runs backwards)"),
        Rule("one-leg", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                         _c("touchdowns_total", ">=", 4.0),
                         _c("touchdown_minor_share", "<=", 0.25)),
             "no fall, forward >= 0.5 m/s, and one leg makes <= 25 % of the touchdowns "
             "(the other is held up or dragged): hops on one leg"),
        Rule("two-legs", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                          _c("touchdowns_total", ">=", 4.0),
                          _c("touchdown_minor_share", ">=", 0.25)),
             "no fall, forward >= 0.5 m/s, both legs make touchdowns (each >= 25 %)"),
    ),
    "Swimmer": (
        Rule("moving", (_c("forward_velocity_m_s", ">=", 0.075),),
             "mean forward velocity >= 0.075 m/s (return ~75 over 1000 steps; trained "
             "moving swimmers make ~0.1-0.15 m/s)"),
        Rule("balancing", (_c("abs_forward_velocity_m_s", "<=", 0.05),),
             "little net displacement: abs(mean forward velocity) <= 0.05 m/s (<= 2 m in 40 s; "
             "the slow local optimum, return ~30-50)"),
    ),
}
"""Per task, the rules in priority order: the first rule whose conditions all hold gives
the label; none -> ``other``."""

_FEATURES: dict[str, Callable[[Trace], dict[str, float]]] = {
    "Hopper": lambda t: _planar("Hopper", t),
    "Walker2d": _features_walker,
    "HalfCheetah": _features_halfcheetah,
    "Ant": _features_ant,
    "Humanoid": _features_humanoid,
    "Swimmer": _features_swimmer,
}


def task_of(env_id: str) -> str:
    """The task name of a Gymnasium id (``'Hopper-v5'`` -> ``'Hopper'``), or ``ValueError``
    for a task without gait rules."""
    base = str(env_id).split("/")[-1].split("-v")[0] if isinstance(env_id, str) else None
    if base not in RULES:
        raise invalid("env_id", env_id, "one of " + ", ".join(
            f"{t}-v*" for t in sorted(RULES)) + " (tasks with gait rules)")
    return base


def has_rules(env_id: str) -> bool:
    """Whether :func:`classify` has a rule set for ``env_id``'s task."""
    try:
        task_of(env_id)
    except ValueError:
        return False
    return True


def labels_of(env_id: str) -> tuple[str, ...]:
    """The labels :func:`classify` can give for ``env_id`` (Table 2's, then ``other``)."""
    return (*LABELS[task_of(env_id)], OTHER)


@dataclass(frozen=True)
class GaitLabel:
    """The label of one trace.

    Attributes:
        label: one of :func:`labels_of` (``other`` if no rule fits).
        features: the physical quantities the rules read (units in the names: ``_m``,
            ``_m_s``, ``_rad``, ``_s``; ``*_fraction`` of the recorded states; 0/1 flags).
        margin: relative distance of the deciding condition from its threshold (module
            docstring): >= 0 for a label, < 0 for ``other``.
        rule: the deciding condition, e.g. ``'hopping: flight_fraction 0.31 >= 0.05'``.
    """

    label: str
    features: dict[str, float]
    margin: float
    rule: str = ""


def classify(env_id: str, trace: Trace) -> GaitLabel:
    """The gait label of ``trace`` by the rules of its task (:data:`RULES`)."""
    task = task_of(env_id)
    if task_of(trace.env_id) != task:
        raise invalid("trace", trace.env_id, f"a trace of a {task} env")
    if trace.steps < 1:
        raise invalid("trace", got="0 steps", accepted="a trace of at least one step")
    return label_features(env_id, _FEATURES[task](trace))


def label_features(env_id: str, feats: dict[str, float]) -> GaitLabel:
    """The gait label of an episode from its physical quantities (``GaitLabel.features``,
    e.g. eval.json's stored ``features``) by the rules of the task of ``env_id``: how a
    revised rule set relabels recorded episodes without replaying them."""
    task = task_of(env_id)
    rules = RULES[task]
    need = sorted({c.feature for r in rules for c in r.conds} - set(feats))
    if need:
        raise invalid("feats", sorted(feats), f"the {task} features, including {need}")
    feats = {k: float(v) for k, v in feats.items()}
    evals = [_evaluate(rule, feats) for rule in rules]
    first = next((i for i, (ok, *_) in enumerate(evals) if ok), None)
    if first is None:  # no rule applies: how far is the nearest one?
        i = min(range(len(rules)), key=lambda j: evals[j][1])
        return GaitLabel(OTHER, feats, -evals[i][1], f"{OTHER}; nearest: {evals[i][2]}")
    label = rules[first].label
    # robustness of the label: its best satisfied rule, limited by the nearest rule of
    # another label that has priority over it
    own = max((e for j, e in enumerate(evals) if e[0] and rules[j].label == label),
              key=lambda e: e[1])
    higher = [e for j, e in enumerate(evals[:first]) if rules[j].label != label]
    blocker = min(higher, key=lambda e: e[1], default=None)
    if blocker is not None and blocker[1] < own[1]:
        return GaitLabel(label, feats, blocker[1],
                         f"{label}: {own[2]}; nearest higher rule: {blocker[2]}")
    return GaitLabel(label, feats, own[1], f"{label}: {own[2]}")


def _evaluate(rule: Rule, feats: dict[str, float]) -> tuple[bool, float, str]:
    """``(applies, distance, text)``: for a rule that applies, its margin (the smallest of
    its non-flag conditions; a satisfied 0/1 flag cannot be "close" and counts only in a
    rule of flags alone) and that condition; for one that does not, how far it is from
    applying (its worst failing condition) and that condition."""
    margins = [(c.margin(feats), c) for c in rule.conds]
    if all(m >= 0 for m, _ in margins):
        graded = [mc for mc in margins if mc[1].feature not in FLAGS] or margins
        m, c = min(graded, key=lambda mc: mc[0])
        return True, m, f"{c.feature} {feats[c.feature]:.4g} {c.op} {c.threshold:g}"
    m, c = min(margins, key=lambda mc: mc[0])
    return False, -m, (f"{rule.label} needs {c.feature} {c.op} {c.threshold:g}, got "
                       f"{feats[c.feature]:.4g}")


def rules_table() -> str:
    """The rules as a Markdown table (task, priority, label, conditions, meaning), as in
    ``docs/gaits.md``."""
    rows = ["| task | # | label | conditions (all must hold) | meaning |",
            "|---|---|---|---|---|"]
    for task, rules in RULES.items():
        for i, r in enumerate(rules, 1):
            conds = " and ".join(f"`{c}`" for c in r.conds)
            rows.append(f"| {task} | {i} | {r.label} | {conds} | {r.why} |")
        rows.append(f"| {task} | - | other | no rule above applies | |")
    return "\n".join(rows)


def majority(labels: Sequence[str]) -> str:
    """The label of the most episodes; a tie for the most (or none) -> ``other``."""
    counts = Counter(labels).most_common()
    if not counts or (len(counts) > 1 and counts[0][1] == counts[1][1]):
        return OTHER
    return counts[0][0]


def label_seed(
    env_id: str,
    act: Callable[[np.ndarray], np.ndarray],
    reset_seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Record and classify the test episodes ``reset_seeds`` of one seed's policy ``act``.

    Returns:
        ``{"label": majority label (:func:`majority`), "episodes": [label per episode],
        "margins": [...], "rules": [deciding condition per episode], "features": [dict per
        episode], "counts": {label: episodes}, "reset_seeds": [...], "returns": [...],
        "lengths": [...], "format": FORMAT}``: JSON-ready, the value of
        ``eval["seeds"][str(seed)]["gait"]``.
    """
    task_of(env_id)
    if len(reset_seeds) < 1:
        raise invalid("reset_seeds", list(reset_seeds), "at least one reset seed")
    labels, returns, lengths = [], [], []
    for s in reset_seeds:
        trace = record_trace(env_id, act, int(s), env_kwargs, max_steps)
        labels.append(classify(env_id, trace))
        returns.append(trace.episode_return)
        lengths.append(trace.steps)
    out = _label_fields(labels)
    out.update(features=[{k: float(v) for k, v in g.features.items()} for g in labels],
               reset_seeds=[int(s) for s in reset_seeds], returns=returns, lengths=lengths)
    return out


def _label_fields(labels: Sequence[GaitLabel]) -> dict[str, Any]:
    """The parts of a seed's gait record that its episodes' labels decide."""
    episodes = [g.label for g in labels]
    return {"episodes": episodes, "margins": [float(g.margin) for g in labels],
            "rules": [g.rule for g in labels], "label": majority(episodes),
            "counts": dict(Counter(episodes)), "format": FORMAT}


def relabel_record(env_id: str, record: dict[str, Any]) -> dict[str, Any]:
    """A seed's gait record (:func:`label_seed`'s result, as eval.json stores it) with its
    labels recomputed from its stored episode ``features`` by today's rules
    (:func:`label_features`): how a revised rule set relabels a finished run without its
    policy."""
    labels = [label_features(env_id, f) for f in record["features"]]
    return {**record, **_label_fields(labels)}


# ----------------------------------------------------------------------------- CLI


def count_table(env_id: str, per_seed: dict[str, str]) -> str:
    """Text table: per label of the task, the number of seeds and which ones."""
    lines = [f"{'label':<10} {'seeds':>5}  which"]
    for lab in labels_of(env_id):
        which = [s for s, v in per_seed.items() if v == lab]
        lines.append(f"{lab:<10} {len(which):>5}  {' '.join(which)}")
    return "\n".join(lines)


def label_run(run_dir: str | Path, episodes: int = 10,
              seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Label the seeds of a finished run and write them into its ``eval.json``.

    Episode ``j`` of seed ``s`` starts from ``derive_seed(s, 4, j)`` (the run's test
    episodes). Each seed's :func:`label_seed` result goes to
    ``eval["seeds"][str(s)]["gait"]``; the file is replaced atomically. A seed whose
    training diverged (eval.json's ``diverged``) gets no label.

    Returns:
        The updated eval dict.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise invalid("run_dir", str(run_dir), "an existing kspin.deep run directory")
    cfg = read_config(run_dir)
    task_of(cfg.env_id)
    if not (run_dir / POLICY).exists():
        raise invalid("run_dir", str(run_dir), f"a finished run directory with {POLICY} "
                      "(this one has none: the run has not finished)")
    if not (run_dir / EVAL).exists():
        raise invalid("run_dir", str(run_dir), f"a finished run directory with {EVAL}")
    if int(episodes) < 1:
        raise invalid("episodes", episodes, "a positive int")
    chosen = list(cfg.seeds) if seeds is None else [int(s) for s in seeds]
    for s in chosen:
        if s not in cfg.seeds:
            raise invalid("seeds", s, f"seeds of the run {list(cfg.seeds)}")
    torch.set_num_threads(1)
    ev = json.loads((run_dir / EVAL).read_text())
    max_steps = cfg.resolved_max_episode_steps()
    for s in chosen:
        if "diverged" in ev.get("seeds", {}).get(str(s), {}):
            if seeds is not None:  # asked for by name: say why there is no label
                raise invalid("seeds", s, "seeds that finished (this one diverged: "
                              "eval.json records it)")
            continue  # no gait for a seed whose training diverged
        policy = load_policy(run_dir, s)
        resets = [derive_seed(s, STREAM_EVAL, j) for j in range(int(episodes))]
        gait = label_seed(cfg.env_id, policy, resets, cfg.env_kwargs, max_steps)
        ev.setdefault("seeds", {}).setdefault(str(s), {})["gait"] = gait
    atomic_write_json(run_dir / EVAL, ev)
    return ev


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m kspin.deep.gaits RUN_DIR [--episodes N] [--seeds ...]``; exit status 2
    with one line ``error: ...`` on bad input."""
    p = argparse.ArgumentParser(
        prog="python -m kspin.deep.gaits",
        description="Label the gait (policy type, paper Table 2) of each seed of a finished "
                    "kspin.deep run from its saved policies; writes eval.json's "
                    "seeds.<seed>.gait and prints the count per label.")
    p.add_argument("run_dir", help="a finished run directory (config.json, policy.pt, "
                                   "eval.json)")
    p.add_argument("--episodes", type=int, default=10,
                   help="test episodes per seed (episode j from derive_seed(seed, 4, j)); "
                        "default 10")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="only these seeds of the run (default: all)")
    args = p.parse_args(argv)
    try:
        ev = label_run(args.run_dir, args.episodes, args.seeds)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    env_id = ev.get("env_id") or _env_of(args.run_dir)
    per_seed = {s: v["gait"]["label"] for s, v in ev["seeds"].items() if "gait" in v}
    print(f"{env_id}: {args.run_dir} ({args.episodes} episodes per seed)")
    for s, v in ev["seeds"].items():
        if "gait" in v:
            g = v["gait"]
            agree = g["counts"][g["label"]] if g["label"] in g["counts"] else 0
            print(f"  seed {s}: {g['label']} ({agree}/{len(g['episodes'])} episodes; "
                  f"median margin {float(np.median(g['margins'])):+.2f})")
    print(count_table(env_id, per_seed))
    return 0


def _env_of(run_dir: str) -> str:
    return read_config(Path(run_dir)).env_id


if __name__ == "__main__":
    sys.exit(main())
