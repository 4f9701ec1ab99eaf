"""The paper's three examples as built: structure and known values."""

from __future__ import annotations

import numpy as np
import pytest

from kspin.exact import (
    blackmailer,
    hamiltonian,
    hamiltonian_limit,
    optimal_stopping,
    shortest_path,
    state_hamiltonian,
    value,
    value_iteration,
)


def _det(mdp, actions):
    pi = np.zeros((mdp.n_states, mdp.n_actions))
    pi[np.arange(mdp.n_states), actions] = 1.0
    return pi


def test_shortest_path_values():
    sp = shortest_path(gamma=0.9)
    assert sp.info["c"] == 0.5 and sp.R[1].tolist() == [0.5, 1.0]
    assert value(sp, _det(sp, [0, 0]))[1] == pytest.approx(0.5 / 0.1)
    assert value(sp, _det(sp, [0, 1]))[1] == pytest.approx(1.0)
    assert hamiltonian(sp, _det(sp, [0, 0]), 3) == pytest.approx(-(0.5 + 0.45 + 0.405))
    assert shortest_path().R[1].tolist() == [0.0, 1.0]


def test_blackmailer_values():
    bm = blackmailer(gamma=0.9)
    a = bm.info["demands"]
    assert a[0] == pytest.approx(0.05) and a[-1] == 1.0 and len(a) == 20
    for i, ai in enumerate(a):
        pi = _det(bm, [0, i])
        # V = a + 0.9 (1 - a) V  =>  V = a / (1 - 0.9 (1 - a))
        assert value(bm, pi)[1] == pytest.approx(ai / (1 - 0.9 * (1 - ai)))
        assert hamiltonian_limit(bm, pi) == pytest.approx(-ai / (1 - 0.9 * (1 - ai)))
        assert hamiltonian_limit(bm.with_gamma(1.0), pi) == pytest.approx(-1.0)


def test_optimal_stopping_discretisation_is_exact_on_the_grid():
    os_ = optimal_stopping(gamma=1.0)
    info = os_.info
    radii, n_angles = info["radii"], len(info["angles"])
    assert np.allclose(radii[1:] * 0.5, radii[:-1])
    never_stop = _det(os_, np.ones(os_.n_states, dtype=int))
    V = value(os_, never_stop)
    for n, r in enumerate(radii):
        s = 2 + n * n_angles + 6  # the ray at 180 degrees, outside the cone
        assert not info["in_cone"][s]
        # continue from r_n down to r_0, then x -> 0 costs nothing more
        assert V[s] == pytest.approx(-r * (1 - 0.5 ** (n + 1)) / 0.5)
    # stopping costs c everywhere; in the cone continuing also costs c per step
    stop = _det(os_, np.zeros(os_.n_states, dtype=int))
    assert np.allclose(value(os_, stop)[2:], -1.0)
    assert np.allclose(os_.R[info["in_cone"], 1], -1.0)
    assert info["in_cone"].sum() == 3 * len(radii)


def test_optimal_stopping_policy_continues_inside_the_threshold():
    """gamma = 1 from V0 = 0: continue iff ||x|| < (1 - alpha) c, outside the cone (Sec. 1)."""
    os_ = optimal_stopping(gamma=1.0)
    vi = value_iteration(os_, 0.0)
    assert vi.converged
    info = os_.info
    ring = np.arange(2, os_.n_states)
    outside = ring[~info["in_cone"][ring]]
    r = np.linalg.norm(info["coords"][outside], axis=1)
    assert np.array_equal(vi.actions[outside] == 1, r < info["threshold"])
    inside = ring[info["in_cone"][ring]]
    assert np.all(vi.actions[inside] == 0)


def test_state_hamiltonian_limit_is_minus_value():
    os_ = optimal_stopping(gamma=0.9)
    pi = np.full((os_.n_states, 2), 0.5)
    assert np.allclose(state_hamiltonian(os_, pi), -value(os_, pi))
    assert np.allclose(state_hamiltonian(os_, pi, 500), -value(os_, pi), atol=1e-12)
