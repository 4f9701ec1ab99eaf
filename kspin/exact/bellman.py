"""Bellman's optimality operator and value iteration (paper Sec. 2.1, eq. (4)).

``(T V)(s) = max_a { R[s, a] + gamma sum_s' P[s, a, s'] V(s') }`` on non-terminal states;
terminal states are held at ``V = 0`` (the paper's ``V(0) = 0``), which is what makes the
undiscounted problems of Fig. 1 well posed at the terminal state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mdp import TabularMDP

__all__ = ["bellman_optimality", "greedy_policy", "value_iteration", "ValueIterationResult"]


def _check_V(mdp: TabularMDP, V: object, name: str = "V") -> np.ndarray:
    arr = np.asarray(V, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(mdp.n_states, float(arr))
    if arr.shape != (mdp.n_states,):
        raise ValueError(f"{name}: must be a number or have shape (S,) = ({mdp.n_states},), "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: every entry must be finite")
    return arr


def _q_of(mdp: TabularMDP, V: np.ndarray) -> np.ndarray:
    return mdp.R + mdp.gamma * (mdp.P @ V)


def greedy_policy(Q: np.ndarray, atol: float = 1e-12) -> np.ndarray:
    """Deterministic greedy policy ``pi[s, a]`` (one-hot) of ``Q[s, a]``; ties: lowest index."""
    best = Q.max(axis=1, keepdims=True)
    idx = np.argmax(Q >= best - atol * np.maximum(1.0, np.abs(best)), axis=1)
    pi = np.zeros_like(Q)
    pi[np.arange(len(Q)), idx] = 1.0
    return pi


def bellman_optimality(mdp: TabularMDP, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One application of eq. (4): ``(T V, greedy policy of V)``; shapes (S,), (S, A)."""
    V = _check_V(mdp, V)
    Q = _q_of(mdp, np.where(mdp.terminal, 0.0, V))
    TV = np.where(mdp.terminal, 0.0, Q.max(axis=1))
    return TV, greedy_policy(Q)


@dataclass(frozen=True)
class ValueIterationResult:
    """What :func:`value_iteration` found.

    ``V``: the limit if ``converged``, else the last iterate (then ``message`` says why);
    ``policy``: greedy (one-hot) policy of ``V``; ``actions``: its action per state;
    ``n_iter``: iterations run; ``history``: iterates ``(n_iter + 1, S)`` if recorded.
    """

    V: np.ndarray
    policy: np.ndarray
    actions: np.ndarray
    n_iter: int
    converged: bool
    message: str
    history: np.ndarray | None = None


def value_iteration(
    mdp: TabularMDP,
    V0: object = 0.0,
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    record: bool = False,
) -> ValueIterationResult:
    """Iterate ``V <- T V`` from ``V0`` until ``max|V_{n+1} - V_n| <= tol``.

    Works for ``gamma = 1`` too (terminal states held at 0). A run that hits ``max_iter``, or
    whose iterates blow up, returns ``converged=False`` with the reason in ``message``; its
    ``V`` is the last iterate, not a fixed point.
    """
    V = _check_V(mdp, V0, "V0")
    if not tol > 0:
        raise ValueError(f"tol: must be > 0, got {tol}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter: must be an integer >= 1, got {max_iter!r}")
    V = np.where(mdp.terminal, 0.0, V)
    hist = [V.copy()] if record else None
    converged, message, n = False, "", 0
    for n in range(1, max_iter + 1):
        V_new, _ = bellman_optimality(mdp, V)
        delta = float(np.max(np.abs(V_new - V)))
        V = V_new
        if hist is not None:
            hist.append(V.copy())
        if not np.all(np.isfinite(V)) or np.max(np.abs(V)) > 1e300:
            message = f"diverged: |V| exceeded 1e300 after {n} iterations"
            break
        if delta <= tol:
            converged, message = True, f"converged: max change {delta:.3g} <= tol after {n} iterations"
            break
    else:
        message = f"not converged: max_iter = {max_iter} reached, last max change {delta:.3g}"
    pi = greedy_policy(_q_of(mdp, np.where(np.isfinite(V), V, 0.0)))
    return ValueIterationResult(
        V=V, policy=pi, actions=np.argmax(pi, axis=1), n_iter=n, converged=converged,
        message=message, history=np.array(hist) if hist is not None else None,
    )
