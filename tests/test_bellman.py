"""Fixed points, greedy sets, contraction factor and Sec. 3.3's regularised iteration."""

from __future__ import annotations

import numpy as np
import pytest

from kspin.exact import blackmailer, optimal_stopping, random_mdp, shortest_path
from kspin.exact.bellman import (
    bellman_optimality,
    bellman_q,
    contraction_factor,
    fixed_points,
    greedy_sets,
    iteration_ratios,
    tie_policy,
    value_iteration,
)
from kspin.exact.examples import stopping_continue_radii
from kspin.exact.regularized import (
    optimal_state_hamiltonian,
    regularized_fixed_points,
    regularized_q,
    regularized_value_iteration,
)

STARTS = np.linspace(-5, 5, 11)


def test_value_iteration_signature_unchanged() -> None:
    res = value_iteration(shortest_path(gamma=0.9), 0.0, tol=1e-12, max_iter=10_000, record=True)
    assert res.converged and res.V[1] == pytest.approx(5.0)
    assert res.history.shape == (res.n_iter + 1, 2)
    assert res.actions[1] == 0 and res.policy.shape == (2, 2)


def test_bellman_q_is_the_lookahead_of_eq4() -> None:
    m = random_mdp(4, 3, 0.9, np.random.default_rng(0), n_terminal=1)
    V = np.where(m.terminal, 0.0, np.arange(4.0))
    Q = bellman_q(m, V)
    assert Q.shape == (4, 3)
    np.testing.assert_allclose(Q, m.R + 0.9 * np.einsum("sat,t->sa", m.P, V))
    TV, _ = bellman_optimality(m, V)
    np.testing.assert_allclose(TV[~m.terminal], Q.max(axis=1)[~m.terminal])
    # the shortest path at V(1) = b: stay and go tie (Sec. 1)
    assert greedy_sets(bellman_q(shortest_path(gamma=1.0), np.array([0.0, 1.0])))[1] == (0, 1)


def test_stopping_continue_radii() -> None:
    m = optimal_stopping(gamma=1.0)
    res = value_iteration(m, 0.0)
    ray = len(m.info["angles"]) // 2  # 180 degrees: outside the cone
    rings = stopping_continue_radii(m, res.policy, ray)
    assert rings and all(r <= m.info["threshold"] for r in rings)  # inside (1 - alpha) c
    assert rings == [float(r) for r in m.info["radii"][:len(rings)]]  # innermost first
    stop = np.zeros((m.n_states, 2))
    stop[:, 0] = 1.0
    assert stopping_continue_radii(m, stop, ray) == []
    with pytest.raises(ValueError, match=r"^ray: got 12, accepted: an int in \[0, 11\]"):
        stopping_continue_radii(m, res.policy, 12)
    with pytest.raises(ValueError, match=r"^mdp: got 'shortest_path'"):
        stopping_continue_radii(shortest_path(), np.eye(2), 0)
    with pytest.raises(ValueError, match=r"^pi: got shape \(2, 2\)"):
        stopping_continue_radii(m, np.eye(2), 0)


def test_greedy_sets_keep_ties() -> None:
    Q = np.array([[1.0, 1.0, 0.0], [2.0, 2.0 - 1e-9, 2.0 - 1e-3], [-np.inf, -np.inf, -np.inf]])
    assert greedy_sets(Q) == ((0, 1), (0, 1), (0, 1, 2))
    pi = tie_policy(((0, 1), (2,)), 3)
    assert np.allclose(pi, [[0.5, 0.5, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"Q: got shape \(3,\), accepted: shape \(S, A\)"):
        greedy_sets(np.zeros(3))


def test_fixed_points_shortest_path_gamma1() -> None:
    m = shortest_path(gamma=1.0)
    fp = fixed_points(m, STARTS)
    assert fp.n_starts == 11 and not fp.not_converged
    # every V0 > b is its own fixed point, every V0 <= b ends at b (a tie)
    assert fp.n_distinct == 1 + int(np.sum(STARTS > 1.0))
    pols = fp.policies()
    assert pols == {((0, 1),): int(np.sum(STARTS <= 1.0)), ((0,),): int(np.sum(STARTS > 1.0))}
    for p in fp.points:
        TV, _ = bellman_optimality(m, p.V)
        assert np.allclose(TV, p.V)
    s = fp.summary()
    assert s["n_distinct_limits"] == fp.n_distinct and s["n_distinct_greedy"] == 2


def test_fixed_points_blackmailer_grid_unique_with_all_demands_tied() -> None:
    m = blackmailer(gamma=1.0)
    fp = fixed_points(m, STARTS)
    assert fp.n_distinct == 1 and fp.points[0].V[1] == pytest.approx(1.0, abs=1e-8)
    assert fp.points[0].greedy[1] == tuple(range(20))


@pytest.mark.parametrize("make", [shortest_path, blackmailer, optimal_stopping])
def test_discounted_unique_and_contraction(make) -> None:
    m = make(gamma=0.9)
    fp = fixed_points(m, np.concatenate([STARTS, [-100.0, 100.0]]))
    assert fp.n_distinct == 1 and fp.n_policies == 1
    ce = contraction_factor(m, np.random.default_rng(0), n_pairs=200)
    assert ce.sup_ratio <= 0.9 + 1e-9
    r = iteration_ratios(value_iteration(m, 100.0, record=True).history)
    assert np.nanmax(r) <= 0.9 + 1e-9


def test_contraction_random_mdp_and_gamma1_nonexpansive() -> None:
    rng = np.random.default_rng(5)
    m = random_mdp(6, 3, 0.7, rng, n_terminal=1)
    assert contraction_factor(m, rng, n_pairs=300).sup_ratio <= 0.7 + 1e-9
    m1 = shortest_path(gamma=1.0)
    assert contraction_factor(m1, rng, n_pairs=300).sup_ratio == pytest.approx(1.0)
    with pytest.raises(ValueError, match="n_pairs: got 1, accepted: an integer >= 2"):
        contraction_factor(m1, rng, n_pairs=1)


def test_fixed_points_accepts_array_starts() -> None:
    m = optimal_stopping(gamma=1.0, n_radii=3, n_angles=4)
    rows = np.random.default_rng(1).uniform(-3, 3, size=(5, m.n_states))
    fp = fixed_points(m, rows)
    assert fp.n_starts == 5 and sum(p.count for p in fp.points) == 5
    with pytest.raises(ValueError, match=r"V0_grid\[0\]: got shape"):
        fixed_points(m, [np.zeros(3)])
    with pytest.raises(ValueError, match="V0_grid: got no starts, accepted: at least one start"):
        fixed_points(m, [])


def test_regularized_lam0_is_value_iteration() -> None:
    for make in (shortest_path, blackmailer, optimal_stopping):
        m = make(gamma=0.9)
        a = regularized_value_iteration(m, 0.0, 16, 2.0)
        b = value_iteration(m, 2.0)
        assert a.converged and np.allclose(a.V, b.V, atol=1e-8)


def test_regularized_q_handles_minus_inf() -> None:
    m = shortest_path(gamma=1.0)
    Q = regularized_q(m, np.array([0.0, 3.0]), np.array([0.0, -np.inf]), 0.5)
    assert Q[1, 0] == -np.inf and Q[1, 1] == 1.0 and np.all(np.isfinite(Q[0]))


def test_regularized_shortest_path_gamma1_readings() -> None:
    m = shortest_path(gamma=1.0)
    # greedy reading: H(stay) = -sum of c = 0, so the V0 > b fixed points survive
    fp = regularized_fixed_points(m, 0.125, 16, STARTS, h="greedy")
    assert fp.policies() == {((1,),): int(np.sum(STARTS <= 1)), ((0,),): int(np.sum(STARTS > 1))}
    # min reading: H(1) = -V*_K(1) = -b penalises staying by lam b each step
    fp = regularized_fixed_points(m, 0.125, 16, STARTS, h="min")
    assert fp.policies() == {((1,),): 11} and fp.points[0].V[1] == pytest.approx(1.0)
    # the paper's own H(1) = -inf reproduces its claim
    fp = regularized_fixed_points(m, 0.125, None, STARTS, h="given",
                                  H_given=np.array([0.0, -np.inf]))
    assert fp.policies() == {((1,),): 11}
    # a fixed policy's H: 'stay' (H = 0) leaves plain value iteration
    stay = np.array([[1.0, 0.0], [1.0, 0.0]])
    fp = regularized_fixed_points(m, 1.0, None, STARTS, h="fixed", pi_H=stay)
    assert fp.n_policies == 2


def test_regularized_cycle_detected() -> None:
    r = regularized_value_iteration(shortest_path(gamma=0.9), 0.125, 16, 0.0)
    assert not r.converged and "cycles" in r.message


def test_regularized_errors_name_parameters() -> None:
    m = shortest_path(gamma=1.0)
    with pytest.raises(ValueError, match="lam: got -1.0, accepted: a finite number >= 0"):
        regularized_value_iteration(m, -1.0, 4)
    with pytest.raises(ValueError, match="h: got 'max', accepted: one of"):
        regularized_value_iteration(m, 1.0, 4, h="max")
    with pytest.raises(ValueError, match="pi_H: got None, accepted: a policy"):
        regularized_value_iteration(m, 1.0, 4, h="fixed")
    with pytest.raises(ValueError, match="H_given: got None, accepted: an array of shape"):
        regularized_value_iteration(m, 1.0, 4, h="given")
    with pytest.raises(ValueError, match="K: got None, accepted: a finite K"):
        optimal_state_hamiltonian(m, None)


def test_optimal_state_hamiltonian_is_minus_finite_horizon_optimum() -> None:
    m = blackmailer(gamma=1.0)
    # best K-step value at state 1: demand 1 at once, worth 1 for every K >= 1
    assert optimal_state_hamiltonian(m, 5)[1] == pytest.approx(-1.0)
    m = shortest_path(gamma=0.9)
    assert optimal_state_hamiltonian(m, None)[1] == pytest.approx(-5.0, abs=1e-9)
    assert optimal_state_hamiltonian(m, 1)[1] == pytest.approx(-1.0)


def test_regularized_blackmailer_breaks_the_tie() -> None:
    m = blackmailer(gamma=1.0)
    r = regularized_value_iteration(m, 0.125, 16, 4.0)
    assert r.converged and r.greedy[1] == (19,) and r.V[1] == pytest.approx(1.0)
    assert r.true_value == pytest.approx(1.0)
