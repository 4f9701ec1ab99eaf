"""The paper's three examples of Fig. 1 (gamma = 1) and Fig. 5 / Appendix A (gamma < 1).

Each function returns a :class:`~kspin.exact.mdp.TabularMDP` with state 0 the terminal
state. The paper gives no numbers for b, c, alpha or gamma; the defaults below are ours and
are stated in each docstring.
"""

from __future__ import annotations

import math

import numpy as np

from .mdp import TabularMDP, check_positive_int, invalid

__all__ = ["shortest_path", "blackmailer", "optimal_stopping", "stopping_continue_radii"]

DISCOUNTED_GAMMA = 0.9


def _check_gamma(gamma: float) -> float:
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise invalid("gamma", gamma, "a number in (0, 1]") from None
    if not 0.0 < g <= 1.0:
        raise invalid("gamma", gamma, "a number in (0, 1]")
    return g


def _check_finite(name: str, x: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise invalid(name, x, "a finite number") from None
    if not math.isfinite(v):
        raise invalid(name, v, "a finite number")
    return v


def shortest_path(gamma: float = 1.0, b: float = 1.0, c: float | None = None) -> TabularMDP:
    """Fig. 1(a) / Fig. 5(a): the deterministic shortest-path problem.

    States: 0 (terminal), 1 (start). Actions at state 1: ``0 = "stay"`` (back to 1, reward
    ``c``), ``1 = "go"`` (to 0, reward ``b``).

    * Fig. 1(a), ``gamma = 1``: staying pays 0 (``c = 0``); Bellman's equation
      ``V(1) = max{V(1), b}`` is solved by every ``V(1) >= b``.
    * Fig. 5(a), ``gamma < 1``: staying pays ``c > (1 - gamma) b``; the paper claims every
      ``V(1) >= (b - c)/gamma`` solves ``V(1) = max{c + gamma V(1), b}`` (Appendix A).

    Defaults (ours): ``b = 1``; ``c = 0`` when ``gamma = 1``, else ``c = 0.5`` (which satisfies
    the paper's ``c > (1 - gamma) b`` for every ``gamma > 0.5``).
    """
    gamma = _check_gamma(gamma)
    b = _check_finite("b", b)
    if c is None:
        c = 0.0 if gamma == 1.0 else 0.5
    c = _check_finite("c", c)
    P = np.zeros((2, 2, 2))
    P[0, :, 0] = 1.0
    P[1, 0, 1] = 1.0
    P[1, 1, 0] = 1.0
    R = np.array([[0.0, 0.0], [c, b]])
    return TabularMDP(
        P, R, np.array([0.0, 1.0]), gamma, terminal=[0], name="shortest_path",
        state_labels=("0 (terminal)", "1"), action_labels=("stay", "go"),
        info={"b": b, "c": c, "figure": "Fig. 1(a)" if gamma == 1 else "Fig. 5(a)"},
    )


def blackmailer(gamma: float = 1.0, demands: np.ndarray | None = None) -> TabularMDP:
    """Fig. 1(b) / Fig. 5(b): the blackmailer's problem on a grid of demands in (0, 1].

    States: 0 (terminal: the victim refuses forever), 1 (start). Action ``i`` demands
    ``a = demands[i]``: reward ``a``; the victim refuses (to state 0) with probability ``a``
    and stays at 1 with probability ``1 - a``.

    The transition follows the paper's Bellman equation ``V(1) = max_a {a + (1 - a) V(1)}``
    (Sec. 1; ``a + gamma (1 - a) V(1)`` in Appendix A). The paper's prose says the victim
    "transits to state 1 with probability a", the opposite; the equation is what its analysis
    uses, so it is what we build. On a finite grid every demand is a real action; the
    paper's ``a -> 0`` policy is the smallest demand.

    Fig. 1(b)'s many fixed points (every ``V(1) >= 1``) need the supremum over all of
    ``(0, 1]``, approached as ``a -> 0`` and never attained. On any grid whose smallest demand
    is ``a_min > 0`` the Bellman operator contracts with factor ``1 - a_min`` even at
    ``gamma = 1``: the only fixed point is ``V(1) = 1``, where every demand is greedy
    (see ``docs/claims.md``).

    Defaults (ours): 20 demands ``0.05, 0.10, ..., 1.00``; Fig. 5 uses ``gamma = 0.9`` here.
    """
    gamma = _check_gamma(gamma)
    a = np.linspace(0.05, 1.0, 20) if demands is None else np.asarray(demands, dtype=np.float64)
    if a.ndim != 1 or a.size < 1:
        raise invalid("demands", got=f"shape {a.shape}", accepted="a non-empty 1-d array")
    if not np.all((a > 0) & (a <= 1)):
        raise invalid("demands", a.tolist(), "every demand in (0, 1]")
    A = a.size
    P = np.zeros((2, A, 2))
    P[0, :, 0] = 1.0
    P[1, :, 0] = a
    P[1, :, 1] = 1.0 - a
    R = np.zeros((2, A))
    R[1] = a
    return TabularMDP(
        P, R, np.array([0.0, 1.0]), gamma, terminal=[0], name="blackmailer",
        state_labels=("0 (terminal)", "1"), action_labels=tuple(f"a={x:g}" for x in a),
        info={"demands": a.copy(), "figure": "Fig. 1(b)" if gamma == 1 else "Fig. 5(b)"},
    )


def optimal_stopping(
    gamma: float = 1.0,
    alpha: float = 0.5,
    c: float = 1.0,
    *,
    n_radii: int = 8,
    n_angles: int = 12,
    r_min: float = 0.05,
    cone_halfwidth: float = math.pi / 6,
    cone_direction: float = 0.0,
) -> TabularMDP:
    """Fig. 1(c) / Fig. 5(c): optimal stopping in R^2 with a cone region C, discretised.

    The problem: at a point ``x != 0`` either stop (jump to the terminal point 0, reward
    ``-c``) or continue (move to ``alpha x``, reward ``-||x||``); inside the cone region C
    every action pays ``-c``. Without C, the optimal policy continues inside the sphere of
    radius ``(1 - alpha) c`` and stops outside it (paper, Sec. 1).

    Discretisation (exact on the grid, documented here because the paper gives none):

    * Continuing keeps ``x`` on its ray and scales the radius by ``alpha``, so points on the
      rays ``angle = 2 pi m / n_angles`` at radii ``r_n = r_min alpha^{-n}``,
      ``n = 0 .. n_radii - 1``, map exactly onto each other: ``alpha x`` of a grid point is the
      next grid point inward.
    * Continuing from the innermost ring (radius ``r_min``) leads to state 1, the point
      "``x -> 0`` but ``x != 0``": the limit of the infinite continuation, which never reaches
      the terminal point. There continuing costs ``||x|| = 0`` and stays; stopping pays ``-c``.
      This keeps the feature of the continuous problem that makes Bellman's equation at
      ``gamma = 1`` have many solutions, and drops the continuous tail
      ``r_min alpha / (1 - alpha)`` of the cost below the innermost ring.
    * A ray is in C when its angle is within ``cone_halfwidth`` of ``cone_direction``;
      continuing on such a ray pays ``-c`` (the paper: "within which an agent always receives
      a reward -c").
    * ``d0`` is uniform over the ring points.

    State 0 is the terminal point, state 1 the limit point, states ``2 + n * n_angles + m``
    the ring points. Actions: ``0 = "stop"``, ``1 = "continue"``. ``info`` holds the
    coordinates, radii and the cone mask. Defaults (ours): ``alpha = 0.5``, ``c = 1``
    (continuation region radius 0.5), 8 radii from 0.05 to 6.4, 12 rays, cone of half-width
    30 degrees around the positive x-axis (3 rays).
    """
    gamma = _check_gamma(gamma)
    alpha = _check_finite("alpha", alpha)
    if not 0.0 < alpha < 1.0:
        raise invalid("alpha", alpha, "a number in (0, 1)")
    c = _check_finite("c", c)
    if not c > 0:
        raise invalid("c", c, "a number > 0")
    n_radii = check_positive_int("n_radii", n_radii)
    n_angles = check_positive_int("n_angles", n_angles)
    r_min = _check_finite("r_min", r_min)
    if not r_min > 0:
        raise invalid("r_min", r_min, "a number > 0")
    cone_halfwidth = _check_finite("cone_halfwidth", cone_halfwidth)
    if not 0.0 <= cone_halfwidth <= math.pi:
        raise invalid("cone_halfwidth", cone_halfwidth, "a number in [0, pi]")
    radii = r_min * alpha ** (-np.arange(n_radii, dtype=np.float64))
    angles = 2 * np.pi * np.arange(n_angles) / n_angles
    dang = np.angle(np.exp(1j * (angles - cone_direction)))
    in_cone = np.abs(dang) <= cone_halfwidth + 1e-12
    S = 2 + n_radii * n_angles
    P = np.zeros((S, 2, S))
    R = np.zeros((S, 2))
    P[0, :, 0] = 1.0
    P[1, 0, 0] = 1.0
    R[1, 0] = -c
    P[1, 1, 1] = 1.0
    coords = np.zeros((S, 2))
    cone_state = np.zeros(S, dtype=bool)
    labels = ["0 (terminal)", "x->0"]
    for n in range(n_radii):
        for m in range(n_angles):
            s = 2 + n * n_angles + m
            coords[s] = radii[n] * np.array([np.cos(angles[m]), np.sin(angles[m])])
            cone_state[s] = in_cone[m]
            labels.append(f"r={radii[n]:.4g},deg={np.degrees(angles[m]):.0f}")
            P[s, 0, 0] = 1.0
            R[s, 0] = -c
            P[s, 1, 1 if n == 0 else s - n_angles] = 1.0
            R[s, 1] = -c if in_cone[m] else -radii[n]
    d0 = np.zeros(S)
    d0[2:] = 1.0 / (S - 2)
    return TabularMDP(
        P, R, d0, gamma, terminal=[0], name="optimal_stopping",
        state_labels=tuple(labels), action_labels=("stop", "continue"),
        info={"alpha": alpha, "c": c, "radii": radii, "angles": angles, "coords": coords,
              "in_cone": cone_state, "threshold": (1 - alpha) * c,
              "figure": "Fig. 1(c)" if gamma == 1 else "Fig. 5(c)"},
    )


def stopping_continue_radii(mdp: TabularMDP, pi: np.ndarray, ray: int) -> list[float]:
    """The radii of the rings where ``pi`` continues on ray ``ray`` of :func:`optimal_stopping`.

    ``mdp``: an :func:`optimal_stopping` MDP (its ``info`` has ``radii`` and ``angles``);
    ``pi``: a policy, shape (S, A), e.g. ``value_iteration(mdp).policy``; ``ray``: the ray
    index ``m`` in ``0 .. n_angles - 1`` (angle ``2 pi m / n_angles``). Returns ``r_n`` for
    every ring ``n`` (innermost first) whose point ``2 + n * n_angles + m`` has
    ``pi[s, continue] == 1``: the continuation region along that ray, to compare with the
    paper's radius ``(1 - alpha) c`` (Sec. 1; App. A (c): ``(1 - gamma alpha) c`` at
    ``gamma < 1``).
    """
    if mdp.name != "optimal_stopping" or "radii" not in mdp.info:
        raise invalid("mdp", mdp.name, "an optimal_stopping MDP")
    n_angles = len(mdp.info["angles"])
    if isinstance(ray, bool) or not isinstance(ray, int | np.integer) or not 0 <= ray < n_angles:
        raise invalid("ray", ray, f"an int in [0, {n_angles - 1}]")
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (mdp.n_states, mdp.n_actions):
        raise invalid("pi", got=f"shape {pi.shape}",
                      accepted=f"shape (S, A) = ({mdp.n_states}, {mdp.n_actions})")
    return [float(r) for n, r in enumerate(mdp.info["radii"])
            if pi[2 + n * n_angles + ray, 1] == 1.0]
