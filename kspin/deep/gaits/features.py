"""The physical quantities of a recorded episode, per task: what the gait rules read.

:data:`FEATURES` maps each task (``Hopper``, ``Walker2d``, ``HalfCheetah``, ``Ant``,
``Humanoid``, ``Swimmer``) to the function ``Trace -> {name: float}`` of its features
(units in the names: ``_m``, ``_m_s``, ``_rad``, ``_s``; ``*_fraction`` of the recorded
states; 0/1 flags such as ``fell``, ``survived``).

Conventions (all tasks): forward is world ``+x`` (the direction the reward pays for);
``forward_velocity_m_s`` is the root's net x displacement over the episode divided by its
duration (m/s); ``pitch`` of the planar robots (Hopper, Walker2d, HalfCheetah) is the
``rooty`` hinge angle ``qpos[2]`` in rad, positive = torso top / nose rotated forward-down
(checked against the body frame: at ``+0.3`` rad the HalfCheetah's head is lower than its
torso, the Hopper's torso leans towards ``+x``); "upside down" = the torso's body z-axis
points below the horizon.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from kspin.deep.gaits.trace import Trace

__all__ = ["FEATURES"]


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



FEATURES: dict[str, Callable[[Trace], dict[str, float]]] = {
    "Hopper": lambda t: _planar("Hopper", t),
    "Walker2d": _features_walker,
    "HalfCheetah": _features_halfcheetah,
    "Ant": _features_ant,
    "Humanoid": _features_humanoid,
    "Swimmer": _features_swimmer,
}
"""Per task, the function that reduces a :class:`~kspin.deep.gaits.trace.Trace` of that task
to its features ``{name: float}`` (the module docstring's conventions)."""
