"""kspin.exact.symbolic: every closed form against the numeric code at random parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from kspin.exact import (
    blackmailer,
    optimal_stopping,
    shortest_path,
    state_hamiltonian,
    value,
)
from kspin.exact import symbolic as sy
from kspin.exact.bellman import bellman_optimality, fixed_points, value_iteration

RNG_SEEDS = range(8)


def _num(expr: sp.Expr, subs: dict) -> float:
    v = sp.sympify(expr).subs(subs)
    v = sp.piecewise_fold(v)
    return float(v.evalf()) if v not in (sp.oo, -sp.oo) else (math.inf if v == sp.oo else -math.inf)


def _in_set(v: float, S: sp.Set, tol: float = 1e-7) -> bool:
    """``v`` within ``tol`` of the real set ``S`` (a finite set or an interval)."""
    if isinstance(S, sp.FiniteSet):
        return any(abs(v - float(e)) <= tol for e in S)
    return float(S.inf) - tol <= v <= (math.inf if S.sup == sp.oo else float(S.sup) + tol)


def _sp_policy(p: float) -> np.ndarray:
    return np.array([[1.0, 0.0], [p, 1.0 - p]])


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_shortest_path_value_and_H(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = 1.0 if seed % 3 == 0 else float(rng.uniform(0.3, 0.99))
    bv, cv = float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2))
    if seed % 6 == 0:
        cv = 0.0
    m = shortest_path(gamma=g, b=bv, c=cv)
    for pv in (0.0, 1.0, float(rng.uniform(0, 1))):
        subs = {sy.b: bv, sy.c: cv, sy.gamma: g, sy.p: pv}
        pi = _sp_policy(pv)
        assert value(m, pi)[1] == pytest.approx(_num(sy.shortest_path_value(), subs), rel=1e-9,
                                                abs=1e-9)
        for Kv in (1, 2, 7, 30):
            want = _num(sy.shortest_path_H(), {**subs, sy.K: Kv})
            assert state_hamiltonian(m, pi, Kv)[1] == pytest.approx(want, rel=1e-9, abs=1e-9)
        got = state_hamiltonian(m, pi, None)[1]
        want = _num(sy.shortest_path_H_limit(), subs)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_shortest_path_bellman_solutions(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    bq = sp.Rational(int(rng.integers(-20, 21)), 10)
    cq = sp.Rational(int(rng.integers(-20, 21)), 10)
    gq = sp.Rational(int(rng.integers(3, 99)), 100)
    sol = sy.shortest_path_solutions(bq, cq, gq)
    assert sol == sy.shortest_path_solution_formula(bq, cq, gq)
    assert len(sol) == 1
    (v,) = tuple(sol)
    m = shortest_path(gamma=float(gq), b=float(bq), c=float(cq))
    for V0 in (-10.0, 0.0, float(v) + 3.0, 50.0):
        res = value_iteration(m, V0)
        assert res.converged and res.V[1] == pytest.approx(float(v), abs=1e-7)
    # Appendix A's "any V(1) >= (b - c)/gamma": points of that set other than v are not fixed
    claimed = sy.appendix_a_claimed_solutions(bq, cq, gq)
    lo = float(claimed.inf)
    for t in (0.1, 1.0, 5.0):
        w = max(lo, float(v)) + t
        TV, _ = bellman_optimality(m, np.array([0.0, w]))
        assert abs(TV[1] - w) > 1e-6


def test_shortest_path_gamma1_solution_set() -> None:
    for bq in (sp.Rational(1), sp.Rational(-3, 2), sp.Rational(7, 4)):
        assert sy.shortest_path_solutions(bq, 0, 1) == sp.Interval(bq, sp.oo)
        assert sy.shortest_path_solution_formula(bq, 0, 1) == sp.Interval(bq, sp.oo)
        m = shortest_path(gamma=1.0, b=float(bq))
        starts = np.linspace(-5, 5, 21)
        fp = fixed_points(m, starts)
        for pt in fp.points:
            assert _in_set(pt.V[1], sy.shortest_path_solutions(bq, 0, 1))
            for i in pt.starts:
                assert pt.V[1] == pytest.approx(max(starts[i], float(bq)))
    assert sy.shortest_path_solutions(1, sp.Rational(-1, 2), 1) == sp.FiniteSet(1)
    assert sy.shortest_path_solutions(1, sp.Rational(1, 2), 1) == sp.S.EmptySet
    assert sy.shortest_path_solution_formula(1, sp.Rational(-1, 2), 1) == sp.FiniteSet(1)
    assert sy.shortest_path_solution_formula(1, sp.Rational(1, 2), 1) == sp.S.EmptySet


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_blackmailer_value_and_H(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    g = 1.0 if seed % 3 == 0 else float(rng.uniform(0.3, 0.99))
    demands = np.sort(rng.uniform(0.01, 1.0, size=5))
    m = blackmailer(gamma=g, demands=demands)
    for i, av in enumerate(demands):
        pi = np.zeros((2, len(demands)))
        pi[:, i] = 1.0
        subs = {sy.gamma: g, sy.a: float(av)}
        assert value(m, pi)[1] == pytest.approx(_num(sy.blackmailer_value(), subs), rel=1e-9)
        for Kv in (1, 3, 16, 60):
            want = _num(sy.blackmailer_H(), {**subs, sy.K: Kv})
            assert state_hamiltonian(m, pi, Kv)[1] == pytest.approx(want, rel=1e-9, abs=1e-12)
        want = _num(sy.blackmailer_H_limit(), subs)
        assert state_hamiltonian(m, pi, None)[1] == pytest.approx(want, rel=1e-9)
        if g == 1.0:
            assert want == pytest.approx(-1.0)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_blackmailer_bellman_solutions(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    gq = sp.Integer(1) if seed % 2 == 0 else sp.Rational(int(rng.integers(3, 99)), 100)
    grid = sorted({int(k) for k in rng.integers(1, 21, size=4)} | {20})
    demands = [sp.Rational(k, 20) for k in grid]
    sol = sy.blackmailer_solutions(gq, demands)
    assert sol == sp.FiniteSet(1) == sy.blackmailer_solution_formula(gq, a_min=demands[0])
    m = blackmailer(gamma=float(gq), demands=np.array([float(d) for d in demands]))
    for V0 in (-3.0, 0.5, 4.0, 40.0):
        res = value_iteration(m, V0, max_iter=200_000)
        assert res.converged and res.V[1] == pytest.approx(1.0, abs=1e-7)
    # with the supremum over (0, 1] (demands arbitrarily close to 0):
    cont = sy.blackmailer_solutions(gq)
    assert cont == sy.blackmailer_solution_formula(gq)
    assert cont == (sp.Interval(1, sp.oo) if gq == 1 else sp.FiniteSet(1))


def _ray_policy(m, ray: int, n: int, j: int, then: str) -> np.ndarray:
    """Deterministic policy of "continue j steps from ring n on ray, then `then`"."""
    n_angles = len(m.info["angles"])
    pi = np.zeros((m.n_states, 2))
    pi[:, 0] = 1.0
    for i in range(j):
        s = 2 + (n - i) * n_angles + ray
        pi[s] = [0.0, 1.0]
    if j == n + 1 and then == "continue":
        pi[1] = [0.0, 1.0]
    return pi


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_stopping_ray_value_and_H(seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    g = 1.0 if seed % 3 == 0 else float(rng.uniform(0.3, 0.99))
    al, cv = float(rng.uniform(0.2, 0.9)), float(rng.uniform(0.2, 3.0))
    n_radii, n_angles = 5, 6
    m = optimal_stopping(gamma=g, alpha=al, c=cv, n_radii=n_radii, n_angles=n_angles,
                         r_min=float(rng.uniform(0.01, 0.2)))
    in_cone = m.info["in_cone"]
    radii = m.info["radii"]
    for ray in (0, 3):  # ray 0 lies in the cone, ray 3 (180 degrees) does not
        cone = bool(in_cone[2 + ray])
        assert cone == (ray == 0)
        n = int(rng.integers(0, n_radii))
        s = 2 + n * n_angles + ray
        for j, then in [(0, "stop"), (min(n, 2), "stop"), (n + 1, "stop"), (n + 1, "continue")]:
            pi = _ray_policy(m, ray, n, j, then)
            subs = {sy.gamma: g, sy.alpha: al, sy.c: cv, sy.x: float(radii[n])}
            want = _num(sy.stopping_continue_value(j, n, then, in_cone=cone), subs)
            assert value(m, pi)[s] == pytest.approx(want, rel=1e-9, abs=1e-12)
            for Kv in (1, 2, 4, 9):
                wantH = _num(sy.stopping_continue_H(j, n, Kv, then, in_cone=cone), subs)
                assert state_hamiltonian(m, pi, Kv)[s] == pytest.approx(wantH, rel=1e-9,
                                                                        abs=1e-12)


@pytest.mark.parametrize("gq", [sp.Integer(1), sp.Rational(9, 10), sp.Rational(1, 3)])
def test_stopping_fixed_points_along_ray(gq: sp.Expr) -> None:
    cq, aq = sp.Rational(3, 2), sp.Rational(1, 2)
    sol = sy.stopping_limit_solutions(gq, cq)
    assert sol == sy.stopping_limit_solution_formula(gq, cq)
    assert sol == (sp.Interval(-cq, sp.oo) if gq == 1 else sp.FiniteSet(0))
    m = optimal_stopping(gamma=float(gq), alpha=float(aq), c=float(cq), n_radii=6, n_angles=4,
                         r_min=0.1)
    radii = [sp.nsimplify(float(r)) for r in m.info["radii"]]
    for V0 in (-5.0, -1.0, 0.0, 2.0, 7.0):
        res = value_iteration(m, V0)
        assert res.converged
        vl = res.V[1]
        assert _in_set(vl, sol)
        for ray in range(4):
            cone = bool(m.info["in_cone"][2 + ray])
            want = sy.stopping_ring_values(sp.nsimplify(round(vl, 12)), radii, gq, cq, cone)
            got = [res.V[2 + n * 4 + ray] for n in range(6)]
            assert np.allclose(got, [float(w) for w in want], atol=1e-8)


def test_stopping_threshold_discrete() -> None:
    """Greedy rings at gamma < 1 continue iff continuing to the limit point costs <= c; the
    continuation radius tends to (1 - gamma alpha) c, not the paper's (1 - alpha) c."""
    ours, paper = sy.stopping_threshold()
    g, al, cv = 0.9, 0.5, 1.0
    thr = float(ours.subs({sy.gamma: g, sy.alpha: al, sy.c: cv}))
    assert thr == pytest.approx(0.55) and float(paper.subs({sy.alpha: al, sy.c: cv})) == 0.5
    r_min = 0.52 / 2**8  # ring 8 sits at 0.52: between (1 - alpha) c and (1 - gamma alpha) c
    m = optimal_stopping(gamma=g, alpha=al, c=cv, n_radii=10, n_angles=4, r_min=r_min)
    res = value_iteration(m, 0.0)
    ray = 2  # 180 degrees, outside the cone
    for n, r in enumerate(m.info["radii"]):
        cont = res.policy[2 + n * 4 + ray, 1] == 1.0
        v_cont = float(sy.stopping_continue_value(n + 1, n, "continue").subs(
            {sy.gamma: g, sy.alpha: al, sy.x: r}))
        assert cont == (v_cont >= -cv)
    assert res.policy[2 + 8 * 4 + ray, 1] == 1.0  # 0.52 > (1 - alpha) c, yet it continues
    ours1, _ = sy.stopping_threshold(discounted=False)
    assert ours1 == paper
