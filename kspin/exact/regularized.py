"""Section 3.3's H-regularised Bellman iteration, exactly as written, under stated readings.

The paper (Sec. 3.3, and App. A for ``gamma < 1``) adds "the energy measured by (7) onto
each state" inside Bellman's optimality equation::

    V(s) <- max_a { R(s, a) + gamma sum_s' P(s, a, s') (V(s') + lam H(s')) },   H(terminal) = 0

e.g. ``V(1) = max{V(1) + lam H(1), b}`` for the shortest path, and claims that the greedy
policy then drives to the terminal state "independent of the initial value V_0(1)".

The paper does not say whose policy ``H(s')`` belongs to. ``H`` here is always the
project's per-state Hamiltonian of eq. (7), :func:`kspin.exact.state_hamiltonian`:
``H_K^pi(s) = - sum_{k<K} gamma^k (P_pi^k r_pi)(s)`` (``K=None``: the limit ``-V^pi(s)``,
with the ``gamma = 1`` semantics of :func:`kspin.exact.value`, so it can be ``+-inf``). The
readings offered (argument ``h``):

``"greedy"`` (default)
    ``H = H_K^{pi_n}`` with ``pi_n`` the greedy policy of the previous step, recomputed every
    iteration: ``pi_0`` is greedy for the plain ``Q`` of ``V_0``, ``pi_{n+1}`` greedy for the
    regularised ``Q`` of step ``n``. Ties are not broken by index: ``pi_n`` is uniform over
    the greedy set (:func:`kspin.exact.bellman.greedy_sets`).
``"fixed"``
    ``H = H_K^{pi_H}`` of one policy ``pi_H`` given by the caller, the same every iteration.
``"min"``
    ``H(s) = min_pi H_K^pi(s) = -V*_K(s)``, the lowest energy any policy reaches from ``s``
    (K-step optimal value by K backward Bellman steps from 0; ``K=None`` needs
    ``gamma < 1`` and uses the optimal value ``V*``).
``"given"``
    ``H`` is an array the caller supplies, e.g. the paper's own values (``H(1) = -inf``),
    to reproduce its argument with its numbers.

``-inf`` entries of ``H`` are handled as the paper's text does: ``V(s') + lam H(s') = -inf``
removes an action from the max (a probability-0 successor contributes 0, never
``0 * inf``). If every action of a state is ``-inf``, or some ``+inf``, the iteration cannot
continue and reports it (``converged=False``), never junk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bellman import (
    TIE_TOL,
    FixedPointSet,
    bellman_q,
    check_values,
    greedy_mask,
    group_limits,
    start_values,
    value_iteration,
)
from .hamiltonian import state_hamiltonian
from .mdp import TabularMDP, check_positive_int, invalid, validate_policy
from .values import expect_next, value

__all__ = [
    "H_READINGS",
    "RegularizedResult",
    "regularized_q",
    "regularized_value_iteration",
    "regularized_fixed_points",
    "optimal_state_hamiltonian",
]

H_READINGS = ("greedy", "fixed", "min", "given")


def optimal_state_hamiltonian(mdp: TabularMDP, K: int | None) -> np.ndarray:
    """``min_pi H_K^pi(s) = -V*_K(s)``, shape (S,): K backward Bellman steps from ``V = 0``.

    ``K=None``: ``-V*`` by value iteration (``gamma < 1`` only: at ``gamma = 1`` the
    undiscounted optimal value is not in general the limit of value iteration from 0).
    """
    if K is None:
        if mdp.gamma >= 1.0:
            raise invalid("K", None, f"a finite K for the 'min' reading at gamma = {mdp.gamma:g} "
                                     "(K=None needs gamma < 1)")
        res = value_iteration(mdp, 0.0, tol=1e-13, max_iter=1_000_000)
        return -res.V
    K = check_positive_int("K", K)
    V = np.zeros(mdp.n_states)
    for _ in range(K):
        V = np.where(mdp.terminal, 0.0, bellman_q(mdp, V).max(axis=1))
    return -V


def regularized_q(mdp: TabularMDP, V: np.ndarray, H: np.ndarray, lam: float) -> np.ndarray:
    """``Q_lam[s, a] = R[s, a] + gamma sum_s' P[s, a, s'] (V(s') + lam H(s'))``, shape (S, A).

    Terminal successors count with ``V = H = 0``. ``H`` may hold ``+-inf``; a probability-0
    successor contributes 0.
    """
    W = np.where(mdp.terminal, 0.0, V + lam * np.where(mdp.terminal, 0.0, H))
    return mdp.R + mdp.gamma * expect_next(mdp.P, W)


@dataclass(frozen=True)
class RegularizedResult:
    """What :func:`regularized_value_iteration` found.

    ``V``: the limit if ``converged`` (else the last iterate), shape (S,); ``greedy``: the
    greedy action sets of the regularised ``Q`` at ``V`` (ties kept); ``policy``: uniform
    over them, shape (S, A); ``H``: the H vector used in the last step, shape (S,);
    ``true_value``: ``d0 . V^policy`` in the unregularised MDP (what the chosen policy really
    earns; ``nan`` where undefined); ``n_iter``, ``converged``, ``message``; ``history``:
    iterates ``(n_iter + 1, S)`` if recorded.
    """

    V: np.ndarray
    greedy: tuple[tuple[int, ...], ...]
    policy: np.ndarray
    H: np.ndarray
    true_value: float
    n_iter: int
    converged: bool
    message: str
    history: np.ndarray | None = None


def _check_lam(lam: object) -> float:
    try:
        lam = float(lam)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise invalid("lam", lam, "a finite number >= 0") from None
    if not (np.isfinite(lam) and lam >= 0):
        raise invalid("lam", lam, "a finite number >= 0")
    return lam


def _mask_policy(mask: np.ndarray) -> np.ndarray:
    """Uniform over the greedy set of each state, shape (S, A)."""
    return mask / mask.sum(axis=1, keepdims=True)


def _h_of(mdp: TabularMDP, pi: np.ndarray, K: int | None) -> tuple[np.ndarray | None, str]:
    try:
        return state_hamiltonian(mdp, pi, K), ""
    except ValueError as exc:
        return None, f"H of the greedy policy is undefined: {exc}"


def regularized_value_iteration(
    mdp: TabularMDP,
    lam: float,
    K: int | None,
    V0: object = 0.0,
    *,
    h: str = "greedy",
    pi_H: np.ndarray | None = None,
    H_given: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 20_000,
    tie_tol: float = TIE_TOL,
    record: bool = False,
) -> RegularizedResult:
    """Iterate Sec. 3.3's ``V(s) <- max_a {R + gamma sum_s' P (V + lam H)}`` from ``V0``.

    Parameters
    ----------
    lam : float >= 0
        The weight ``lambda`` of the H-term (the paper's default is ``2^-3``).
    K : int >= 1 or None
        Truncation of ``H_K`` (eq. (7)); ``None`` is the paper's ``K -> infinity``.
    h : {"greedy", "fixed", "min", "given"}
        Whose ``H`` (module docstring). ``"fixed"`` needs ``pi_H`` (S, A); ``"given"`` needs
        ``H_given`` (S,) (``-inf`` allowed).
    tol, max_iter : stop when ``max|V_{n+1} - V_n| <= tol`` and the greedy sets did not
        change; give up after ``max_iter`` steps (``converged=False``; with the ``"greedy"``
        reading the map is discontinuous and can cycle, the message then counts the
        distinct greedy profiles of the last 100 steps).

    Returns
    -------
    RegularizedResult
    """
    lam = _check_lam(lam)
    if K is not None:
        K = check_positive_int("K", K)
    if h not in H_READINGS:
        raise invalid("h", h, f"one of {H_READINGS}")
    if not tol > 0:
        raise invalid("tol", tol, "a number > 0")
    max_iter = check_positive_int("max_iter", max_iter)
    S = mdp.n_states
    H_const: np.ndarray | None = None
    if h == "fixed":
        if pi_H is None:
            raise invalid("pi_H", None, "a policy of shape (S, A) for the 'fixed' reading")
        H_const = state_hamiltonian(mdp, validate_policy(mdp, pi_H, "pi_H"), K)
    elif h == "min":
        H_const = optimal_state_hamiltonian(mdp, K)
    elif h == "given":
        if H_given is None:
            raise invalid("H_given", None, "an array of shape (S,) for the 'given' reading")
        H_const = np.asarray(H_given, dtype=np.float64)
        if H_const.shape != (S,):
            raise invalid("H_given", got=f"shape {H_const.shape}",
                          accepted=f"shape (S,) = ({S},) without NaN")
        if np.any(np.isnan(H_const)):
            raise invalid("H_given", got="NaN entries", accepted=f"shape (S,) = ({S},) without NaN")
    V = np.where(mdp.terminal, 0.0, check_values(mdp, V0, "V0"))
    mask = greedy_mask(bellman_q(mdp, V), tie_tol)
    hist = [V.copy()] if record else None
    recent: list[bytes] = []
    past: list[np.ndarray] = []
    cache: dict[bytes, np.ndarray] = {}
    converged, message, n, delta = False, "", 0, float("nan")
    H = np.zeros(S)
    live = ~mdp.terminal
    for n in range(1, max_iter + 1):
        key = mask.tobytes()
        if H_const is None:
            if key not in cache:
                Hn, why = _h_of(mdp, _mask_policy(mask), K)
                if Hn is None:
                    message = why
                    break
                cache[key] = Hn
            H = cache[key]
        else:
            H = H_const
        Q = regularized_q(mdp, V, H, lam)
        best = Q.max(axis=1)
        if not np.all(np.isfinite(best[live])):
            bad = np.flatnonzero(live & ~np.isfinite(best)).tolist()
            message = (f"stopped: the regularised max is infinite at states {bad} after {n} "
                       f"iterations (H = {H[np.isinf(H)].tolist()} there or downstream)")
            break
        V_new = np.where(mdp.terminal, 0.0, best)
        new_mask = greedy_mask(Q, tie_tol)
        delta = float(np.max(np.abs(V_new - V)))
        same = bool(np.array_equal(new_mask, mask))
        V, mask = V_new, new_mask
        key = mask.tobytes()
        if hist is not None:
            hist.append(V.copy())
        if np.max(np.abs(V)) > 1e300:
            message = f"diverged: |V| exceeded 1e300 after {n} iterations"
            break
        if delta <= tol and same:
            converged = True
            message = f"converged: max change {delta:.3g} <= tol after {n} iterations"
            break
        period = None
        if past:
            back = np.asarray(past[-1:-21:-1])  # V_{n-1}, V_{n-2}, ...
            close = np.flatnonzero(np.max(np.abs(back - V), axis=1) <= tol) + 1
            period = next((int(q) for q in close if q >= 2 and recent[-q] == key), None)
        if period is not None:
            message = (f"not converged: the iteration cycles with period {period} after {n} "
                       f"iterations through {len(set(recent[-period:]))} greedy profiles")
            break
        recent.append(key)
        past.append(V.copy())
        if len(recent) > 100:
            recent.pop(0)
            past.pop(0)
    else:
        message = (f"not converged: max_iter = {max_iter} reached, last max change "
                   f"{delta:.3g}; {len(set(recent))} distinct greedy profiles in the last "
                   f"{len(recent)} steps")
    sets = tuple(tuple(int(a) for a in np.flatnonzero(row)) for row in mask)
    pi = _mask_policy(mask)
    try:
        tv = float(mdp.d0 @ value(mdp, pi))
    except ValueError:
        tv = float("nan")
    return RegularizedResult(
        V=V, greedy=sets, policy=pi, H=np.asarray(H, dtype=np.float64).copy(), true_value=tv,
        n_iter=n, converged=converged, message=message,
        history=np.array(hist) if hist is not None else None,
    )


def regularized_fixed_points(
    mdp: TabularMDP,
    lam: float,
    K: int | None,
    V0_grid: object,
    *,
    dist_tol: float = 1e-6,
    **kwargs: object,
) -> FixedPointSet:
    """:func:`regularized_value_iteration` from every start of ``V0_grid``, limits grouped.

    ``V0_grid`` as in :func:`kspin.exact.bellman.fixed_points`; ``kwargs`` go to
    :func:`regularized_value_iteration` (``h``, ``pi_H``, ``H_given``, ``tol``, ...). The
    greedy sets of each point are those of the regularised ``Q``.
    """
    limits: list[np.ndarray | None] = []
    greedy: list[tuple[tuple[int, ...], ...] | None] = []
    msgs: list[str] = []
    for V0 in start_values(mdp, V0_grid):
        res = regularized_value_iteration(mdp, lam, K, V0, **kwargs)  # type: ignore[arg-type]
        msgs.append(res.message)
        limits.append(res.V if res.converged else None)
        greedy.append(res.greedy if res.converged else None)
    return group_limits(limits, greedy, msgs, mdp.terminal, dist_tol)
