"""Theorem 1 (score == autodiff == finite differences) and Corollary 1 (K -> infinity)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import small_mdps
from kspin.exact import (
    corollary1_tail_bound,
    frozenlake,
    grad_hamiltonian,
    hamiltonian_limit,
    path_count,
    policy_gradient,
    random_mdp,
    softmax_policy,
)


def _theta(mdp, seed, scale=1.5):
    return np.random.default_rng(seed).normal(scale=scale, size=(mdp.n_states, mdp.n_actions))


@given(small_mdps(), st.integers(1, 6), st.integers(0, 10**6))
def test_theorem1_score_equals_autodiff_equals_fd(mdp, K, seed):
    theta = _theta(mdp, seed)
    auto = grad_hamiltonian(mdp, theta, K, method="autodiff")
    score = grad_hamiltonian(mdp, theta, K, method="score")
    fd = grad_hamiltonian(mdp, theta, K, method="fd")
    scale = max(1.0, np.abs(auto).max())
    assert np.abs(score - auto).max() <= 1e-10 * scale
    assert np.abs(fd - auto).max() <= 1e-6 * scale
    if path_count(mdp, K) <= 200_000:
        enum = grad_hamiltonian(mdp, theta, K, method="score_enumerate")
        assert np.abs(enum - auto).max() <= 1e-10 * scale


def test_theorem1_on_frozenlake():
    m = frozenlake("4x4", gamma=0.95)
    theta = _theta(m, 7)
    for K in (1, 3, 6, 30):
        a = grad_hamiltonian(m, theta, K, method="autodiff")
        s = grad_hamiltonian(m, theta, K, method="score")
        assert np.allclose(a, s, atol=1e-13)
    f = grad_hamiltonian(m, theta, 6, method="fd")
    assert np.allclose(f, a if K == 6 else grad_hamiltonian(m, theta, 6, "autodiff"), atol=1e-8)


def test_policy_gradient_matches_finite_differences_of_J():
    m = random_mdp(4, 3, 0.9, np.random.default_rng(11), n_terminal=1)
    theta = _theta(m, 2)
    g = policy_gradient(m, theta)
    h = 1e-6
    fd = np.zeros_like(theta)
    for idx in np.ndindex(theta.shape):
        tp, tm = theta.copy(), theta.copy()
        tp[idx] += h
        tm[idx] -= h
        fd[idx] = (-hamiltonian_limit(m, softmax_policy(tp))
                   + hamiltonian_limit(m, softmax_policy(tm))) / (2 * h)
    assert np.allclose(g, fd, atol=1e-7)


@given(small_mdps(gammas=(0.3, 0.7, 0.9)), st.integers(0, 10**6))
def test_corollary1_error_shrinks_and_obeys_the_tail_bound(mdp, seed):
    theta = _theta(mdp, seed)
    pg = policy_gradient(mdp, theta)
    Ks = [1, 2, 4, 8, 16, 32, 64, 128]
    errs = [np.abs(grad_hamiltonian(mdp, theta, K) + pg).sum() for K in Ks]
    bounds = [corollary1_tail_bound(mdp, K) for K in Ks]
    for e, b in zip(errs, bounds, strict=True):
        assert e <= b + 1e-10
    # the bound -> 0 like K gamma^K, so the error does too
    assert errs[-1] <= 1e-10 + bounds[-1]
    assert bounds[-1] < 1e-3 * bounds[0] or mdp.r_max == 0


def test_corollary1_rate_on_frozenlake():
    """The measured error decays geometrically with K, at rate <= gamma per step."""
    m = frozenlake("8x8", gamma=0.9)
    theta = _theta(m, 3, scale=0.5)
    pg = policy_gradient(m, theta)
    Ks = np.array([20, 40, 80, 160])
    errs = np.array([np.abs(grad_hamiltonian(m, theta, int(K)) + pg).sum() for K in Ks])
    assert np.all(np.diff(errs) < 0)
    rate = (errs[-1] / errs[-2]) ** (1 / (Ks[-1] - Ks[-2]))
    assert rate <= 0.9 + 1e-3
    assert all(e <= corollary1_tail_bound(m, int(K)) for e, K in zip(errs, Ks, strict=True))


def test_gamma1_corollary1_on_frozenlake():
    """gamma = 1 with absorbing terminals: grad H_K -> -grad(success probability)."""
    m = frozenlake("4x4", gamma=1.0)
    theta = _theta(m, 5, scale=0.3)
    pg = policy_gradient(m, theta)
    e1 = np.abs(grad_hamiltonian(m, theta, 50) + pg).sum()
    e2 = np.abs(grad_hamiltonian(m, theta, 3000) + pg).sum()
    assert e2 < 1e-10 < e1


def test_gamma1_policy_gradient_undefined_when_never_terminating():
    from kspin.exact import shortest_path

    m = shortest_path(gamma=1.0, c=1.0)  # staying pays 1 per step
    theta = np.array([[0.0, 0.0], [3.0, -3.0]])  # mostly stay, but terminates w.p. 1
    g = policy_gradient(m, theta)
    assert np.all(np.isfinite(g))
    p_go = softmax_policy(theta)[1, 1]
    # V(1) = (1 - p) / p * 1 + 1 (stays pay c = 1, the final go pays b = 1)
    assert -hamiltonian_limit(m, softmax_policy(theta)) == pytest.approx(1 / p_go, rel=1e-12)
    sure_stay = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert hamiltonian_limit(m, sure_stay) == -np.inf
    with pytest.raises(ValueError, match=r"gamma: got 1 with non-terminal states \[1\] visited "
                                         r"infinitely"):
        policy_gradient(m, np.array([[0.0, 0.0], [800.0, 0.0]]))  # exp(-800) == 0.0
    extreme = np.array([[0.0, 0.0], [50.0, -50.0]])  # leaves w.p. 4e-44: not representable
    with pytest.raises(ValueError, match=r"gamma: got 1 with transient states \[1\] that this "
                                         r"policy leaves"):
        policy_gradient(m, extreme)
    with pytest.raises(ValueError, match=r"theta: got shape \(2, 3\), accepted: shape \(S, A\)"):
        policy_gradient(m, np.zeros((2, 3)))


def _builtins():
    from kspin.exact import blackmailer, gridworld, optimal_stopping, shortest_path

    return [shortest_path(0.9), shortest_path(1.0), blackmailer(0.9, demands=[0.1, 0.5, 1.0]),
            optimal_stopping(0.9, n_radii=2, n_angles=3), frozenlake("4x4", gamma=0.9),
            gridworld(gamma=0.9, slip=0.2)]


@pytest.mark.parametrize("mdp", _builtins(), ids=lambda m: f"{m.name}-g{m.gamma:g}")
def test_theorem1_and_three_ways_on_the_builtins(mdp):
    from kspin.exact import hamiltonian

    theta = _theta(mdp, 0)
    pi = softmax_policy(theta)
    for K in (1, 2, 3, 5):
        if path_count(mdp, K) <= 300_000:
            assert hamiltonian(mdp, pi, K, "enumerate") == pytest.approx(
                hamiltonian(mdp, pi, K, "dp"), rel=1e-12, abs=1e-12)
        auto = grad_hamiltonian(mdp, theta, K, method="autodiff")
        assert np.allclose(grad_hamiltonian(mdp, theta, K, method="score"), auto, atol=1e-10)
    if mdp.n_states * mdp.n_actions <= 64:
        assert np.allclose(grad_hamiltonian(mdp, theta, 4, method="fd"), auto if K == 4 else
                           grad_hamiltonian(mdp, theta, 4, method="autodiff"), atol=1e-6)
