"""Exact policy evaluation: ``V^pi``, ``Q^pi`` and the discounted state occupancy.

Shapes follow :mod:`kspin.exact.mdp`: ``P[s, a, s']``, ``R[s, a]``, ``pi[s, a]``.

For ``gamma < 1`` everything is one linear solve, ``V = (I - gamma P_pi)^{-1} r_pi``.

For ``gamma = 1`` (the paper's Fig. 1 examples, FrozenLake's success probability) the
undiscounted sum ``V(s) = sum_k E[R(mu_k) | s_0 = s]`` is classified by the recurrent classes
of the chain ``P_pi``:

* terminal states (absorbing, zero reward) contribute nothing;
* a closed class of non-terminal states with average reward ``g != 0`` makes the sum
  diverge: ``V = sign(g) * inf`` there and on every state that reaches it;
* a closed class with ``g = 0`` gives a finite limit when the class is aperiodic (the
  fundamental-matrix solution ``(I - P_C + 1 p^T)^{-1} r_C``) or when its rewards are all zero;
  a periodic class with non-zero rewards makes the partial sums oscillate: undefined;
* a state that reaches classes of opposite infinite signs is undefined.

Undefined states are ``nan`` in :func:`undiscounted_value`; the public functions raise a
``ValueError`` naming them.
"""

from __future__ import annotations

from math import gcd

import numpy as np
from scipy.sparse.csgraph import connected_components

from .mdp import TabularMDP, invalid, validate_policy

__all__ = [
    "policy_matrix",
    "value",
    "q_value",
    "occupancy",
    "undiscounted_value",
    "recurrent_classes",
]

_ZERO_TOL = 1e-12


def policy_matrix(mdp: TabularMDP, pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P_pi[s, s'] = sum_a pi[s, a] P[s, a, s']`` (S, S) and ``r_pi[s] = sum_a pi R`` (S,)."""
    return np.einsum("sa,sat->st", pi, mdp.P), np.einsum("sa,sa->s", pi, mdp.R)


def recurrent_classes(P_pi: np.ndarray) -> list[np.ndarray]:
    """The closed communicating classes of the chain ``P_pi`` (sorted state-index arrays)."""
    adj = P_pi > 0
    n, labels = connected_components(adj, directed=True, connection="strong")
    out = []
    for c in range(n):
        members = np.flatnonzero(labels == c)
        leaves = adj[np.ix_(members, np.setdiff1d(np.arange(len(P_pi)), members))].any()
        if not leaves:
            out.append(members)
    return out


def _period(adj: np.ndarray) -> int:
    """Period of an irreducible chain given by its boolean adjacency (BFS level gcd)."""
    n = len(adj)
    level = -np.ones(n, dtype=np.int64)
    level[0] = 0
    frontier = [0]
    g = 0
    while frontier:
        nxt = []
        for u in frontier:
            for v in np.flatnonzero(adj[u]):
                if level[v] < 0:
                    level[v] = level[u] + 1
                    nxt.append(int(v))
                else:
                    g = gcd(g, int(level[u] + 1 - level[v]))
        frontier = nxt
    return g if g > 0 else 1


def _partial_sums_converge(P_c: np.ndarray, r_c: np.ndarray, scale: float) -> bool:
    """Zero-gain class: do the partial sums of ``P_c^k r_c`` converge?

    Aperiodic: always (``P_c^k -> 1 p^T`` geometrically). Periodic with period ``d``: only if
    ``P_c^k r_c -> 0``, checked on ``d`` consecutive powers far out.
    """
    d = _period(P_c > 0)
    if d == 1:
        return True
    n = 4096 - 4096 % d
    x = np.linalg.matrix_power(P_c, n) @ r_c
    for _ in range(d):
        if np.max(np.abs(x)) > 1e-9 * scale:
            return False
        x = P_c @ x
    return True


def _transient_solve(P_TT: np.ndarray, b: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(I - P_TT)^{-1} b`` on transient states, with a clear error when it is singular in
    floating point (a policy that leaves a set of states with probability ~ 1e-16 or less)."""
    M = np.eye(len(T)) - P_TT
    try:
        x = np.linalg.solve(M, b)
    except np.linalg.LinAlgError:
        x = None
    if x is None or not np.all(np.isfinite(x)) or np.linalg.cond(M) > 1e14:
        raise invalid("gamma", got=f"1 with transient states {T.tolist()} that this policy "
                                  "leaves with a probability below floating-point resolution "
                                  "(their expected visits are not representable)",
                      accepted="gamma < 1, or a less extreme policy")
    return x


def _stationary(P_c: np.ndarray) -> np.ndarray:
    n = len(P_c)
    M = np.vstack([P_c.T - np.eye(n), np.ones((1, n))])
    rhs = np.zeros(n + 1)
    rhs[-1] = 1.0
    p, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    return p


def undiscounted_value(
    P_pi: np.ndarray, r_pi: np.ndarray, terminal: np.ndarray
) -> tuple[np.ndarray, dict[str, list[int]]]:
    """``V(s) = lim_K sum_{k<K} (P_pi^k r_pi)(s)`` with its divergence classified (gamma = 1).

    Returns ``(V, why)`` where ``V`` holds finite values, ``+-inf`` (divergent sum) or ``nan``
    (no limit), and ``why`` maps a reason to the states it concerns:
    ``"oscillating"`` (periodic zero-gain class with non-zero rewards) and
    ``"opposite_infinities"`` (reaches both a +inf and a -inf class).
    """
    S = len(P_pi)
    V = np.zeros(S)
    why: dict[str, list[int]] = {}
    in_class = np.zeros(S, dtype=bool)
    scale = max(1.0, float(np.max(np.abs(r_pi))))
    for C in recurrent_classes(P_pi):
        in_class[C] = True
        if np.all(terminal[C]):
            continue
        P_c = P_pi[np.ix_(C, C)]
        r_c = r_pi[C]
        if np.all(np.abs(r_c) <= _ZERO_TOL * scale):
            continue
        p = _stationary(P_c)
        g = float(p @ r_c)
        if abs(g) > 1e-10 * scale:
            V[C] = np.sign(g) * np.inf
        elif _partial_sums_converge(P_c, r_c, scale):
            Z = np.linalg.inv(np.eye(len(C)) - P_c + np.outer(np.ones(len(C)), p))
            V[C] = Z @ r_c
        else:
            V[C] = np.nan
            why.setdefault("oscillating", []).extend(C.tolist())
    T = np.flatnonzero(~in_class)
    if len(T):
        R_idx = np.flatnonzero(in_class)
        P_TT = P_pi[np.ix_(T, T)]
        P_TR = P_pi[np.ix_(T, R_idx)]
        adj_T = P_TT > 0
        hits = P_TR > 0
        VR = V[R_idx]

        def reaches(kind: np.ndarray) -> np.ndarray:
            mark = hits[:, kind].any(axis=1)
            while True:
                new = mark | (adj_T & mark[None, :]).any(axis=1)
                if np.array_equal(new, mark):
                    return mark
                mark = new

        pos, neg, nan = reaches(np.isposinf(VR)), reaches(np.isneginf(VR)), reaches(np.isnan(VR))
        finite_R = np.where(np.isfinite(VR), VR, 0.0)
        VT = _transient_solve(P_TT, r_pi[T] + P_TR @ finite_R, T)
        VT = np.where(pos, np.inf, VT)
        VT = np.where(neg, -np.inf, VT)
        both = pos & neg
        if np.any(both):
            why.setdefault("opposite_infinities", []).extend(T[both].tolist())
        VT = np.where(both | nan, np.nan, VT)
        if np.any(nan & ~both):
            why.setdefault("oscillating", []).extend(T[nan & ~both].tolist())
        V[T] = VT
    return V, why


def check_defined(why: dict[str, list[int]], states: set[int] | None = None) -> None:
    """Raise if any state (of ``states``, default all) is undefined; name the whole classes."""
    if states is not None and not any(set(ss) & states for ss in why.values()):
        return
    parts = []
    for reason, ss in why.items():
        ss = sorted(set(ss))
        if reason == "oscillating":
            parts.append(f"states {ss}: the undiscounted partial sums oscillate (a periodic "
                         "recurrent class with zero average but non-zero rewards)")
        else:
            parts.append(f"states {ss}: they reach recurrent classes whose sums diverge to "
                         "+inf and to -inf (inf - inf)")
    if parts:
        raise invalid("gamma", got="1 with a policy whose value is undefined for "
                                  + "; ".join(parts),
                      accepted="gamma < 1, or a policy under which every value is defined")


def value(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """``V^pi[s]``, shape (S,): eq. (1) averaged over ``a ~ pi``.

    ``gamma < 1``: ``(I - gamma P_pi)^{-1} r_pi``. ``gamma = 1``: see the module docstring
    (``+-inf`` where the sum diverges, ``ValueError`` naming the states where it is undefined).
    """
    pi = validate_policy(mdp, pi)
    P_pi, r_pi = policy_matrix(mdp, pi)
    if mdp.gamma < 1.0:
        return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi, r_pi)
    V, why = undiscounted_value(P_pi, r_pi, mdp.terminal)
    check_defined(why)
    return V


def expect_next(P: np.ndarray, V: np.ndarray) -> np.ndarray:
    """``sum_s' P[s, a, s'] V[s']`` where a zero probability times ``inf`` counts as 0."""
    if np.all(np.isfinite(V)):
        return P @ V
    with np.errstate(invalid="ignore"):
        return np.where(P > 0, P * V, 0.0).sum(axis=-1)


def q_value(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """``Q^pi[s, a] = R[s, a] + gamma sum_s' P[s, a, s'] V^pi[s']``, eq. (3), shape (S, A)."""
    V = value(mdp, pi)
    return mdp.R + mdp.gamma * expect_next(mdp.P, V)


def occupancy(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Unnormalised discounted state occupancy ``d[s] = sum_k gamma^k Pr(s_k = s)``, shape (S,).

    ``d = d0^T (I - gamma P_pi)^{-1}``; it sums to ``1 / (1 - gamma)``. This is the ``d`` of
    Corollary 1, eq. (27), before the normalisation of step (h) of its proof. For
    ``gamma = 1`` it is the expected number of visits: finite on transient states, ``inf``
    on recurrent states reached with positive probability (terminal states included).
    """
    pi = validate_policy(mdp, pi)
    P_pi, _ = policy_matrix(mdp, pi)
    S = mdp.n_states
    if mdp.gamma < 1.0:
        return np.linalg.solve((np.eye(S) - mdp.gamma * P_pi).T, mdp.d0)
    in_class = np.zeros(S, dtype=bool)
    for C in recurrent_classes(P_pi):
        in_class[C] = True
    T = np.flatnonzero(~in_class)
    d = np.zeros(S)
    if len(T):
        d[T] = _transient_solve(P_pi[np.ix_(T, T)].T, mdp.d0[T], T)
    # mass entering recurrent states: from d0 directly or from transient visits
    inflow = mdp.d0.copy()
    if len(T):
        inflow = inflow + d[T] @ P_pi[T]
    rec = np.flatnonzero(in_class)
    # a recurrent state is visited infinitely often iff its class receives mass
    for C in recurrent_classes(P_pi):
        if inflow[C].sum() > 0:
            d[C] = np.inf
    d[rec[~np.isinf(d[rec])]] = 0.0
    return d
