"""FrozenLake as a :class:`~kspin.exact.mdp.TabularMDP`, read from Gymnasium's own table.

Gymnasium's ``FrozenLake-v1`` stores its dynamics as ``env.unwrapped.P[s][a]``, a list of
``(probability, next_state, reward, terminated)``; the tabular model is built from that
list, not retyped, so it is the environment's model by construction (a test also samples
the environment and compares). Holes and the goal are absorbing with zero reward there, so
they are this MDP's terminal states. Gymnasium's time limit (100 steps for 4x4, 200 for
8x8) is not part of the MDP: the model is the infinite-horizon one.

With ``gamma = 1`` the value of the start state is the probability of ever reaching the goal,
so ``-hamiltonian_limit(frozenlake(gamma=1), pi)`` is the success probability of ``pi``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .mdp import TabularMDP, invalid

__all__ = ["frozenlake", "frozenlake_table"]

ACTION_LABELS = ("left", "down", "right", "up")


def frozenlake_table(env: gym.Env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P[s, a, s'], R[s, a, s'], d0[s])`` from a Gymnasium toy-text env's ``P`` table."""
    u = env.unwrapped
    nS, nA = int(u.observation_space.n), int(u.action_space.n)
    P = np.zeros((nS, nA, nS))
    Rw = np.zeros((nS, nA, nS))
    for s in range(nS):
        for a in range(nA):
            for prob, s2, r, _terminated in u.P[s][a]:
                P[s, a, s2] += prob
                Rw[s, a, s2] += prob * r
    with np.errstate(invalid="ignore", divide="ignore"):
        R = np.where(P > 0, Rw / np.where(P > 0, P, 1.0), 0.0)
    return P, R, np.asarray(u.initial_state_distrib, dtype=np.float64)


def frozenlake(
    map_name: str = "8x8",
    is_slippery: bool = True,
    gamma: float = 1.0,
    desc: list[str] | None = None,
) -> TabularMDP:
    """FrozenLake-v1 (``map_name`` "4x4" or "8x8", or a custom ``desc``) as a TabularMDP.

    Reward 1 on entering the goal, 0 otherwise; terminal states are the holes and the goal.
    ``gamma = 1`` (default) makes ``V(start)`` the success probability.
    """
    if desc is None and map_name not in ("4x4", "8x8"):
        raise invalid("map_name", map_name, "'4x4' or '8x8' (or pass desc)")
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=bool(is_slippery), desc=desc)
    try:
        P, R, d0 = frozenlake_table(env)
        grid = [bytes(row).decode() for row in env.unwrapped.desc]
    finally:
        env.close()
    flat = "".join(grid)
    terminal = np.array([ch in "HG" for ch in flat])
    labels = tuple(f"{i // len(grid[0])},{i % len(grid[0])}:{ch}" for i, ch in enumerate(flat))
    return TabularMDP(
        P, R, d0, gamma, terminal=terminal,
        name=f"FrozenLake-{map_name if desc is None else 'custom'}"
             f"{'-slippery' if is_slippery else ''}",
        state_labels=labels, action_labels=ACTION_LABELS,
        info={"desc": grid, "is_slippery": bool(is_slippery)},
    )
