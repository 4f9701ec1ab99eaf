"""Gradients of the K-spin Hamiltonian w.r.t. softmax logits (Theorem 1, Corollary 1).

Policies here are ``pi = softmax(theta)`` row-wise, ``theta[s, a]`` of shape (S, A); every
gradient has the shape of ``theta``. The score of the softmax is
``d log pi(s', a) / d theta[s, b] = 1[s' = s] (1[a = b] - pi(s, b))``.

Theorem 1, eq. (15)/(26)::

    grad H_K = -E[ sum_{k<K} gamma^k R(mu_k) grad log(pi(mu_0) ... pi(mu_k)) ]

Corollary 1, eq. (27): ``lim_K grad H_K = -grad J = -sum_s d(s) sum_a grad pi(s, a) Q(s, a)``
with ``d`` the unnormalised discounted occupancy. :func:`corollary1_tail_bound` bounds the
finite-K error.
"""

from __future__ import annotations

import math

import numpy as np

from .hamiltonian import (
    DEFAULT_MAX_PATHS,
    check_path_budget,
    densities,
    policy_product,
)
from .hamiltonian import hamiltonian as _hamiltonian
from .mdp import TabularMDP, check_positive_int, invalid, softmax_policy, validate_logits
from .values import occupancy, q_value

__all__ = ["grad_hamiltonian", "policy_gradient", "corollary1_tail_bound", "GRAD_METHODS"]

GRAD_METHODS = ("autodiff", "score", "score_enumerate", "fd")


def _autodiff(mdp: TabularMDP, theta: np.ndarray, K: int) -> np.ndarray:
    import torch  # imported here: the rest of kspin.exact does not need it

    th = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    pi = torch.softmax(th, dim=1)
    P = torch.tensor(mdp.P, dtype=torch.float64)
    R = torch.tensor(mdp.R, dtype=torch.float64)
    x = torch.tensor(mdp.d0, dtype=torch.float64)[:, None] * pi
    H = torch.zeros((), dtype=torch.float64)
    for k in range(K):
        H = H - mdp.gamma**k * torch.sum(x * R)
        x = torch.einsum("sa,sat->t", x, P)[:, None] * pi
    H.backward()
    return th.grad.numpy().copy()


def _score_dp(mdp: TabularMDP, theta: np.ndarray, K: int) -> np.ndarray:
    """Theorem 1's expectation, exactly, with the sums over ``j <= k`` reordered.

    ``E[sum_k gamma^k R_k sum_{j<=k} g(mu_j)] = sum_{j<K} gamma^j E[g(mu_j) Q^{(K-j)}(mu_j)]``
    with ``Q^{(n)}`` the n-step truncated action value. For the softmax score this is
    ``sum_j gamma^j d_j(s) pi(s, b) (Q^{(K-j)}(s, b) - V^{(K-j)}(s))`` where
    ``d_j(s) = Pr(s_j = s)``.
    """
    pi = softmax_policy(theta)
    # Q^{(n)} for n = 1..K (backward), d_j for j = 0..K-1 (forward)
    Qn = [mdp.R.copy()]
    for _ in range(K - 1):
        Vn = np.sum(pi * Qn[-1], axis=1)
        Qn.append(mdp.R + mdp.gamma * (mdp.P @ Vn))
    d = mdp.d0.copy()
    out = np.zeros_like(theta)
    g = 1.0
    for j in range(K):
        Q = Qn[K - j - 1]
        V = np.sum(pi * Q, axis=1)
        out += g * d[:, None] * pi * (Q - V[:, None])
        d = np.einsum("s,sa,sat->t", d, pi, mdp.P)
        g *= mdp.gamma
    return -out


def _score_enumerate(mdp: TabularMDP, theta: np.ndarray, K: int, max_paths: int) -> np.ndarray:
    """Theorem 1's expectation as the literal sum over every path of length ``k + 1 <= K``.

    Each path's weight ``L[mu_0..mu_k] pi(mu_0)..pi(mu_k)`` multiplies the score sum
    ``sum_{j<=k} grad log pi(mu_j)``; the score of ``mu_j`` only depends on ``(s_j, a_j)``, so
    the weights are summed over the other axes before the score is applied.
    """
    check_path_budget(mdp, K, max_paths, "grad_hamiltonian(method='score_enumerate')",
                      "method='score'")
    pi = softmax_policy(theta)
    out = np.zeros_like(theta)
    for k in range(K):
        W = densities(mdp, k, max_paths=max_paths) * policy_product(pi, k)
        axes = tuple(range(W.ndim))
        for j in range(k + 1):
            M = W.sum(axis=tuple(a for a in axes if a not in (2 * j, 2 * j + 1)))
            out += M - pi * M.sum(axis=1, keepdims=True)
    return -out


def _finite_difference(mdp: TabularMDP, theta: np.ndarray, K: int, h: float) -> np.ndarray:
    out = np.zeros_like(theta)
    for idx in np.ndindex(theta.shape):
        tp, tm = theta.copy(), theta.copy()
        tp[idx] += h
        tm[idx] -= h
        out[idx] = (
            _hamiltonian(mdp, softmax_policy(tp), K) - _hamiltonian(mdp, softmax_policy(tm), K)
        ) / (2 * h)
    return out


def grad_hamiltonian(
    mdp: TabularMDP,
    theta: np.ndarray,
    K: int,
    method: str = "score",
    *,
    fd_step: float = 1e-5,
    max_paths: int = DEFAULT_MAX_PATHS,
) -> np.ndarray:
    """``grad_theta H_K(softmax(theta))``, shape (S, A).

    Methods
    -------
    ``"autodiff"``
        torch float64 reverse mode through the forward recursion of ``H_K``.
    ``"score"``
        Theorem 1's right-hand side, eq. (26), computed exactly (not sampled), in
        ``O(K S^2 A)`` after reordering ``sum_{k<K} sum_{j<=k}`` into ``sum_j sum_{k>=j}``.
    ``"score_enumerate"``
        The same expectation as a literal sum over all paths (refuses past ``max_paths``).
    ``"fd"``
        Central differences of ``hamiltonian(method="dp")`` with step ``fd_step``.
    """
    theta = validate_logits(mdp, theta)
    K = check_positive_int("K", K)
    if method == "autodiff":
        return _autodiff(mdp, theta, K)
    if method == "score":
        return _score_dp(mdp, theta, K)
    if method == "score_enumerate":
        return _score_enumerate(mdp, theta, K, max_paths)
    if method == "fd":
        if not fd_step > 0:
            raise invalid("fd_step", fd_step, "a number > 0")
        return _finite_difference(mdp, theta, K, fd_step)
    raise invalid("method", method, f"one of {GRAD_METHODS}")


def policy_gradient(mdp: TabularMDP, theta: np.ndarray) -> np.ndarray:
    """``grad_theta J`` by the policy-gradient theorem (Corollary 1's right side, eq. (27)/(50)).

    ``dJ/dtheta[s, b] = d(s) pi(s, b) (Q(s, b) - V(s))`` with ``d`` the unnormalised discounted
    occupancy (:func:`kspin.exact.occupancy`) and ``J = d0 . V``. Terminal states contribute
    nothing (``Q = V = 0`` there). For ``gamma = 1`` a non-terminal state visited infinitely
    often makes the gradient undefined: ``ValueError`` naming it.
    """
    theta = validate_logits(mdp, theta)
    pi = softmax_policy(theta)
    d = occupancy(mdp, pi)
    Q = q_value(mdp, pi)
    V = np.sum(pi * Q, axis=1)
    live = ~mdp.terminal & (d > 0)
    bad = live & ~(np.isfinite(d) & np.all(np.isfinite(Q), axis=1))
    if np.any(bad):
        raise invalid("gamma", got=f"1 with non-terminal states {np.flatnonzero(bad).tolist()} "
                                  "visited infinitely often or of infinite value (the policy "
                                  "gradient is undefined)",
                      accepted="gamma < 1, or a policy under which every visited state is "
                               "visited finitely often with a finite value")
    out = np.zeros_like(theta)
    out[live] = d[live, None] * pi[live] * (Q[live] - V[live, None])
    return out


def corollary1_tail_bound(mdp: TabularMDP, K: int) -> float:
    """A bound on ``||grad H_K + grad J||_1`` for softmax logits (``gamma < 1``).

    ``grad H_K + grad J = grad (H_K - H_inf) = sum_{k>=K} gamma^k E[R_k sum_{j<=k} g(mu_j)]``
    (Theorem 1 applied to the tail), and the softmax score has ``||g(s, a)||_1 =
    2 (1 - pi(s, a)) <= 2``, so::

        ||grad H_K + grad J||_1 <= 2 R_max sum_{k>=K} (k + 1) gamma^k
                                 = 2 R_max gamma^K [(K + 1)/(1 - gamma) + gamma/(1 - gamma)^2]

    It decays like ``K gamma^K``. ``R_max = max |R[s, a]|``.
    """
    K = check_positive_int("K", K)
    g = mdp.gamma
    if g >= 1.0:
        return math.inf
    return 2.0 * mdp.r_max * g**K * ((K + 1) / (1 - g) + g / (1 - g) ** 2)
