"""Every validation rule of kspin.exact raises a ValueError whose message names the field."""

from __future__ import annotations

import re

import numpy as np
import pytest

from kspin.exact import (
    TabularMDP,
    blackmailer,
    densities,
    frozenlake,
    grad_hamiltonian,
    gridworld,
    hamiltonian,
    horizon_for,
    optimal_stopping,
    shortest_path,
    softmax_policy,
    state_hamiltonian,
    truncation_bound,
    validate_policy,
    value_iteration,
)


def _ok():
    P = np.zeros((2, 2, 2))
    P[0, :, 0] = 1.0
    P[1, 0, 1] = 1.0
    P[1, 1, 0] = 1.0
    return P, np.array([[0.0, 0.0], [0.5, 1.0]]), np.array([0.0, 1.0])


def test_valid_mdp_builds_and_infers_terminal():
    P, R, d0 = _ok()
    m = TabularMDP(P, R, d0, 0.9)
    assert m.n_states == 2 and m.n_actions == 2
    assert m.terminal.tolist() == [True, False]
    assert not m.P.flags.writeable


@pytest.mark.parametrize(
    "field,make,msg",
    [
        ("P", lambda P, R, d0: (P[0], R, d0),
         "P: got shape (2, 2), accepted: shape (S, A, S)"),
        ("P", lambda P, R, d0: (P[:, :, :1], R, d0),
         "P: got shape (2, 2, 1), accepted: shape (S, A, S)"),
        ("P", lambda P, R, d0: (np.where(P == 1, 1.5, -0.5 * (P == 0) * (np.arange(2) == 1)),
                                R, d0), "P: got P[0, 0, 1] = -0.5, accepted: probabilities >= 0"),
        ("P", lambda P, R, d0: (P * 0.9, R, d0),
         "P: got row P[0, 0, :] summing to 0.9, accepted: every row P[s, a, :] summing to 1"),
        ("P", lambda P, R, d0: (np.where(P == 1, np.nan, P), R, d0),
         "P: got non-finite entries (NaN or inf), accepted: finite numbers"),
        ("P", lambda P, R, d0: ("abc", R, d0),
         "P: got a value of type str (could not convert string to float: 'abc'), "
         "accepted: an array of real numbers"),
        ("R", lambda P, R, d0: (P, R[:, :1], d0),
         "R: got shape (2, 1), accepted: shape (S, A) = (2, 2) or (S, A, S) = (2, 2, 2)"),
        ("R", lambda P, R, d0: (P, np.full_like(R, np.inf), d0),
         "R: got non-finite entries (NaN or inf), accepted: finite numbers"),
        ("d0", lambda P, R, d0: (P, R, d0[:1]), "d0: got shape (1,), accepted: shape (S,) = (2,)"),
        ("d0", lambda P, R, d0: (P, R, np.array([-0.5, 1.5])),
         "d0: got d0[0] = -0.5, accepted: probabilities >= 0"),
        ("d0", lambda P, R, d0: (P, R, np.array([0.5, 0.6])),
         "d0: got entries summing to 1.1, accepted: entries summing to 1"),
    ],
)
def test_mdp_array_rules(field, make, msg):
    P, R, d0 = _ok()
    P2, R2, d02 = make(P, R, d0)
    with pytest.raises(ValueError, match=re.escape(msg)):
        TabularMDP(P2, R2, d02, 0.9)


def test_row_sum_tolerance_is_1e9():
    P, R, d0 = _ok()
    P2 = P.copy()
    P2[1, 0, 1] = 1 + 5e-10
    TabularMDP(P2, R, d0, 0.9)  # within tolerance
    P2[1, 0, 1] = 1 + 5e-9
    with pytest.raises(ValueError, match=r"P: got row P\[1, 0, :\] summing to 1\.000000005"):
        TabularMDP(P2, R, d0, 0.9)


@pytest.mark.parametrize("gamma", [0.0, -0.1, 1.0000001, 2, "x", None, float("nan")])
def test_gamma_range(gamma):
    P, R, d0 = _ok()
    with pytest.raises(ValueError, match=r"gamma: got .*, accepted: a number in \(0, 1\]"):
        TabularMDP(P, R, d0, gamma)


def test_terminal_rules():
    P, R, d0 = _ok()
    with pytest.raises(ValueError, match=r"terminal: got a boolean mask of shape \(3,\), accepted: "
                                         r"a boolean mask of shape \(2,\)"):
        TabularMDP(P, R, d0, 0.9, terminal=np.array([True, False, False]))
    with pytest.raises(ValueError, match=r"terminal: got state indices \[5\], accepted: state "
                                         r"indices in \[0, 1\]"):
        TabularMDP(P, R, d0, 0.9, terminal=[5])
    with pytest.raises(ValueError, match=r"terminal: got states \[1\], which are not absorbing "
                                         r".*accepted: terminal states absorbing"):
        TabularMDP(P, R, d0, 0.9, terminal=[1])
    assert TabularMDP(P, R, d0, 0.9, terminal=[0]).terminal.tolist() == [True, False]


def test_labels_length():
    P, R, d0 = _ok()
    with pytest.raises(ValueError, match="state_labels: got 3 labels, accepted: 2 labels"):
        TabularMDP(P, R, d0, 0.9, state_labels=("a", "b", "c"))
    with pytest.raises(ValueError, match="action_labels: got 1 labels, accepted: 2 labels"):
        TabularMDP(P, R, d0, 0.9, action_labels=("a",))


def test_reward_sas_is_reduced_with_P():
    P, _, d0 = _ok()
    Rsas = np.zeros((2, 2, 2))
    Rsas[1, 1, 0] = 3.0
    Rsas[1, 1, 1] = 100.0  # unreachable: P[1, 1, 1] = 0
    m = TabularMDP(P, Rsas, d0, 0.9)
    assert m.R[1, 1] == 3.0 and m.R_sas is not None


@pytest.mark.parametrize(
    "pi,msg",
    [
        (np.ones((2, 3)) / 3, "pi: got shape (2, 3), accepted: shape (S, A) = (2, 2)"),
        (np.array([[1.5, -0.5], [0.5, 0.5]]),
         "pi: got pi[0, 1] = -0.5, accepted: probabilities >= 0"),
        (np.array([[0.5, 0.4], [0.5, 0.5]]),
         "pi: got row 0 summing to 0.9, accepted: every row pi[s, :] summing to 1"),
        (np.array([[np.nan, 0.5], [0.5, 0.5]]), "pi: got non-finite entries"),
    ],
)
def test_policy_rules(pi, msg):
    m = shortest_path()
    with pytest.raises(ValueError, match=re.escape(msg)):
        validate_policy(m, pi)
    with pytest.raises(ValueError, match=re.escape(msg)):
        hamiltonian(m, pi, 3)


def test_logit_rules():
    m = shortest_path()
    msg = "theta: got shape (3, 2), accepted: shape (S, A) = (2, 2)"
    with pytest.raises(ValueError, match=re.escape(msg)):
        grad_hamiltonian(m, np.zeros((3, 2)), 2)
    msg = "theta: got shape (3,), accepted: shape (S, A)"
    with pytest.raises(ValueError, match=re.escape(msg)):
        softmax_policy(np.zeros(3))


@pytest.mark.parametrize("K", [0, -1, 1.5, True, "3", None])
def test_K_rules(K):
    m = shortest_path(0.9)
    pi = np.full((2, 2), 0.5)
    with pytest.raises(ValueError, match="K: got .*, accepted: an integer >= 1"):
        hamiltonian(m, pi, K)
    with pytest.raises(ValueError, match="K: got .*, accepted: an integer >= 1"):
        truncation_bound(m, K)
    with pytest.raises(ValueError, match="K: got .*, accepted: an integer >= 1"):
        grad_hamiltonian(m, np.zeros((2, 2)), K)
    if K is not None:  # state_hamiltonian(K=None) is the K -> infinity limit
        with pytest.raises(ValueError, match="K: got .*, accepted: an integer >= 1"):
            state_hamiltonian(m, pi, K)


def test_method_rules():
    m = shortest_path(0.9)
    with pytest.raises(ValueError, match="method: got 'mc', accepted: 'dp' or 'enumerate'"):
        hamiltonian(m, np.full((2, 2), 0.5), 2, method="mc")
    with pytest.raises(ValueError, match="method: got 'magic', accepted: one of"):
        grad_hamiltonian(m, np.zeros((2, 2)), 2, method="magic")
    with pytest.raises(ValueError, match="fd_step: got 0.0, accepted: a number > 0"):
        grad_hamiltonian(m, np.zeros((2, 2)), 2, method="fd", fd_step=0.0)


def test_enumeration_refuses_with_path_count():
    m = frozenlake("4x4")  # S*A = 64
    pi = np.full((16, 4), 0.25)
    with pytest.raises(ValueError, match=r"K: got 3, .* summing over 266,304 paths.*accepted: "
                                         r".*max_paths = 100,000"):
        hamiltonian(m, pi, 3, method="enumerate", max_paths=100_000)
    with pytest.raises(ValueError, match=r"k: got 3, .*\(16\*4\)\^4 = 16,777,216 paths"):
        densities(m, 3)
    with pytest.raises(ValueError, match="k: got -1, accepted: an integer >= 0"):
        densities(m, -1)
    with pytest.raises(ValueError, match=r"K: got 3, .*score_enumerate.*paths"):
        grad_hamiltonian(m, np.zeros((16, 4)), 3, method="score_enumerate", max_paths=1000)


def test_horizon_rules():
    with pytest.raises(ValueError, match=r"eps: got 1\.5, accepted: a number in \(0, 1\)"):
        horizon_for(shortest_path(0.9), 1.5)
    with pytest.raises(ValueError, match="eps: got 0.0, accepted: a number > 0"):
        horizon_for(shortest_path(0.9), 0.0, absolute=True)
    with pytest.raises(ValueError, match="gamma: got 1.0, accepted: gamma < 1 for horizon_for"):
        horizon_for(shortest_path(1.0), 0.1)
    with pytest.raises(ValueError, match="eps: got 'small', accepted: a number"):
        horizon_for(shortest_path(0.9), "small")


def test_builtin_parameter_rules():
    with pytest.raises(ValueError, match=r"gamma: got 0, accepted: a number in \(0, 1\]"):
        shortest_path(gamma=0)
    with pytest.raises(ValueError, match="b: got inf, accepted: a finite number"):
        shortest_path(b=np.inf)
    with pytest.raises(ValueError, match=r"demands: got \[0\.0, 0\.5\], accepted: every demand in "
                                         r"\(0, 1\]"):
        blackmailer(demands=[0.0, 0.5])
    with pytest.raises(ValueError, match=r"demands: got shape \(0,\), accepted: a non-empty 1-d "
                                         r"array"):
        blackmailer(demands=[])
    with pytest.raises(ValueError, match=r"alpha: got 1\.0, accepted: a number in \(0, 1\)"):
        optimal_stopping(alpha=1.0)
    with pytest.raises(ValueError, match="c: got -1.0, accepted: a number > 0"):
        optimal_stopping(c=-1)
    with pytest.raises(ValueError, match="n_radii: got 0, accepted: an integer >= 1"):
        optimal_stopping(n_radii=0)
    with pytest.raises(ValueError, match=r"cone_halfwidth: got 4\.0, accepted: a number in \[0, "
                                         r"pi\]"):
        optimal_stopping(cone_halfwidth=4.0)
    with pytest.raises(ValueError, match="map_name: got '5x5', accepted: '4x4' or '8x8'"):
        frozenlake("5x5")
    with pytest.raises(ValueError, match=r"slip: got 1\.5, accepted: a number in \[0, 1\]"):
        gridworld(slip=1.5)


def test_value_iteration_rules():
    m = shortest_path()
    with pytest.raises(ValueError, match=r"V0: got shape \(3,\), accepted: a number or shape "
                                         r"\(S,\) = \(2,\)"):
        value_iteration(m, np.zeros(3))
    with pytest.raises(ValueError, match="tol: got 0, accepted: a number > 0"):
        value_iteration(m, 0.0, tol=0)
    with pytest.raises(ValueError, match="max_iter: got 0, accepted: an integer >= 1"):
        value_iteration(m, 0.0, max_iter=0)
    with pytest.raises(ValueError, match="V0: got non-finite entries, accepted: finite numbers"):
        value_iteration(m, np.inf)
