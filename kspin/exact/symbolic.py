"""Closed forms (sympy) for the three examples of Fig. 1 / Fig. 5 / Appendix A.

Everything here is an exact expression in the examples' parameters; ``tests/test_symbolic.py``
evaluates each one at random parameter values and compares it with the numeric code
(:func:`kspin.exact.value`, :func:`kspin.exact.state_hamiltonian`,
:func:`kspin.exact.bellman.value_iteration`) on the MDPs of :mod:`kspin.exact.examples`.

Notation. ``G_n(y) = sum_{k<n} y^k`` (:func:`geom`), ``= n`` at ``y = 1``. The per-state
Hamiltonian is the project's eq. (7) with ``d0 = delta_s``:
``H_K^pi(s) = -sum_{k<K} gamma^k E[R(mu_k) | s_0 = s] = -V_K^pi(s)``, limit ``-V^pi(s)``.

* Shortest path (Fig. 1(a) / 5(a)), state 1, policy "stay with probability p": reward
  ``r_p = p c + (1 - p) b``, ``H_K(1) = -r_p G_K(gamma p)``, ``V(1) = r_p / (1 - gamma p)``.
  Bellman: ``V = max(c + gamma V, b)``; at ``gamma < 1`` its only solution is
  ``max(b, c / (1 - gamma))`` (Appendix A says "any ``V(1) >= (b - c)/gamma``").
* Blackmailer (Fig. 1(b) / 5(b)), state 1, constant demand ``a``: ``H_K(1) = -a
  G_K(gamma (1 - a))``, ``V(1) = a / (1 - gamma (1 - a))`` (``= 1`` at ``gamma = 1`` for
  every ``a``; the paper's Sec. 3.3 says ``H(1) = -inf``). Bellman with the supremum over
  ``a in (0, 1]``: the right side is linear in ``a``, so ``sup = max(gamma V, 1)`` (the
  ``gamma V`` end is the limit ``a -> 0``, not attained); over a finite grid of demands it
  is the max over the grid.
* Optimal stopping (Fig. 1(c) / 5(c)) along one ray of the discretisation of
  :func:`kspin.exact.optimal_stopping`: ring ``n`` at radius ``x = r_min alpha^-n``; the
  ``i``-th step of continuing pays ``-x alpha^i`` (``-c`` on a ray in the cone); after
  ``n + 1`` steps the agent is at the limit point ``x -> 0`` where continuing pays 0.
  ``V(limit) = max(-c, gamma V(limit))``: ``{0}`` at ``gamma < 1``, ``[-c, inf)`` at
  ``gamma = 1``. In the continuous problem continuing forever from ``x`` costs
  ``x / (1 - gamma alpha)``, so the continuation region is ``||x|| <= (1 - gamma alpha) c``;
  the paper states ``(1 - alpha) c`` for both ``gamma = 1`` and ``gamma < 1``.
"""

from __future__ import annotations

import sympy as sp

from .mdp import invalid

__all__ = [
    "b", "c", "gamma", "a", "alpha", "p", "x", "K", "V",
    "geom",
    "geom_limit",
    "shortest_path_reward",
    "shortest_path_value",
    "shortest_path_H",
    "shortest_path_H_limit",
    "shortest_path_bellman_rhs",
    "shortest_path_solutions",
    "shortest_path_solution_formula",
    "appendix_a_claimed_solutions",
    "blackmailer_value",
    "blackmailer_H",
    "blackmailer_H_limit",
    "blackmailer_bellman_rhs",
    "blackmailer_solutions",
    "blackmailer_solution_formula",
    "stopping_continue_value",
    "stopping_continue_H",
    "stopping_limit_solutions",
    "stopping_limit_solution_formula",
    "stopping_ring_values",
    "stopping_threshold",
    "solve_bellman",
]

b, c, a, p, x, V = sp.symbols("b c a p x V", real=True)
gamma = sp.Symbol("gamma", positive=True)
alpha = sp.Symbol("alpha", positive=True)
K = sp.Symbol("K", integer=True, positive=True)


def geom(y: sp.Expr, n: sp.Expr) -> sp.Expr:
    """``G_n(y) = sum_{k<n} y^k = (1 - y^n)/(1 - y)``, ``n`` at ``y = 1``."""
    return sp.Piecewise((n, sp.Eq(y, 1)), ((1 - y**n) / (1 - y), True))


def geom_limit(y: sp.Expr) -> sp.Expr:
    """``lim_{n -> inf} G_n(y)`` for ``0 <= y <= 1``: ``1/(1 - y)``, ``oo`` at ``y = 1``."""
    return sp.Piecewise((sp.oo, sp.Eq(y, 1)), (1 / (1 - y), True))


def _signed_inf(r: sp.Expr) -> sp.Expr:
    """``sum_{k>=0} r`` for a constant ``r``: ``oo sign(r)`` (0 for ``r = 0``)."""
    return sp.Piecewise((0, sp.Eq(r, 0)), (sp.oo * sp.sign(r), True))


# ---------------------------------------------------------------------------------------
# shortest path
# ---------------------------------------------------------------------------------------

def shortest_path_reward(p_: sp.Expr = p) -> sp.Expr:
    """Expected reward at state 1 of "stay w.p. p, go w.p. 1 - p": ``p c + (1 - p) b``."""
    return p_ * c + (1 - p_) * b


def shortest_path_value(p_: sp.Expr = p) -> sp.Expr:
    """``V^pi(1) = r_p sum_k (gamma p)^k``: ``r_p/(1 - gamma p)``; ``gamma p = 1``: ``oo sign(c)``."""
    r = shortest_path_reward(p_)
    return sp.Piecewise((_signed_inf(r), sp.Eq(gamma * p_, 1)), (r / (1 - gamma * p_), True))


def shortest_path_H(p_: sp.Expr = p, K_: sp.Expr = K) -> sp.Expr:
    """``H_K(1) = -r_p G_K(gamma p)``: only paths that stay k times then act contribute."""
    return -shortest_path_reward(p_) * geom(gamma * p_, K_)


def shortest_path_H_limit(p_: sp.Expr = p) -> sp.Expr:
    """``lim_K H_K(1) = -V^pi(1)`` (finite unless ``gamma = p = 1`` and ``c != 0``)."""
    return -shortest_path_value(p_)


def shortest_path_bellman_rhs(V_: sp.Expr = V) -> sp.Expr:
    """Appendix A's right side ``max{c + gamma V(1), b}`` (Fig. 1(a): ``c = 0``, ``gamma = 1``)."""
    return sp.Max(c + gamma * V_, b)


def solve_bellman(rhs: sp.Expr, subs: dict) -> sp.Set:
    """``{V real : V = rhs(V)}`` with every parameter substituted (sympy ``solveset``)."""
    eq = rhs.subs(subs) - V
    free = eq.free_symbols - {V}
    if free:
        raise invalid("subs", got=f"no value for {sorted(map(str, free))}",
                      accepted="a value for every parameter")
    return sp.solveset(eq, V, sp.S.Reals)


def shortest_path_solutions(b_: object, c_: object, gamma_: object) -> sp.Set:
    """Solution set of ``V = max{c + gamma V, b}`` at given numbers, by ``solveset``."""
    return solve_bellman(shortest_path_bellman_rhs(), {b: b_, c: c_, gamma: gamma_})


def shortest_path_solution_formula(b_: object = b, c_: object = c, gamma_: object = gamma,
                                   discounted: bool | None = None) -> sp.Set:
    """The solution set by cases (derivation in the module docstring).

    ``gamma < 1``: ``{max(b, c/(1 - gamma))}`` (the stay branch ``V = c/(1 - gamma)`` is valid
    iff ``c/(1 - gamma) >= b``, the go branch ``V = b`` iff ``c + gamma b <= b``, i.e. iff
    ``c/(1 - gamma) <= b``: exactly one, or both with the same value). ``gamma = 1``:
    ``c = 0`` gives ``[b, oo)`` (Fig. 1(a)), ``c < 0`` gives ``{b}``, ``c > 0`` none.
    ``discounted`` selects the case when ``gamma_`` is a symbol.
    """
    g = sp.sympify(gamma_)
    disc = bool(g < 1) if discounted is None else discounted
    if disc:
        return sp.FiniteSet(sp.Max(b_, c_ / (1 - g)))
    cz = sp.sympify(c_)
    if cz == 0:
        return sp.Interval(b_, sp.oo)
    if cz.is_negative:
        return sp.FiniteSet(b_)
    if cz.is_positive:
        return sp.S.EmptySet
    raise invalid("c", c_, "a number (its sign decides the gamma = 1 case)")


def appendix_a_claimed_solutions(b_: object = b, c_: object = c,
                                 gamma_: object = gamma) -> sp.Set:
    """Appendix A (a): "any ``V(1) >= (b - c)/gamma`` is a solution"."""
    return sp.Interval((sp.sympify(b_) - c_) / gamma_, sp.oo)


# ---------------------------------------------------------------------------------------
# blackmailer
# ---------------------------------------------------------------------------------------

def blackmailer_value(a_: sp.Expr = a) -> sp.Expr:
    """``V(1)`` of the constant demand ``a``: ``a / (1 - gamma (1 - a))`` (``= 1`` at gamma = 1)."""
    return a_ / (1 - gamma * (1 - a_))


def blackmailer_H(a_: sp.Expr = a, K_: sp.Expr = K) -> sp.Expr:
    """``H_K(1) = -a G_K(gamma (1 - a))``; at ``gamma = 1``: ``-(1 - (1 - a)^K)``, in (-1, 0)."""
    return -a_ * geom(gamma * (1 - a_), K_)


def blackmailer_H_limit(a_: sp.Expr = a) -> sp.Expr:
    """``lim_K H_K(1) = -a / (1 - gamma (1 - a))``: ``-1`` at ``gamma = 1`` (finite; not -inf)."""
    return -a_ * geom_limit(gamma * (1 - a_))


def blackmailer_bellman_rhs(demands: object | None = None, V_: sp.Expr = V) -> sp.Expr:
    """``sup_a {a + gamma (1 - a) V}``: over ``a in (0, 1]`` (``demands=None``) it is
    ``max(gamma V, 1)`` (linear in ``a``; the ``a -> 0`` end is not attained); over a finite
    list of demands it is the max over the list, attained at its smallest or largest demand
    (linearity again), so only those two branches are built."""
    if demands is None:
        return sp.Max(gamma * V_, 1)
    ds = [sp.nsimplify(d) for d in demands]
    # linear in a: the max over the list is attained at its smallest or largest demand
    return sp.Max(*[d + gamma * (1 - d) * V_ for d in (min(ds), max(ds))])


def blackmailer_solutions(gamma_: object, demands: object | None = None) -> sp.Set:
    """Solution set of ``V(1) = sup_a {a + gamma (1 - a) V(1)}`` by ``solveset``."""
    return solve_bellman(blackmailer_bellman_rhs(demands), {gamma: gamma_})


def blackmailer_solution_formula(gamma_: object, a_min: object | None = None) -> sp.Set:
    """By cases: ``gamma < 1``: ``{1}``. ``gamma = 1``: ``[1, oo)`` with the supremum over
    ``(0, 1]`` (``a_min=None``, the paper's Fig. 1(b)); ``{1}`` when the smallest demand
    ``a_min > 0`` is attained (then ``V > 1`` gives ``max_a = V - a_min (V - 1) < V``)."""
    g = sp.sympify(gamma_)
    if g < 1 or a_min is not None:
        return sp.FiniteSet(1)
    return sp.Interval(1, sp.oo)


# ---------------------------------------------------------------------------------------
# optimal stopping along one ray
# ---------------------------------------------------------------------------------------

def stopping_continue_value(j: object, n: object, then: str = "stop",
                            in_cone: bool = False) -> sp.Expr:
    """``V`` at ring ``n`` (radius ``x``) of "continue ``j`` steps, then ``then``".

    Step ``i`` of continuing pays ``-x alpha^i`` (``-c`` in the cone), so ``j`` steps cost
    ``x G_j(gamma alpha)`` (``c G_j(gamma)``). ``j <= n``: then stop at ring ``n - j``
    (``-gamma^j c``). ``j = n + 1`` reaches the limit point; ``then="stop"`` pays
    ``-gamma^{n+1} c`` there, ``then="continue"`` stays forever at 0 cost.
    """
    j, n = sp.sympify(j), sp.sympify(n)
    if then not in ("stop", "continue"):
        raise invalid("then", then, "'stop' or 'continue'")
    cost = c * geom(gamma, j) if in_cone else x * geom(gamma * alpha, j)
    if then == "continue":
        if j != n + 1:
            raise invalid("j", j, f"n + 1 = {n + 1} (the limit point) with then='continue' "
                                  "(forever)")
        return -cost
    return -cost - gamma**j * c


def stopping_continue_H(j: object, n: object, K_: sp.Expr = K, then: str = "stop",
                        in_cone: bool = False) -> sp.Expr:
    """``H_K`` at ring ``n`` of "continue ``j`` steps, then ``then``": the first ``K``
    rewards of that deterministic path, negated. ``K -> oo`` gives ``-V``."""
    j, n = sp.sympify(j), sp.sympify(n)
    step = (lambda m: c * geom(gamma, m)) if in_cone else (lambda m: x * geom(gamma * alpha, m))
    if then == "continue":
        if j != n + 1:
            raise invalid("j", j, f"n + 1 = {n + 1} (the limit point) with then='continue' "
                                  "(forever)")
        return sp.Piecewise((step(K_), K_ <= j), (step(j), True))
    return sp.Piecewise((step(K_), K_ <= j), (step(j) + gamma**j * c, True))


def stopping_limit_solutions(gamma_: object, c_: object) -> sp.Set:
    """``{V : V = max(-c, gamma V)}`` at the limit point, by ``solveset`` at given numbers:
    ``{0}`` (gamma < 1), ``[-c, oo)`` (gamma = 1)."""
    return sp.solveset(sp.Max(-sp.sympify(c_), sp.sympify(gamma_) * V) - V, V, sp.S.Reals)


def stopping_limit_solution_formula(gamma_: object, c_: object = c) -> sp.Set:
    """The same by cases: ``V > 0`` gives ``gamma V < V``, ``V < 0`` gives ``gamma V > V``
    when ``gamma < 1``, so ``{0}``; at ``gamma = 1``, ``V = max(-c, V)`` iff ``V >= -c``."""
    if sp.sympify(gamma_) < 1:
        return sp.FiniteSet(0)
    return sp.Interval(-sp.sympify(c_), sp.oo)


def stopping_ring_values(V_limit: object, radii: list, gamma_: object, c_: object,
                         in_cone: bool = False) -> list[sp.Expr]:
    """Ring values of a fixed point along one ray, given ``V(limit)``: back-substitution
    ``V(r_n) = max(-c, -cost_n + gamma V(r_{n-1}))`` with ``V(r_{-1}) = V(limit)`` and
    ``cost_n = r_n`` (``c`` in the cone). Each Bellman fixed point is determined by
    ``V(limit)``."""
    out = []
    prev = sp.sympify(V_limit)
    for r in radii:
        cost = c_ if in_cone else r
        prev = sp.Max(-c_, -cost + gamma_ * prev)
        out.append(prev)
    return out


def stopping_threshold(discounted: bool = True) -> tuple[sp.Expr, sp.Expr]:
    """Continuous problem: the radius where continuing forever (cost ``x/(1 - gamma alpha)``)
    and stopping (cost ``c``) tie, and the paper's ``(1 - alpha) c``. Returns
    ``(ours, paper's)``; ``discounted=False`` substitutes ``gamma = 1``."""
    ours = sp.solve(sp.Eq(x / (1 - gamma * alpha), c), x)[0]
    if not discounted:
        ours = ours.subs(gamma, 1)
    return sp.simplify(ours), (1 - alpha) * c
