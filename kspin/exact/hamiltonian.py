"""The K-spin Hamiltonian of a tabular MDP, three ways (paper Sec. 3.2, App. C).

Energy density, eq. (6)/(13)/(25), for a path of spins ``mu_l = (s_l, a_l)``::

    L[mu_0, ..., mu_k] = gamma^k R(mu_k) d0(s_0) prod_{l<k} P(s_{l+1} | mu_l)

K-spin Hamiltonian, eq. (7)/(24), truncated to K terms::

    H_K(pi) = - sum_{k<K} sum_{mu_0..mu_k} L[mu_0..mu_k] pi(mu_0) ... pi(mu_k)

* ``method="enumerate"``: the literal sum over all ``(S A)^(k+1)`` paths of every length
  ``k + 1 <= K`` (exponential; refuses past ``max_paths``).
* ``method="dp"``: the same number by the forward recursion of the state-action
  distribution ``x_0 = d0 * pi``, ``x_{k+1}(s', a') = pi(s', a') sum_{s,a} x_k(s, a) P(s, a, s')``,
  ``H_K = - sum_{k<K} gamma^k <x_k, R>`` (polynomial: ``O(S^2 A + K S^2)``; the recursion is
  carried on the state marginal ``d_k``, ``x_k = d_k * pi``).
* :func:`hamiltonian_limit`: ``K -> infinity``, ``H = -d0 . V^pi`` (one linear solve), so the
  Hamiltonian is minus the RL objective (eq. (7), first line).

Truncation: ``|H_K - H| <= gamma^K R_max / (1 - gamma)`` (:func:`truncation_bound`); the
paper's rule (end of Sec. 3.2) is ``K >= log_gamma(eps)`` (:func:`horizon_for`).
"""

from __future__ import annotations

import math

import numpy as np

from .mdp import TabularMDP, check_positive_int, invalid, validate_policy
from .values import check_defined, policy_matrix, undiscounted_value, value

__all__ = [
    "densities",
    "hamiltonian",
    "hamiltonian_limit",
    "state_hamiltonian",
    "truncation_bound",
    "horizon_for",
    "path_count",
    "DEFAULT_MAX_PATHS",
]

DEFAULT_MAX_PATHS = 5_000_000


def _check_K(K: object, name: str = "K") -> int:
    return check_positive_int(name, K)


def path_count(mdp: TabularMDP, K: int) -> int:
    """Number of paths the literal sum of eq. (7) visits: ``sum_{k<K} (S A)^(k+1)``."""
    n = mdp.n_states * mdp.n_actions
    return sum(n ** (k + 1) for k in range(K))


def check_path_budget(mdp: TabularMDP, K: int, max_paths: int, what: str, instead: str) -> None:
    """Refuse a literal path sum over more than ``max_paths`` paths, naming the count."""
    n = path_count(mdp, K)
    if n > max_paths:
        raise invalid("K", got=f"{K}, for which {what} means summing over {n:,} paths (sum "
                               f"over k < K of (S*A)^(k+1) with S*A = "
                               f"{mdp.n_states * mdp.n_actions})",
                      accepted=f"a K with at most max_paths = {max_paths:,} paths; or use "
                               f"{instead}")


def densities(mdp: TabularMDP, k: int, *, max_paths: int = DEFAULT_MAX_PATHS) -> np.ndarray:
    """The energy density tensor ``L`` of eq. (6) over all paths ``mu_0 .. mu_k``.

    Returns an array of shape ``(S, A) * (k + 1)``, i.e. ``(S, A, S, A, ..., S, A)`` with
    ``2 (k + 1)`` axes, ``L[s_0, a_0, ..., s_k, a_k]``. Note ``L`` does not depend on the
    policy (the paper's remark after eq. (13)). Refuses with a ``ValueError`` naming the
    path count when ``(S A)^(k+1) > max_paths``.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise invalid("k", k, "an integer >= 0")
    S, A = mdp.n_states, mdp.n_actions
    count = (S * A) ** (k + 1)
    if count > max_paths:
        raise invalid("k", got=f"{k}, for which densities needs all (S*A)^(k+1) = "
                               f"({S}*{A})^{k + 1} = {count:,} paths",
                      accepted=f"a k with at most max_paths = {max_paths:,} paths; or use "
                               "hamiltonian(method='dp') instead")
    T = np.broadcast_to(mdp.d0[:, None], (S, A)).copy()
    for _ in range(k):
        # T[..., s_l, a_l] * P[s_l, a_l, s_{l+1}], broadcast over a_{l+1}
        T = T[..., None, None] * np.broadcast_to(mdp.P[..., None], (S, A, S, A))
    return T * (mdp.gamma**k) * mdp.R.reshape((1,) * (2 * k) + (S, A))


def policy_product(pi: np.ndarray, k: int) -> np.ndarray:
    """The policy factor of eq. (7)'s path weight, ``pi(mu_0) pi(mu_1) ... pi(mu_k)`` for
    every path of ``k + 1`` spins, as a tensor of shape ``(S, A) * (k + 1)`` (``pi``: (S, A),
    rows summing to 1)."""
    out = pi
    for _ in range(k):
        out = out[..., None, None] * pi
    return out


def hamiltonian(
    mdp: TabularMDP,
    pi: np.ndarray,
    K: int,
    method: str = "dp",
    *,
    max_paths: int = DEFAULT_MAX_PATHS,
) -> float:
    """``H_K(pi)``, eq. (7) truncated to ``K`` terms (``k = 0 .. K-1``).

    Parameters
    ----------
    mdp : TabularMDP
    pi : array (S, A)
        A policy (validated).
    K : int >= 1
        Number of terms.
    method : {"dp", "enumerate"}
        ``"dp"``: forward state-action recursion, ``O(K S^2 A)``. ``"enumerate"``: the literal
        sum over all paths (refuses past ``max_paths`` paths, naming the count).
    """
    pi = validate_policy(mdp, pi)
    K = _check_K(K)
    if method == "dp":
        # x_k(s, a) = d_k(s) pi(s, a) with d_{k+1} = d_k P_pi, so <x_k, R> = <d_k, r_pi>:
        # the state-action recursion carried on its state marginal (O(S^2) per step).
        P_pi, r_pi = policy_matrix(mdp, pi)
        d = mdp.d0.copy()
        H = 0.0
        g = 1.0
        for _ in range(K):
            H -= g * float(d @ r_pi)
            d = d @ P_pi
            g *= mdp.gamma
        return H
    if method == "enumerate":
        check_path_budget(mdp, K, max_paths, "hamiltonian(method='enumerate')", "method='dp'")
        return -sum(
            float(np.sum(densities(mdp, k, max_paths=max_paths) * policy_product(pi, k)))
            for k in range(K)
        )
    raise invalid("method", method, "'dp' or 'enumerate'")


def state_hamiltonian(mdp: TabularMDP, pi: np.ndarray, K: int | None = None) -> np.ndarray:
    """``H_K(s)`` for every start state ``s``, shape (S,): eq. (7) with ``d0 = delta_s``.

    ``H_K(s) = - sum_{k<K} gamma^k (P_pi^k r_pi)(s)``; ``K=None`` gives the limit ``-V^pi(s)``
    (with ``gamma = 1`` semantics as in :func:`kspin.exact.value`). This is the per-state
    ``H(s)`` that Sec. 3.3 adds to each state's value.
    """
    pi = validate_policy(mdp, pi)
    if K is None:
        return -value(mdp, pi)
    K = _check_K(K)
    P_pi, r_pi = policy_matrix(mdp, pi)
    h = np.zeros(mdp.n_states)
    v = r_pi.copy()
    g = 1.0
    for _ in range(K):
        h -= g * v
        v = P_pi @ v
        g *= mdp.gamma
    return h


def hamiltonian_limit(mdp: TabularMDP, pi: np.ndarray) -> float:
    """``lim_{K->inf} H_K(pi) = -d0 . V^pi`` by one linear solve.

    ``gamma = 1`` (absorbing terminal states): where the undiscounted sum diverges (a closed
    class of non-terminal states with non-zero average reward reached from ``d0``) the
    signed infinity is returned; where it has no limit, a ``ValueError`` names the states.
    """
    pi = validate_policy(mdp, pi)
    support = mdp.d0 > 0
    if mdp.gamma < 1.0:
        V = value(mdp, pi)
    else:
        P_pi, r_pi = policy_matrix(mdp, pi)
        V, why = undiscounted_value(P_pi, r_pi, mdp.terminal)
        check_defined(why, set(np.flatnonzero(support).tolist()))
        vs = V[support]
        if np.any(np.isposinf(vs)) and np.any(np.isneginf(vs)):
            raise invalid("gamma",
                          got="1 with start states "
                              f"{np.flatnonzero(support & np.isposinf(V)).tolist()} at V = +inf "
                              f"and {np.flatnonzero(support & np.isneginf(V)).tolist()} at "
                              "V = -inf, so H is undefined (inf - inf)",
                          accepted="gamma < 1, or a policy and d0 whose start values are not "
                                   "infinite of both signs")
    return -float(np.sum(mdp.d0[support] * V[support]))


def truncation_bound(mdp: TabularMDP, K: int) -> float:
    """``|H_K - H_inf| <= sum_{k>=K} gamma^k R_max = gamma^K R_max / (1 - gamma)``.

    ``R_max = max |R[s, a]|``. For ``gamma = 1`` no finite bound holds in general: ``inf``.
    """
    K = _check_K(K)
    if mdp.gamma >= 1.0:
        return math.inf
    return mdp.gamma**K * mdp.r_max / (1.0 - mdp.gamma)


def horizon_for(mdp: TabularMDP, eps: float, *, absolute: bool = False) -> int:
    """The look-ahead ``K`` of the paper's rule ``K >= log_gamma(eps)`` (end of Sec. 3.2).

    The rule makes the relative tail ``gamma^K <= eps``, so the absolute truncation error is
    at most ``eps R_max / (1 - gamma)``. With ``absolute=True`` the returned ``K`` instead
    makes :func:`truncation_bound` ``<= eps``.
    """
    try:
        eps = float(eps)
    except (TypeError, ValueError):
        raise invalid("eps", eps, "a number") from None
    if mdp.gamma >= 1.0:
        raise invalid("gamma", mdp.gamma,
                      "gamma < 1 for horizon_for (with gamma = 1 no finite K bounds the "
                      "truncation error)")
    if absolute:
        if not eps > 0:
            raise invalid("eps", eps, "a number > 0 (an absolute error)")
        if mdp.r_max == 0.0:
            return 1
        target = eps * (1.0 - mdp.gamma) / mdp.r_max
        if target >= 1.0:
            return 1
        return max(1, math.ceil(math.log(target) / math.log(mdp.gamma) - 1e-12))
    if not 0.0 < eps < 1.0:
        raise invalid("eps", eps, "a number in (0, 1) (a relative error)")
    return max(1, math.ceil(math.log(eps) / math.log(mdp.gamma) - 1e-12))
