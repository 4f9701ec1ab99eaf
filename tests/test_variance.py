"""Appendix E's variance claim: estimators, exact means, bootstrap (kspin/exact/variance.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kspin.exact import TabularMDP, grad_hamiltonian, random_mdp, softmax_policy
from kspin.exact.variance import (
    Rollouts,
    _all_windows,
    _d2_windows,
    bootstrap_variance_ratio,
    bootstrap_variance_ratios,
    estimate_gradients,
    reinforce_paper_expectation,
    sample_rollouts,
    variance_study,
    variance_verdict,
)


@pytest.fixture(scope="module")
def small():
    mdp = random_mdp(5, 3, 0.9, np.random.default_rng(7), n_terminal=1)
    theta = np.random.default_rng(8).normal(size=(5, 3))
    return mdp, theta


def _score(pi, s, a):
    g = np.zeros_like(pi)
    g[s] = -pi[s]
    g[s, a] += 1.0
    return g


def _naive(ro: Rollouts, i: int, pi, gamma, K):
    """Per-trajectory terms of the estimators by explicit loops (the reference)."""
    T = ro.horizon
    r = ro.rewards[i]
    L = int(ro.lengths[i])
    std = np.zeros_like(pi)
    lit = np.zeros_like(pi)
    for t in range(L):
        g = _score(pi, ro.states[i, t], ro.actions[i, t])
        G_std = sum(gamma ** (tp - t) * r[tp] for tp in range(t, T))
        std += gamma**t * G_std * g
        G_lit = sum(gamma ** (tp - t - 1) * r[tp] for tp in range(t + 1, T))
        lit += G_lit * g / T
    # eq. (17) on the first window, literally: sum_k gamma^k r_k sum_{j<=k} score_j
    h = np.zeros_like(pi)
    for k in range(K):
        if k >= L:
            break
        cum = sum(_score(pi, ro.states[i, j], ro.actions[i, j]) for j in range(k + 1))
        h -= gamma**k * r[k] * cum
    return std, lit, h


# ---------------------------------------------------------------------------------------
# sampling
# ---------------------------------------------------------------------------------------


def test_sampling_distribution_and_terminals(small):
    mdp, theta = small
    pi = softmax_policy(theta)
    n = 40_000
    ro = sample_rollouts(mdp, pi, n, 6, np.random.default_rng(1))
    assert ro.states.shape == ro.actions.shape == ro.rewards.shape == ro.alive.shape == (n, 6)
    # s_0 ~ d0, a_0 ~ pi(s_0)
    f0 = np.bincount(ro.states[:, 0], minlength=mdp.n_states) / n
    assert np.max(np.abs(f0 - mdp.d0)) < 4 * math.sqrt(0.25 / n)
    s, a = 0, 1
    mask = (ro.states[:, 0] == s) & ro.alive[:, 0]
    fa = np.bincount(ro.actions[mask, 0], minlength=mdp.n_actions) / mask.sum()
    assert np.max(np.abs(fa - pi[s])) < 4 * math.sqrt(0.25 / mask.sum())
    # s_1 | (s_0, a_0) ~ P
    m2 = mask & (ro.actions[:, 0] == a)
    f1 = np.bincount(ro.states[m2, 1], minlength=mdp.n_states) / m2.sum()
    assert np.max(np.abs(f1 - mdp.P[s, a])) < 4 * math.sqrt(0.25 / m2.sum())
    # after a terminal state: no steps, no reward; alive is monotone
    term = mdp.terminal[ro.states]
    assert np.all(ro.alive == ~term)
    assert np.all(ro.rewards[~ro.alive] == 0.0)
    assert np.all(np.diff(ro.alive.astype(int), axis=1) <= 0)


def test_sampling_uses_R_sas_and_is_deterministic():
    # two states: 0 -> {0, 1} with rewards depending on s'; 1 terminal
    P = np.zeros((2, 1, 2))
    P[0, 0] = [0.5, 0.5]
    P[1, 0, 1] = 1.0
    R = np.zeros((2, 1, 2))
    R[0, 0] = [0.0, 1.0]
    mdp = TabularMDP(P, R, np.array([1.0, 0.0]), 0.9)
    pi = np.ones((2, 1))
    ro = sample_rollouts(mdp, pi, 1000, 30, np.random.default_rng(0))
    # reward 1 exactly on the step that enters the terminal state
    assert np.all(ro.rewards.sum(axis=1) == (ro.lengths < 30))
    ro2 = sample_rollouts(mdp, pi, 1000, 30, np.random.default_rng(0))
    assert np.array_equal(ro.states, ro2.states) and np.array_equal(ro.rewards, ro2.rewards)


# ---------------------------------------------------------------------------------------
# estimators: vectorised == naive loops, means == exact gradients
# ---------------------------------------------------------------------------------------


def test_vectorised_estimators_match_naive_loops(small):
    mdp, theta = small
    pi = softmax_policy(theta)
    T, K, N = 12, 4, 3
    rng = np.random.default_rng(5)
    est = estimate_gradients(mdp, theta, K, 4, N, T, np.random.default_rng(5), chunk=4)
    ro = sample_rollouts(mdp, pi, 4 * N, T, rng)  # same draws as the first chunk
    for rep in range(4):
        parts = [_naive(ro, rep * N + i, pi, mdp.gamma, K) for i in range(N)]
        std = sum(p[0] for p in parts) / N
        lit = sum(p[1] for p in parts) / N
        h = sum(p[2] for p in parts) / N
        np.testing.assert_allclose(est["reinforce"][rep], std.ravel(), atol=1e-12)
        np.testing.assert_allclose(est["reinforce_paper"][rep], lit.ravel(), atol=1e-12)
        np.testing.assert_allclose(est["h_first"][rep], h.ravel(), atol=1e-12)


@pytest.fixture(scope="module")
def small_estimates(small):
    mdp, theta = small
    T, K = 25, 5
    est = estimate_gradients(mdp, theta, K, 3000, 4, T, np.random.default_rng(11))
    return mdp, theta, T, K, est


def _assert_unbiased(X, exact):
    err = np.linalg.norm(X.mean(axis=0) - exact.ravel())
    noise = math.sqrt(np.sum(np.var(X, axis=0, ddof=1)) / X.shape[0])
    assert err < 3.0 * noise, (err, noise)


def test_means_converge_to_the_exact_gradients(small_estimates):
    mdp, theta, T, K, est = small_estimates
    _assert_unbiased(est["reinforce"], -grad_hamiltonian(mdp, theta, T))  # grad J_T
    _assert_unbiased(est["reinforce_paper"], reinforce_paper_expectation(mdp, theta, T))
    _assert_unbiased(est["h_first"], grad_hamiltonian(mdp, theta, K))  # Theorem 1


def test_reinforce_paper_expectation_small_cases(small):
    mdp, theta = small
    pi = softmax_policy(theta)
    # T = 1: G_0 sums over an empty range
    assert np.all(reinforce_paper_expectation(mdp, theta, 1) == 0.0)
    # T = 2: (1/2) E[r_1 score(mu_0)] = (1/2) sum_s d0(s) pi(s,b) (U(s,b) - pi.U(s))
    r_pi = np.sum(pi * mdp.R, axis=1)
    U = mdp.P @ r_pi
    U[mdp.terminal] = 0.0
    want = 0.5 * mdp.d0[:, None] * pi * (U - np.sum(pi * U, axis=1, keepdims=True))
    np.testing.assert_allclose(reinforce_paper_expectation(mdp, theta, 2), want, atol=1e-14)


# ---------------------------------------------------------------------------------------
# same samples: H = -J, variance grows by (1 + lam)^2
# ---------------------------------------------------------------------------------------


def test_same_sample_identity_K_equals_T(small):
    mdp, theta = small
    T = 20
    est = estimate_gradients(mdp, theta, T, 500, 3, T, np.random.default_rng(2))
    # eq. (17) on whole trajectories is exactly minus REINFORCE, sample by sample
    np.testing.assert_allclose(est["h_first"], -est["reinforce"], atol=1e-12)
    np.testing.assert_allclose(est["h_same"], -est["reinforce"], atol=1e-12)
    lam = 0.125
    r, lo, hi = bootstrap_variance_ratio(
        est["reinforce"] - lam * est["h_first"], est["reinforce"], np.random.default_rng(0)
    )
    assert r == pytest.approx((1 + lam) ** 2, rel=1e-10)
    assert lo == pytest.approx((1 + lam) ** 2, rel=1e-8)
    assert hi == pytest.approx((1 + lam) ** 2, rel=1e-8)


def test_same_sample_ratio_near_one_plus_lam_squared(small_estimates):
    # K < T: eq. (17) on the first K steps is minus REINFORCE truncated at K; when most of
    # the gradient comes from early steps the ratio is close to (1 + lam)^2.
    mdp, theta, T, K, est = small_estimates
    lam = 0.5
    r, lo, hi = bootstrap_variance_ratio(
        est["reinforce"] - lam * est["h_first"], est["reinforce"], np.random.default_rng(0)
    )
    assert 1.0 < lo and r < (1 + lam) ** 2 * 1.05
    assert r > 1 + 0.5 * ((1 + lam) ** 2 - 1)


def test_d2_windows_are_independent_so_variance_adds(small_estimates):
    mdp, theta, T, K, est = small_estimates
    lam = 1.0
    b, h = est["reinforce"], est["h_d2"]
    r, lo, hi = bootstrap_variance_ratio(b - lam * h, b, np.random.default_rng(1))
    vb = np.sum(np.var(b, axis=0, ddof=1))
    vh = np.sum(np.var(h, axis=0, ddof=1))
    predicted = 1 + lam**2 * vh / vb  # Cov = 0 in expectation: separate rollouts
    assert lo <= predicted <= hi
    assert lo > 1.0


# ---------------------------------------------------------------------------------------
# windows and the D2 buffer
# ---------------------------------------------------------------------------------------


def _toy_rollouts():
    # traj 0: length 6, rewards 0..5; traj 1: length 2 (< K); traj 2: length 8
    T = 8
    alive = np.zeros((3, T), dtype=bool)
    alive[0, :6] = True
    alive[1, :2] = True
    alive[2, :] = True
    rewards = np.zeros((3, T))
    rewards[0, :6] = np.arange(6.0)
    rewards[1, :2] = [1.0, 1.0]
    rewards[2, :] = [0, 0, 0, 0, 0, 0, 0, 5.0]
    z = np.zeros((3, T), dtype=np.int64)
    return Rollouts(z, z.copy(), rewards, alive)


def test_all_windows_counts():
    ro = _toy_rollouts()
    traj, start = _all_windows(ro, 3)
    assert np.bincount(traj).tolist() == [4, 1, 6]  # L-K+1, or 1 window if L < K
    assert start[traj == 0].tolist() == [0, 1, 2, 3]
    assert np.all(start + 3 <= np.array([6, 3, 8])[traj])  # never past the episode (or K)


def test_d2_keeps_top_80_percent_per_trajectory():
    ro = _toy_rollouts()
    traj, start = _d2_windows(ro, 3, np.random.default_rng(0))
    kept0 = sorted(start[traj == 0].tolist())
    # traj 0 windows rewards 3, 6, 9, 12: keep ceil(0.8 * 4) = 4 -> all; traj 2: 6 windows,
    # keep 5, the dropped one has reward 0 (ties at 0 broken at random); traj 1: its 1 window
    assert kept0 == [0, 1, 2, 3]
    assert (traj == 1).sum() == 1
    s2 = start[traj == 2]
    assert len(s2) == 5 and 5 in s2.tolist()  # the window [5, 8) holds the reward 5
    # ranking: with 10 windows of distinct rewards, the 2 worst are dropped
    T = 12
    alive = np.ones((1, T), dtype=bool)
    rewards = np.arange(T, dtype=float)[None, :]
    z = np.zeros((1, T), dtype=np.int64)
    traj, start = _d2_windows(Rollouts(z, z.copy(), rewards, alive), 3, np.random.default_rng(0))
    assert sorted(start.tolist()) == list(range(2, 10))


# ---------------------------------------------------------------------------------------
# bootstrap on known cases
# ---------------------------------------------------------------------------------------


def test_bootstrap_known_ratio_exact():
    Y = np.random.default_rng(0).normal(size=(400, 3))
    r, lo, hi = bootstrap_variance_ratio(2.0 * Y, Y, np.random.default_rng(1), n_boot=200)
    assert r == pytest.approx(4.0) and lo == pytest.approx(4.0) and hi == pytest.approx(4.0)


def test_bootstrap_coverage_independent_normals():
    # X ~ N(0, 4 I), Y ~ N(0, I) independent: true ratio 4; the 95% interval should cover it
    hits = 0
    n_trials = 60
    for seed in range(n_trials):
        rng = np.random.default_rng(seed)
        X = 2.0 * rng.normal(size=(300, 2))
        Y = rng.normal(size=(300, 2))
        r, lo, hi = bootstrap_variance_ratio(X, Y, np.random.default_rng(1000 + seed), n_boot=300)
        assert lo < r < hi
        hits += lo <= 4.0 <= hi
    assert 0.85 * n_trials <= hits <= n_trials


def test_bootstrap_ratios_shared_resamples():
    rng = np.random.default_rng(3)
    Y = rng.normal(size=(200, 4))
    out = bootstrap_variance_ratios(Y, {"a": 3 * Y, "b": rng.normal(size=(200, 4))}, rng)
    assert out["a"][0] == pytest.approx(9.0) and out["a"][1] == pytest.approx(9.0)
    assert out["b"][1] < out["b"][0] < out["b"][2]


# ---------------------------------------------------------------------------------------
# the study: determinism, JSON, quick flag, verdicts
# ---------------------------------------------------------------------------------------


def test_variance_study_deterministic_json_quick(small):
    mdp, theta = small
    kw = dict(lam=0.125, K=4, n_rep=1500, batch_size=3, horizon=15, quick=True)
    a = variance_study(mdp, theta, rng=np.random.default_rng(4), **kw)
    b = variance_study(mdp, theta, rng=np.random.default_rng(4), **kw)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["config"]["n_rep"] == 1000 and a["config"]["n_boot"] == 300
    names = {
        f"{x}-lam*{h}"
        for x in ("reinforce", "reinforce_paper")
        for h in ("h_first", "h_same", "h_d2")
    }
    assert set(a["ratios"]) == names
    for v in a["ratios"].values():
        assert v["lo"] <= v["ratio"] <= v["hi"]
    v = variance_verdict(a)
    assert v["reinforce-lam*h_first"] == "does not hold"
    assert v["claim"] == "does not hold"


def test_verdict_logic():
    def study(intervals, h_var=1.0):
        return {
            "estimators": {h: {"total_variance": h_var} for h in ("h_first", "h_same", "h_d2")},
            "ratios": {
                f"reinforce-lam*{h}": {"ratio": (lo + hi) / 2, "lo": lo, "hi": hi}
                for h, (lo, hi) in zip(("h_first", "h_same", "h_d2"), intervals, strict=True)
            },
        }

    v = variance_verdict(study([(0.5, 0.9), (0.6, 0.8), (0.1, 0.2)]))
    assert v["claim"] == "holds"
    v = variance_verdict(study([(0.5, 0.9), (1.1, 1.2), (0.9, 1.1)]))
    assert v["reinforce-lam*h_same"] == "does not hold"
    assert v["reinforce-lam*h_d2"] == "inconclusive"
    assert v["claim"] == "holds only for: reinforce-lam*h_first"
    v = variance_verdict(study([(1.0, 1.0)] * 3, h_var=0.0))
    assert set(v.values()) == {"no effect", "inconclusive"}


def test_bad_inputs(small):
    mdp, theta = small
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="K: got 20, accepted: an integer <= horizon = 10"):
        variance_study(mdp, theta, 0.1, 20, 10, 2, 10, rng)
    with pytest.raises(ValueError, match="lam: got nan, accepted: a finite number"):
        variance_study(mdp, theta, float("nan"), 2, 10, 2, 10, rng)
    with pytest.raises(ValueError, match="n_rep: got 0, accepted"):
        variance_study(mdp, theta, 0.1, 2, 0, 2, 10, rng)
    with pytest.raises(ValueError, match="batch_size: got 0, accepted"):
        variance_study(mdp, theta, 0.1, 2, 10, 0, 10, rng)
    with pytest.raises(ValueError, match="rng: got 42, accepted: a numpy.random.Generator"):
        variance_study(mdp, theta, 0.1, 2, 10, 2, 10, 42)
    with pytest.raises(ValueError, match="mdp: got 'frozenlake', accepted: a "
                                         "kspin.exact.TabularMDP"):
        variance_study("frozenlake", theta, 0.1, 2, 10, 2, 10, rng)
    with pytest.raises(ValueError, match=r"theta: got shape \(2, 2\)"):
        variance_study(mdp, np.zeros((2, 2)), 0.1, 2, 10, 2, 10, rng)
    with pytest.raises(ValueError, match="horizon: got 0, accepted"):
        sample_rollouts(mdp, softmax_policy(theta), 3, 0, rng)
    with pytest.raises(ValueError, match="Y: got zero variance"):
        bootstrap_variance_ratio(np.ones((5, 2)), np.ones((5, 2)), rng)
    with pytest.raises(ValueError, match=r"X, Y: got shapes \(5, 2\), \(4, 2\), accepted: the same "
                                         r"number of rows"):
        bootstrap_variance_ratio(np.ones((5, 2)), np.ones((4, 2)), rng)
