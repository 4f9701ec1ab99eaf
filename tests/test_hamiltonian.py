"""The Hamiltonian three ways: literal enumeration == DP == closed-form limit."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import small_mdps
from kspin.exact import (
    densities,
    frozenlake,
    hamiltonian,
    hamiltonian_limit,
    horizon_for,
    path_count,
    random_mdp,
    softmax_policy,
    state_hamiltonian,
    truncation_bound,
    value,
)


def _pi(mdp, seed):
    return softmax_policy(np.random.default_rng(seed).normal(scale=2, size=(mdp.n_states,
                                                                             mdp.n_actions)))


@given(small_mdps(), st.integers(1, 5), st.integers(0, 10**6))
def test_enumerate_equals_dp(mdp, K, seed):
    pi = _pi(mdp, seed)
    if path_count(mdp, K) > 300_000:
        K = 3
    e = hamiltonian(mdp, pi, K, method="enumerate")
    d = hamiltonian(mdp, pi, K, method="dp")
    assert abs(e - d) <= 1e-12 * max(1.0, abs(d))


def test_densities_literal_path_values():
    """Each entry of L is eq. (6) for its path, checked against a per-path Python product."""
    mdp = random_mdp(3, 2, 0.8, np.random.default_rng(3))
    for k in range(3):
        L = densities(mdp, k)
        assert L.shape == (3, 2) * (k + 1)
        for path in itertools.product(range(3), range(2), repeat=k + 1):
            s = path[0::2]
            a = path[1::2]
            want = mdp.gamma**k * mdp.R[s[k], a[k]] * mdp.d0[s[0]]
            for l in range(k):
                want *= mdp.P[s[l], a[l], s[l + 1]]
            assert L[path] == pytest.approx(want, rel=1e-14, abs=1e-300)


@given(small_mdps(gammas=(0.3, 0.7, 0.9, 0.95)), st.integers(0, 10**6))
def test_dp_converges_to_limit_within_truncation_bound(mdp, seed):
    pi = _pi(mdp, seed)
    lim = hamiltonian_limit(mdp, pi)
    assert lim == pytest.approx(-mdp.d0 @ value(mdp, pi), rel=1e-12, abs=1e-12)
    for K in (1, 2, 5, 10, 40, 200):
        err = abs(hamiltonian(mdp, pi, K) - lim)
        assert err <= truncation_bound(mdp, K) + 1e-10


@given(small_mdps(), st.integers(0, 10**6), st.integers(1, 6))
def test_state_hamiltonian_averages_to_hamiltonian(mdp, seed, K):
    pi = _pi(mdp, seed)
    assert mdp.d0 @ state_hamiltonian(mdp, pi, K) == pytest.approx(
        hamiltonian(mdp, pi, K), rel=1e-12, abs=1e-12)


def test_hamiltonian_is_minus_objective_on_frozenlake():
    m = frozenlake("8x8", gamma=0.95)
    pi = _pi(m, 0)
    assert hamiltonian_limit(m, pi) == pytest.approx(-m.d0 @ value(m, pi), rel=1e-12)
    assert hamiltonian(m, pi, 2000) == pytest.approx(hamiltonian_limit(m, pi), rel=1e-10)


def test_truncation_bound_and_horizon():
    m = frozenlake("4x4", gamma=0.9)
    assert m.r_max == pytest.approx(1 / 3)  # slippery: the goal is hit w.p. 1/3 at best
    assert truncation_bound(m, 10) == pytest.approx(0.9**10 * m.r_max / 0.1)
    K = horizon_for(m, 1e-3)
    assert K == math.ceil(math.log(1e-3) / math.log(0.9)) == 66
    assert 0.9**K <= 1e-3 < 0.9 ** (K - 1)
    Ka = horizon_for(m, 1e-3, absolute=True)
    assert truncation_bound(m, Ka) <= 1e-3 < truncation_bound(m, Ka - 1)
    assert truncation_bound(m.with_gamma(1.0), 10) == math.inf


def test_truncation_bound_is_tight_for_constant_reward():
    """With R = R_max everywhere the tail equals the bound: the bound cannot be improved."""
    rng = np.random.default_rng(0)
    m = random_mdp(3, 2, 0.8, rng)
    from kspin.exact import TabularMDP
    m = TabularMDP(m.P, np.ones((3, 2)), m.d0, 0.8)
    pi = _pi(m, 1)
    for K in (1, 4, 9):
        assert hamiltonian(m, pi, K) - hamiltonian_limit(m, pi) == pytest.approx(
            truncation_bound(m, K), rel=1e-12)


# ---------------------------------------------------------------- gamma = 1 semantics

def test_frozenlake_success_probability_is_minus_limit():
    """gamma = 1: -H = probability of reaching the goal; checked against a simulation."""
    m = frozenlake("4x4", gamma=1.0)
    pi = np.full((16, 4), 0.25)
    p = -hamiltonian_limit(m, pi)
    rng = np.random.default_rng(0)
    n, wins = 20_000, 0
    s = rng.choice(16, size=n, p=m.d0)
    alive = np.ones(n, dtype=bool)
    cdf_table = np.cumsum(m.P, axis=2)
    for _ in range(5000):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        a = rng.integers(4, size=idx.size)
        u = rng.random(idx.size)
        s[idx] = (u[:, None] > cdf_table[s[idx], a]).sum(axis=1)
        alive[idx] = ~m.terminal[s[idx]]
    assert not alive.any()
    wins = np.sum(s == 15)
    se = math.sqrt(p * (1 - p) / n)
    assert abs(wins / n - p) < 4 * se
    assert 0 < p < 1


def test_gamma1_divergent_sum_is_signed_infinity():
    from kspin.exact import blackmailer, shortest_path

    # a 1-state recurrent class paying +1 forever (non-terminal): H = -inf
    sp = shortest_path(gamma=1.0, b=1.0, c=1.0)
    stay = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert hamiltonian_limit(sp, stay) == -math.inf
    sp_neg = shortest_path(gamma=1.0, b=1.0, c=-2.0)
    assert hamiltonian_limit(sp_neg, stay) == math.inf
    assert value(sp_neg, stay)[1] == -math.inf
    # the paper's Fig. 1(a): staying pays 0, so H(stay) is 0, not -inf as Sec. 3.3 says
    assert hamiltonian_limit(shortest_path(gamma=1.0), stay) == 0.0
    # blackmailer at gamma = 1: every demand a > 0 ends the game w.p. 1 and earns 1 in total
    bm = blackmailer(gamma=1.0)
    for i in range(bm.n_actions):
        pi = np.zeros((2, bm.n_actions))
        pi[:, i] = 1.0
        assert hamiltonian_limit(bm, pi) == pytest.approx(-1.0, rel=1e-12)


def _two_cycle(r0: float, r1: float):
    """States 0, 1 swap forever (period 2) with rewards r0, r1; state 2 terminal."""
    from kspin.exact import TabularMDP

    P = np.zeros((3, 1, 3))
    P[0, 0, 1] = P[1, 0, 0] = P[2, 0, 2] = 1.0
    R = np.array([[r0], [r1], [0.0]])
    return TabularMDP(P, R, np.array([1.0, 0.0, 0.0]), 1.0)


def test_gamma1_oscillating_sum_is_an_error_naming_the_states():
    m = _two_cycle(1.0, -1.0)
    pi = np.ones((3, 1))
    with pytest.raises(ValueError, match=r"gamma: got 1 with a policy whose value is undefined for "
                                         r"states \[0, 1\].*oscillate"):
        hamiltonian_limit(m, pi)
    with pytest.raises(ValueError, match=r"gamma: got 1 .*states \[0, 1\].*accepted: gamma < 1"):
        value(m, pi)


def test_gamma1_zero_gain_aperiodic_class_has_a_finite_limit():
    from kspin.exact import TabularMDP

    # states 0,1 form an aperiodic class with zero average reward but non-zero rewards
    P = np.zeros((3, 1, 3))
    P[0, 0] = [0.5, 0.5, 0.0]
    P[1, 0] = [0.5, 0.5, 0.0]
    P[2, 0, 2] = 1.0
    R = np.array([[1.0], [-1.0], [0.0]])
    m = TabularMDP(P, R, np.array([1.0, 0.0, 0.0]), 1.0)
    pi = np.ones((3, 1))
    # partial sums: 1, then 0 forever in expectation -> limit -H = 1
    assert hamiltonian_limit(m, pi) == pytest.approx(-1.0, abs=1e-12)
    assert hamiltonian(m, pi, 50) == pytest.approx(-1.0, abs=1e-12)


def test_gamma1_opposite_infinities_is_an_error():
    from kspin.exact import TabularMDP

    # state 0 splits to +1 and -1 loops
    P = np.zeros((4, 1, 4))
    P[0, 0] = [0.0, 0.5, 0.5, 0.0]
    P[1, 0, 1] = P[2, 0, 2] = P[3, 0, 3] = 1.0
    R = np.array([[0.0], [1.0], [-1.0], [0.0]])
    m = TabularMDP(P, R, np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    with pytest.raises(ValueError, match=r"gamma: got 1 .*states \[0\].*\+inf and to -inf"):
        hamiltonian_limit(m, np.ones((4, 1)))


@given(small_mdps(gammas=(1.0,)), st.integers(0, 10**6))
def test_gamma1_limit_matches_long_dp_when_finite(mdp, seed):
    """Whenever the gamma = 1 limit is finite, a long DP run approaches it."""
    pi = _pi(mdp, seed)
    try:
        lim = hamiltonian_limit(mdp, pi)
    except ValueError:
        return
    if not math.isfinite(lim):
        # divergence is eventually linear in K, with the sign of the limit
        h1, h2 = hamiltonian(mdp, pi, 4000), hamiltonian(mdp, pi, 8000)
        assert np.sign(h2 - h1) == np.sign(lim) and abs(h2) > abs(h1)
        return
    assert hamiltonian(mdp, pi, 20_000) == pytest.approx(lim, rel=1e-6, abs=1e-6)
