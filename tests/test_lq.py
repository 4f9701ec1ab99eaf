"""Theorem 2 and Corollaries 2-3 on the scalar LQ system (kspin/exact/lq.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp

from kspin.exact.lq import (
    LQSystem,
    lq_delta_coefficient,
    lq_dpg,
    lq_dq_da,
    lq_grad_hamiltonian,
    lq_grad_return,
    lq_hamiltonian,
    lq_mc_grad_hamiltonian,
    lq_measured_truncation_rate,
    lq_q_function,
    lq_return,
    lq_sample_trajectories,
    lq_second_moment,
    lq_truncation_rate,
    lq_value,
    lq_value_coefficients,
)

SYSTEMS = {
    "stable_open_loop": LQSystem(),
    "unstable_open_loop": LQSystem(A=1.3, B=0.5, q=1.0, rho=0.2, sigma_w=0.5, gamma=0.5),
    "noiseless": LQSystem(A=0.8, B=-1.2, sigma_w=0.0, delta=0.0, m0=0.0, v0=1.0, gamma=0.95),
}


def _h_by_recursion(sys: LQSystem, theta: float, K: int) -> float:
    """-sum_{k<K} gamma^k E[r_k] by iterating M_{k+1} = F^2 M_k + c (the reference)."""
    f = (sys.A + sys.B * theta) ** 2
    M, tot = sys.M0, 0.0
    for k in range(K):
        tot += sys.gamma**k * ((sys.q + sys.rho * theta**2) * M + sys.rho * sys.delta**2)
        M = f * M + sys.c
    return tot


# ---------------------------------------------------------------------------------------
# (b) closed forms against recursion, finite differences and sympy
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SYSTEMS))
@pytest.mark.parametrize("theta", [-0.9, -0.5, -0.1, 0.0, 0.1, 0.4])
@pytest.mark.parametrize("K", [0, 1, 2, 3, 7, 40, 300])
def test_hamiltonian_matches_recursion_and_fd(name, theta, K):
    sys = SYSTEMS[name]
    ref = _h_by_recursion(sys, theta, K)
    assert lq_hamiltonian(sys, theta, K) == pytest.approx(ref, rel=1e-11, abs=1e-12)
    eps = 1e-6
    fd = (lq_hamiltonian(sys, theta + eps, K) - lq_hamiltonian(sys, theta - eps, K)) / (2 * eps)
    assert lq_grad_hamiltonian(sys, theta, K) == pytest.approx(fd, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("du", [0.0, 1e-12, -1e-9, 1e-6, -1e-4, 3e-3])
@pytest.mark.parametrize("K", [5, 80, 2000])
def test_closed_forms_stable_near_unit_closed_loop(du, K):
    # F^2 = 1 + O(du): the geometric sums have removable singularities there.
    sys = LQSystem(A=0.5, B=1.0, gamma=0.97)
    theta = 0.5 + du
    ref = _h_by_recursion(sys, theta, K)
    assert lq_hamiltonian(sys, theta, K) == pytest.approx(ref, rel=1e-10)
    eps = 1e-6
    fd = (_h_by_recursion(sys, theta + eps, K) - _h_by_recursion(sys, theta - eps, K)) / (2 * eps)
    assert lq_grad_hamiltonian(sys, theta, K) == pytest.approx(fd, rel=1e-6)


def test_second_moment():
    sys = SYSTEMS["stable_open_loop"]
    f = (sys.A + sys.B * 0.2) ** 2
    M = sys.M0
    for k in range(30):
        assert lq_second_moment(sys, 0.2, k) == pytest.approx(M, rel=1e-12)
        M = f * M + sys.c


def test_sympy_finite_K_and_derivative():
    A, B, q, rho, sw, dl, M0, g, th = sp.symbols("A B q rho sigma_w delta M0 gamma theta")
    K = 5
    f = (A + B * th) ** 2
    c = B**2 * dl**2 + sw**2
    M, H = M0, 0
    for k in range(K):
        H += g**k * ((q + rho * th**2) * M + rho * dl**2)
        M = f * M + c
    dH = sp.diff(H, th)
    rng = np.random.default_rng(0)
    for _ in range(5):
        vals = dict(
            A=rng.uniform(-1.5, 1.5),
            B=rng.uniform(-1.5, 1.5),
            q=rng.uniform(0, 2),
            rho=rng.uniform(0, 2),
            sigma_w=rng.uniform(0, 1),
            delta=rng.uniform(0, 1),
            m0=rng.uniform(-1, 1),
            v0=rng.uniform(0, 1),
            gamma=rng.uniform(0.1, 0.99),
        )
        theta = rng.uniform(-1, 1)
        sys = LQSystem(**vals)
        subs = {A: sys.A, B: sys.B, q: sys.q, rho: sys.rho, sw: sys.sigma_w, dl: sys.delta}
        subs.update({M0: sys.M0, g: sys.gamma, th: theta})
        assert lq_hamiltonian(sys, theta, K) == pytest.approx(float(H.subs(subs)), rel=1e-11)
        assert lq_grad_hamiltonian(sys, theta, K) == pytest.approx(float(dH.subs(subs)), rel=1e-10)


def test_sympy_infinite_horizon_identities():
    """J, V, Q and the DPG identity dJ/dtheta = E_d[dQ/da s] (Corollary 2) symbolically."""
    A, B, q, rho, sw, dl, M0, g, th, s, a = sp.symbols("A B q rho sigma_w delta M0 gamma theta s a")
    F = A + B * th
    c = B**2 * dl**2 + sw**2
    kappa = q + rho * th**2
    P = kappa / (1 - g * F**2)
    p0 = (rho * dl**2 + g * P * c) / (1 - g)
    V = -(P * s**2 + p0)
    # Bellman: V(s) = E_eps[ r(s, a) + gamma E_w V(A s + B a + w) ], a = theta s + delta eps
    # (Gaussian moments: E eps = 0, E eps^2 = 1, same for w / sigma_w)
    eps = sp.Symbol("eps")
    a_pol = th * s + dl * eps
    rhs = -(q * s**2 + rho * a_pol**2) - g * (P * ((A * s + B * a_pol) ** 2 + sw**2) + p0)
    rhs = sp.expand(rhs)
    rhs = rhs.subs(eps**2, 1).subs(eps, 0)
    assert sp.simplify(rhs - V) == 0
    # J = E_{s0}[V(s0)], with the closed form of lq_return
    W = (M0 + c * g / (1 - g)) / (1 - g * F**2)
    J = -(kappa * W + rho * dl**2 / (1 - g))
    assert sp.simplify(J - (-(P * M0 + p0))) == 0
    # DPG with unnormalised discounted occupancy equals dJ/dtheta
    Q = -(q * s**2 + rho * a**2) - g * (P * ((A * s + B * a) ** 2 + sw**2) + p0)
    dqda_on_policy = sp.diff(Q, a).subs(a, th * s)
    dpg = sp.expand(dqda_on_policy * s).coeff(s, 2) * W  # E_d[s^2] = W
    assert sp.simplify(sp.diff(J, th) - dpg) == 0


@pytest.mark.parametrize("theta", [-0.7, -0.3, 0.1])
def test_numeric_infinite_horizon(theta):
    sys = SYSTEMS["stable_open_loop"]
    # J = -H_inf, and its derivative by finite differences
    assert lq_return(sys, theta) == pytest.approx(-lq_hamiltonian(sys, theta, math.inf))
    eps = 1e-6
    fd = (lq_return(sys, theta + eps) - lq_return(sys, theta - eps)) / (2 * eps)
    assert lq_grad_return(sys, theta) == pytest.approx(fd, rel=1e-7)
    # V(s) = J of the system started at s deterministically
    for s0 in [-1.3, 0.0, 0.7]:
        sys_s = replace(sys, m0=s0, v0=0.0)
        assert lq_value(sys, theta, s0) == pytest.approx(lq_return(sys_s, theta), rel=1e-12)
    # V(s) = E_eps Q(s, theta s + delta eps) (Q is quadratic in a: exact second-order term)
    P, _ = lq_value_coefficients(sys, theta)
    s = np.linspace(-2, 2, 7)
    q_aa = -2 * sys.rho - 2 * sys.gamma * P * sys.B**2
    lhs = lq_q_function(sys, theta, s, theta * s) + 0.5 * q_aa * sys.delta**2
    np.testing.assert_allclose(lhs, lq_value(sys, theta, s), rtol=1e-12)
    # dQ/da by finite differences
    a = np.linspace(-1, 1, 5)
    fd_q = (lq_q_function(sys, theta, 0.4, a + eps) - lq_q_function(sys, theta, 0.4, a - eps)) / (
        2 * eps
    )
    np.testing.assert_allclose(lq_dq_da(sys, theta, 0.4, a), fd_q, rtol=1e-6)


def test_dpg_variants():
    sys = SYSTEMS["stable_open_loop"]
    theta = -0.3
    true = lq_dpg(sys, theta)
    assert true == pytest.approx(-lq_grad_hamiltonian(sys, theta, math.inf), rel=1e-12)
    assert lq_dpg(sys, theta, "normalised") == pytest.approx((1 - sys.gamma) * true)
    W = (sys.M0 + sys.c * sys.gamma / (1 - sys.gamma)) / (
        1 - sys.gamma * (sys.A + sys.B * theta) ** 2
    )
    assert lq_dpg(sys, theta, "d0") == pytest.approx(true * sys.M0 / W)
    # the paper's eq. (35) (s ~ d0) is not the gradient here: off by a factor ~ 3
    assert abs(lq_dpg(sys, theta, "d0") / true) < 0.4


# ---------------------------------------------------------------------------------------
# (a) Monte Carlo estimator of eq. (16) against the closed form, 99% intervals
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,theta,K,seed",
    [
        ("stable_open_loop", -0.5, 1, 11),
        ("stable_open_loop", -0.5, 5, 12),
        ("stable_open_loop", -0.3, 10, 13),
        ("stable_open_loop", 0.0, 20, 14),
        ("unstable_open_loop", -1.0, 8, 15),
        ("unstable_open_loop", -2.0, 15, 16),
    ],
)
def test_mc_estimator_inside_99ci(name, theta, K, seed):
    sys = SYSTEMS[name]
    est, se = lq_mc_grad_hamiltonian(sys, theta, K, 100_000, np.random.default_rng(seed))
    exact = lq_grad_hamiltonian(sys, theta, K)
    assert 0 < se < 0.2 * max(abs(exact), 1.0)
    assert abs(est - exact) <= 2.576 * se, (est, exact, se)


def test_mc_deterministic_and_trajectory_shapes():
    sys = SYSTEMS["stable_open_loop"]
    a = lq_mc_grad_hamiltonian(sys, 0.1, 6, 500, np.random.default_rng(3))
    b = lq_mc_grad_hamiltonian(sys, 0.1, 6, 500, np.random.default_rng(3))
    assert a == b
    S, Aa, R = lq_sample_trajectories(sys, 0.1, 6, 500, np.random.default_rng(3))
    assert S.shape == Aa.shape == R.shape == (500, 6)
    np.testing.assert_allclose(R, -(sys.q * S**2 + sys.rho * Aa**2))


def test_mc_variance_grows_like_inverse_delta_squared():
    """Corollary 3 holds for the expectation; the estimator's variance diverges as delta -> 0."""
    sys = SYSTEMS["stable_open_loop"]
    ses = []
    deltas = [0.4, 0.1, 0.025]
    for d in deltas:
        _, se = lq_mc_grad_hamiltonian(
            replace(sys, delta=d), -0.3, 5, 20_000, np.random.default_rng(5)
        )
        ses.append(se)
    slope = np.polyfit(np.log(deltas), np.log(ses), 1)[0]
    assert -1.2 < slope < -0.8  # se ~ 1/delta


# ---------------------------------------------------------------------------------------
# (c) K -> infinity: Corollary 2 with the derived rate
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sys,theta",
    [
        (SYSTEMS["stable_open_loop"], -0.5),  # F^2 < 1, noise: rate gamma, p = 0
        (LQSystem(A=0.5, B=1.0), 0.5),  # F = 1 exactly: rate gamma, p = 2
        (SYSTEMS["unstable_open_loop"], -0.5),  # F^2 > 1: rate gamma F^2, p = 1
        (SYSTEMS["noiseless"], 0.2),  # c = 0: rate gamma F^2, p = 1
    ],
)
def test_truncation_rate(sys, theta):
    r, p = lq_truncation_rate(sys, theta)
    limit = -lq_dpg(sys, theta)
    assert lq_grad_hamiltonian(sys, theta, math.inf) == pytest.approx(limit, rel=1e-12)
    # fitted on the K range where the tail is well above round-off (its second half)
    measured, used = lq_measured_truncation_rate(sys, theta)
    assert 2 * len(used) >= 15
    assert measured == pytest.approx(r, rel=0.01)


def test_truncation_rate_is_not_k_gamma_f_in_general():
    # with noise and |F| < 1, the error decays like gamma^K, much slower than K (gamma F^2)^K
    sys = SYSTEMS["stable_open_loop"]
    theta = -0.5
    limit = lq_grad_hamiltonian(sys, theta, math.inf)
    t40 = abs(lq_grad_hamiltonian(sys, theta, 40) - limit)
    t80 = abs(lq_grad_hamiltonian(sys, theta, 80) - limit)
    assert t80 / t40 == pytest.approx(sys.gamma**40, rel=1e-4)


# ---------------------------------------------------------------------------------------
# (d) delta -> 0: Corollary 3, rate delta^2
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("K", [1, 5, 30, math.inf])
@pytest.mark.parametrize("theta", [-0.6, -0.2])
def test_delta_limit_rate(K, theta):
    sys = SYSTEMS["stable_open_loop"]
    g0 = lq_grad_hamiltonian(replace(sys, delta=0.0), theta, K)
    deltas = np.array([0.4, 0.2, 0.1, 0.05, 0.025])
    diffs = np.array([lq_grad_hamiltonian(replace(sys, delta=d), theta, K) - g0 for d in deltas])
    coef = lq_delta_coefficient(sys, theta, K)
    if K == 1:
        # H_1 = kappa M0 + rho delta^2 depends on delta only through a theta-free term
        assert coef == 0.0
        np.testing.assert_allclose(diffs, 0.0, atol=1e-12)
        return
    np.testing.assert_allclose(diffs, coef * deltas**2, rtol=1e-9)
    slope = np.polyfit(np.log(deltas), np.log(np.abs(diffs)), 1)[0]
    assert slope == pytest.approx(2.0, abs=1e-6)


def test_delta_zero_is_the_deterministic_gradient():
    # delta = 0 system: grad of H_K of the deterministic policy; its K -> inf limit is
    # Silver et al.'s DPG of eta_theta (its own Q and occupancy).
    sys = replace(SYSTEMS["stable_open_loop"], delta=0.0)
    theta = -0.4
    assert lq_grad_hamiltonian(sys, theta, math.inf) == pytest.approx(-lq_dpg(sys, theta))
    eps = 1e-6
    fd = (lq_return(sys, theta + eps) - lq_return(sys, theta - eps)) / (2 * eps)
    assert lq_dpg(sys, theta) == pytest.approx(fd, rel=1e-7)


# ---------------------------------------------------------------------------------------
# (e) bad inputs
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(gamma=1.0), "gamma"),
        (dict(gamma=0.0), "gamma"),
        (dict(gamma=-0.5), "gamma"),
        (dict(q=-1.0), "q"),
        (dict(rho=-0.1), "rho"),
        (dict(sigma_w=-0.1), "sigma_w"),
        (dict(delta=-0.1), "delta"),
        (dict(v0=-1.0), "v0"),
        (dict(A=float("nan")), "A"),
        (dict(B=float("inf")), "B"),
        (dict(m0="1"), "m0"),
        (dict(A=True), "A"),
    ],
)
def test_bad_system(kwargs, field):
    with pytest.raises(ValueError, match=rf"LQSystem\.{field}: got .*, accepted: "):
        LQSystem(**kwargs)


def test_frozen():
    sys = LQSystem()
    with pytest.raises(AttributeError):
        sys.A = 2.0  # type: ignore[misc]


def test_unstable_theta_rejected_for_infinite_horizon():
    sys = LQSystem(A=1.3, B=0.5, gamma=0.9)
    theta = 0.0  # gamma * 1.69 > 1
    assert not sys.is_stable(theta)
    for fn in (lq_return, lq_grad_return, lq_dpg, lq_value_coefficients):
        with pytest.raises(ValueError, match="theta: got .*, which is not stabilising"):
            fn(sys, theta)
    with pytest.raises(ValueError, match="theta: got .*, which is not stabilising"):
        lq_hamiltonian(sys, theta, math.inf)
    with pytest.raises(ValueError, match="theta: got .*, which is not stabilising"):
        lq_truncation_rate(sys, theta)
    # finite K is still fine
    assert lq_hamiltonian(sys, theta, 10) == pytest.approx(_h_by_recursion(sys, theta, 10))


def test_bad_arguments():
    sys = LQSystem()
    for K in (-1, 2.5, "3", True, float("nan")):
        with pytest.raises(ValueError, match="K: got .*, accepted: a non-negative integer or "
                                             "math.inf"):
            lq_hamiltonian(sys, 0.0, K)
    with pytest.raises(ValueError, match="theta: got nan, accepted: a finite number"):
        lq_hamiltonian(sys, float("nan"), 3)
    with pytest.raises(ValueError, match="state_distribution: got 'stationary', accepted: one of"):
        lq_dpg(sys, 0.0, "stationary")
    with pytest.raises(ValueError, match="LQSystem.delta: got 0.0, accepted: a number > 0"):
        lq_mc_grad_hamiltonian(replace(sys, delta=0.0), 0.0, 3, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_traj: got 0, accepted: a positive integer"):
        lq_mc_grad_hamiltonian(sys, 0.0, 3, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="K: got inf, accepted: a non-negative integer$"):
        lq_mc_grad_hamiltonian(sys, 0.0, math.inf, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="K: got 0, accepted: an integer >= 1"):
        lq_mc_grad_hamiltonian(sys, 0.0, 0, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng: got 42, accepted: a numpy.random.Generator"):
        lq_mc_grad_hamiltonian(sys, 0.0, 3, 10, 42)


def test_overflow_is_reported_not_nan():
    sys = LQSystem(A=50.0, B=0.1)
    assert lq_hamiltonian(sys, 0.0, 20) == pytest.approx(_h_by_recursion(sys, 0.0, 20), rel=1e-10)
    assert lq_hamiltonian(sys, 0.0, 300) == math.inf
    with pytest.raises(OverflowError, match="overflows"):
        lq_grad_hamiltonian(sys, 0.0, 300)
