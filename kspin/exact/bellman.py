"""Bellman's optimality operator and value iteration (paper Sec. 2.1, eq. (4)).

``(T V)(s) = max_a { R[s, a] + gamma sum_s' P[s, a, s'] V(s') }`` on non-terminal states;
terminal states are held at ``V = 0`` (the paper's ``V(0) = 0``), which is what makes the
undiscounted problems of Fig. 1 well posed at the terminal state.

The audit of the paper's claims adds the tools to count fixed points without letting
tie-breaking decide:

* :func:`bellman_q`: the Q-values ``R + gamma P V`` inside eq. (4) for a given ``V``;
* :func:`greedy_sets` / :func:`greedy_mask`: the *set* of greedy actions per state (ties
  within ``TIE_TOL`` kept), :func:`tie_policy` the uniform policy over them;
* :func:`fixed_points`: value iteration from a grid of starts, limits grouped
  (:class:`FixedPointSet` of :class:`FixedPoint`, with counts);
* :func:`contraction_factor`: the measured max-norm Lipschitz constant of ``T`` on sampled
  pairs (``<= gamma`` by Banach's argument when ``gamma < 1``; 1 for the Fig. 1 examples);
  :func:`iteration_ratios`: the per-iteration ratios along one run.

The H-regularised iteration of Sec. 3.3 is in :mod:`kspin.exact.regularized`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mdp import TabularMDP, check_positive_int, invalid

__all__ = [
    "bellman_optimality",
    "bellman_q",
    "greedy_policy",
    "value_iteration",
    "ValueIterationResult",
    "TIE_TOL",
    "greedy_sets",
    "greedy_mask",
    "tie_policy",
    "FixedPoint",
    "FixedPointSet",
    "fixed_points",
    "group_limits",
    "ContractionEstimate",
    "contraction_factor",
    "iteration_ratios",
]


def check_values(mdp: TabularMDP, V: object, name: str = "V") -> np.ndarray:
    """``V`` as a float64 value vector of shape (S,) (a number: every state that value);
    anything else is a ``ValueError`` naming ``name`` and the accepted shape."""
    arr = np.asarray(V, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(mdp.n_states, float(arr))
    if arr.shape != (mdp.n_states,):
        raise invalid(name, got=f"shape {arr.shape}",
                      accepted=f"a number or shape (S,) = ({mdp.n_states},)")
    if not np.all(np.isfinite(arr)):
        raise invalid(name, got="non-finite entries", accepted="finite numbers")
    return arr


def bellman_q(mdp: TabularMDP, V: np.ndarray) -> np.ndarray:
    """The Q-values inside eq. (4): ``Q[s, a] = R[s, a] + gamma sum_s' P[s, a, s'] V[s']``.

    ``V`` shape (S,) -> ``Q`` shape (S, A), so that ``(T V)(s) = max_a Q[s, a]`` on
    non-terminal states and :func:`greedy_sets` of it are the greedy actions of ``V``. ``V``
    is used as given (no check, no terminal masking: :func:`bellman_optimality` and
    :func:`value_iteration` hold terminal states at 0 before calling it); for ``Q^pi`` of a
    policy see :func:`kspin.exact.q_value`.
    """
    return mdp.R + mdp.gamma * (mdp.P @ V)


def greedy_policy(Q: np.ndarray, atol: float = 1e-12) -> np.ndarray:
    """Deterministic greedy policy ``pi[s, a]`` (one-hot) of ``Q[s, a]``; ties: lowest index."""
    best = Q.max(axis=1, keepdims=True)
    idx = np.argmax(Q >= best - atol * np.maximum(1.0, np.abs(best)), axis=1)
    pi = np.zeros_like(Q)
    pi[np.arange(len(Q)), idx] = 1.0
    return pi


def bellman_optimality(mdp: TabularMDP, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One application of eq. (4): ``(T V, greedy policy of V)``; shapes (S,), (S, A)."""
    V = check_values(mdp, V)
    Q = bellman_q(mdp, np.where(mdp.terminal, 0.0, V))
    TV = np.where(mdp.terminal, 0.0, Q.max(axis=1))
    return TV, greedy_policy(Q)


@dataclass(frozen=True)
class ValueIterationResult:
    """What :func:`value_iteration` found.

    ``V``: the limit if ``converged``, else the last iterate (then ``message`` says why);
    ``policy``: a greedy (one-hot) policy of ``V``, ties broken toward the lowest action
    index; ``actions``: its action per state; ``greedy``: the *set* of greedy actions per
    state (:func:`greedy_sets`, tolerance :data:`TIE_TOL`), which is what to read where ties
    matter (at a fixed point several actions can be exactly greedy);
    ``n_iter``: iterations run; ``history``: iterates ``(n_iter + 1, S)`` if recorded.
    """

    V: np.ndarray
    policy: np.ndarray
    actions: np.ndarray
    n_iter: int
    converged: bool
    message: str
    history: np.ndarray | None = None
    greedy: tuple[tuple[int, ...], ...] = ()


def value_iteration(
    mdp: TabularMDP,
    V0: object = 0.0,
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    record: bool = False,
) -> ValueIterationResult:
    """Iterate ``V <- T V`` from ``V0`` until ``max|V_{n+1} - V_n| <= tol``.

    Works for ``gamma = 1`` too (terminal states held at 0). A run that hits ``max_iter``, or
    whose iterates blow up, returns ``converged=False`` with the reason in ``message``; its
    ``V`` is the last iterate, not a fixed point.
    """
    V = check_values(mdp, V0, "V0")
    if not tol > 0:
        raise invalid("tol", tol, "a number > 0")
    max_iter = check_positive_int("max_iter", max_iter)
    V = np.where(mdp.terminal, 0.0, V)
    hist = [V.copy()] if record else None
    converged, message, n = False, "", 0
    for n in range(1, max_iter + 1):
        V_new, _ = bellman_optimality(mdp, V)
        delta = float(np.max(np.abs(V_new - V)))
        V = V_new
        if hist is not None:
            hist.append(V.copy())
        if not np.all(np.isfinite(V)) or np.max(np.abs(V)) > 1e300:
            message = f"diverged: |V| exceeded 1e300 after {n} iterations"
            break
        if delta <= tol:
            converged, message = True, f"converged: max change {delta:.3g} <= tol after {n} iterations"
            break
    else:
        message = f"not converged: max_iter = {max_iter} reached, last max change {delta:.3g}"
    Q = bellman_q(mdp, np.where(np.isfinite(V), V, 0.0))
    pi = greedy_policy(Q)
    return ValueIterationResult(
        V=V, policy=pi, actions=np.argmax(pi, axis=1), n_iter=n, converged=converged,
        message=message, history=np.array(hist) if hist is not None else None,
        greedy=greedy_sets(Q),
    )


# ----------------------------------------------------------------------------------------
# greedy action sets, fixed points, contraction factor (audit of the paper's claims)
# ----------------------------------------------------------------------------------------

#: Two actions whose Q-values differ by at most ``TIE_TOL * max(1, |Q|)`` are both greedy.
#: Value iteration stops at ``max|V_{n+1} - V_n| <= tol`` (1e-10 by default), so a limit is
#: known to about ``tol * rho / (1 - rho)`` for a contraction rate ``rho``; 1e-7 is far
#: above that for every example here and far below their gaps.
TIE_TOL = 1e-7


def greedy_sets(Q: np.ndarray, tie_tol: float = TIE_TOL) -> tuple[tuple[int, ...], ...]:
    """The set of greedy actions of ``Q[s, a]`` at every state, shape-free: one tuple a state.

    ``A(s) = {a : Q[s, a] >= max_b Q[s, b] - tie_tol * max(1, |max_b Q[s, b]|)}``. Unlike
    :func:`greedy_policy` no tie is broken: at a fixed point several actions can be exactly
    greedy (the shortest path at ``V(1) = b``: stay and go; the blackmailer at ``gamma = 1``
    and ``V(1) = 1``: every demand). ``-inf`` entries are never greedy unless the whole row
    is ``-inf``.
    """
    mask = greedy_mask(Q, tie_tol)
    return tuple(tuple(int(a) for a in np.flatnonzero(row)) for row in mask)


def greedy_mask(Q: np.ndarray, tie_tol: float = TIE_TOL) -> np.ndarray:
    """Boolean ``(S, A)`` mask of :func:`greedy_sets` (vectorised)."""
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2:
        raise invalid("Q", got=f"shape {Q.shape}", accepted="shape (S, A)")
    if not tie_tol >= 0:
        raise invalid("tie_tol", tie_tol, "a number >= 0")
    best = Q.max(axis=1, keepdims=True)
    fin = np.isfinite(best)
    with np.errstate(invalid="ignore"):
        thr = np.where(fin, best - tie_tol * np.maximum(1.0, np.abs(np.where(fin, best, 0.0))),
                       best)
        return np.where(fin, Q >= thr, Q == best)


def tie_policy(sets: tuple[tuple[int, ...], ...], n_actions: int) -> np.ndarray:
    """``pi[s, a]`` uniform over the greedy set ``sets[s]`` of each state, shape (S, A)."""
    pi = np.zeros((len(sets), n_actions))
    for s, acts in enumerate(sets):
        pi[s, list(acts)] = 1.0 / len(acts)
    return pi


@dataclass(frozen=True)
class FixedPoint:
    """One distinct limit of value iteration.

    ``V``: the limit, shape (S,); ``greedy``: the greedy action set of every state at ``V``
    (:func:`greedy_sets`, ties kept); ``count``: how many starts reached it; ``starts``:
    their indices in the start grid.
    """

    V: np.ndarray
    greedy: tuple[tuple[int, ...], ...]
    count: int
    starts: tuple[int, ...]


@dataclass(frozen=True)
class FixedPointSet:
    """What :func:`fixed_points` found over a grid of starts.

    ``points``: the distinct limits (up to ``dist_tol``) with their greedy sets and counts,
    in order of first appearance; ``n_starts``: grid size; ``not_converged``:
    ``(start index, message)`` of every run that did not converge (those reach no point);
    ``terminal``: the terminal mask, so summaries can leave those states out.
    """

    points: tuple[FixedPoint, ...]
    n_starts: int
    not_converged: tuple[tuple[int, str], ...]
    terminal: np.ndarray

    @property
    def n_distinct(self) -> int:
        """Number of distinct limits."""
        return len(self.points)

    def policies(self) -> dict[tuple[tuple[int, ...], ...], int]:
        """Distinct greedy-set profiles of the non-terminal states -> number of starts."""
        out: dict[tuple[tuple[int, ...], ...], int] = {}
        live = np.flatnonzero(~self.terminal)
        for p in self.points:
            key = tuple(p.greedy[s] for s in live)
            out[key] = out.get(key, 0) + p.count
        return out

    @property
    def n_policies(self) -> int:
        """Number of distinct greedy-set profiles (non-terminal states) over converged starts."""
        return len(self.policies())

    def summary(self, max_points: int = 8) -> dict:
        """A JSON-ready digest: counts, the first limits, the distinct greedy profiles."""
        live = np.flatnonzero(~self.terminal)
        return {
            "n_starts": self.n_starts,
            "n_converged": self.n_starts - len(self.not_converged),
            "n_distinct_limits": self.n_distinct,
            "n_distinct_greedy": self.n_policies,
            "limits": [
                {"V_live": [float(v) for v in p.V[live][:6]], "count": p.count}
                for p in self.points[:max_points]
            ],
            "greedy_profiles": [
                {"greedy_sets": [list(a) for a in k[:6]], "count": n}
                for k, n in list(self.policies().items())[:max_points]
            ],
            "not_converged": [m for _, m in self.not_converged[:3]],
        }


def start_values(mdp: TabularMDP, V0_grid: object) -> list[np.ndarray]:
    """Parse a start grid: a 2-d array (n, S) gives rows; anything else is a sequence whose
    items are numbers (every state starts there) or arrays of shape (S,)."""
    if isinstance(V0_grid, np.ndarray) and V0_grid.ndim == 2:
        items = list(V0_grid)
    elif isinstance(V0_grid, np.ndarray) and V0_grid.ndim == 1:
        items = [float(x) for x in V0_grid]
    else:
        try:
            items = list(V0_grid)  # type: ignore[arg-type]
        except TypeError:
            raise invalid("V0_grid", V0_grid,
                          accepted="a sequence of numbers or of arrays of shape (S,) = "
                                   f"({mdp.n_states},), or an array (n, S)") from None
    if not items:
        raise invalid("V0_grid", got="no starts", accepted="at least one start")
    return [check_values(mdp, v, f"V0_grid[{i}]") for i, v in enumerate(items)]


def group_limits(
    limits: list[np.ndarray | None],
    greedy: list[tuple[tuple[int, ...], ...] | None],
    messages: list[str],
    terminal: np.ndarray,
    dist_tol: float,
) -> FixedPointSet:
    """Group converged runs into distinct points: same greedy sets and
    ``max|V - W| <= dist_tol * max(1, max|V|)``. ``limits[i] is None`` marks a run that did
    not converge (its message is kept)."""
    pts: list[dict] = []
    bad: list[tuple[int, str]] = []
    for i, (V, g) in enumerate(zip(limits, greedy, strict=True)):
        if V is None or g is None:
            bad.append((i, messages[i]))
            continue
        for p in pts:
            scale = max(1.0, float(np.max(np.abs(p["V"]))))
            if p["greedy"] == g and float(np.max(np.abs(p["V"] - V))) <= dist_tol * scale:
                p["starts"].append(i)
                break
        else:
            pts.append({"V": V, "greedy": g, "starts": [i]})
    return FixedPointSet(
        points=tuple(FixedPoint(V=p["V"], greedy=p["greedy"], count=len(p["starts"]),
                                starts=tuple(p["starts"])) for p in pts),
        n_starts=len(limits), not_converged=tuple(bad), terminal=np.asarray(terminal).copy(),
    )


def fixed_points(
    mdp: TabularMDP,
    V0_grid: object,
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    dist_tol: float = 1e-6,
    tie_tol: float = TIE_TOL,
) -> FixedPointSet:
    """Run :func:`value_iteration` from every start of ``V0_grid``; group the limits.

    Parameters
    ----------
    V0_grid : sequence of numbers or of arrays (S,), or an array (n, S)
        The starts. A number ``v`` starts every state at ``v`` (terminal states are held at
        0 anyway). A 1-d array is read as numbers, a 2-d array as rows.
    tol, max_iter : passed to :func:`value_iteration`.
    dist_tol : two limits are the same point when ``max|V - W| <= dist_tol * max(1, |V|)``.
    tie_tol : tolerance of :func:`greedy_sets` at each limit.

    Notes
    -----
    At ``gamma < 1`` the operator is a ``gamma``-contraction in the max norm, so every start
    reaches the same point (Banach); at ``gamma = 1`` it is only non-expansive and the
    examples of Fig. 1 have a continuum of fixed points.
    """
    limits: list[np.ndarray | None] = []
    greedy: list[tuple[tuple[int, ...], ...] | None] = []
    msgs: list[str] = []
    for V0 in start_values(mdp, V0_grid):
        res = value_iteration(mdp, V0, tol=tol, max_iter=max_iter)
        msgs.append(res.message)
        if res.converged:
            limits.append(res.V)
            greedy.append(greedy_sets(bellman_q(mdp, res.V), tie_tol))
        else:
            limits.append(None)
            greedy.append(None)
    return group_limits(limits, greedy, msgs, mdp.terminal, dist_tol)


@dataclass(frozen=True)
class ContractionEstimate:
    """Measured max-norm Lipschitz constant of the Bellman optimality operator ``T``.

    ``sup_ratio``: ``max`` over the sampled pairs of ``max|TV - TW| / max|V - W|``;
    ``ratios``: every sampled ratio, shape (n_pairs,); ``gamma``: the MDP's discount (the
    theoretical bound at ``gamma < 1``).
    """

    sup_ratio: float
    ratios: np.ndarray
    gamma: float


def contraction_factor(
    mdp: TabularMDP,
    rng: np.random.Generator,
    *,
    n_pairs: int = 2000,
    scale: float | None = None,
) -> ContractionEstimate:
    """``sup_{V != W} ||T V - T W||_inf / ||V - W||_inf`` over random pairs (terminal entries 0).

    Half the pairs are independent uniform draws on ``[-scale, scale]^S``; the other half
    are a uniform draw ``V`` and ``W = V + e`` with a small perturbation ``e`` (scale 1e-3
    of ``scale``) on one random state or on all, which probes the operator's local slope
    near each ``V``. ``scale`` defaults to ``10 max(1, R_max) / (1 - gamma)`` (``gamma < 1``)
    or ``10 max(1, R_max) S`` (``gamma = 1``). Theory: the ratio is ``<= gamma``; for the
    shortest path it equals ``gamma`` on pairs where staying is greedy for both.
    """
    if isinstance(n_pairs, bool) or not isinstance(n_pairs, (int, np.integer)) or n_pairs < 2:
        raise invalid("n_pairs", n_pairs, "an integer >= 2")
    S = mdp.n_states
    if scale is None:
        base = 10.0 * max(1.0, mdp.r_max)
        scale = base / (1.0 - mdp.gamma) if mdp.gamma < 1 else base * S
    if not scale > 0:
        raise invalid("scale", scale, "a number > 0")
    live = ~mdp.terminal
    ratios = np.empty(n_pairs)
    for i in range(n_pairs):
        V = np.where(live, rng.uniform(-scale, scale, S), 0.0)
        if i % 2 == 0:
            W = np.where(live, rng.uniform(-scale, scale, S), 0.0)
        else:
            e = np.zeros(S)
            if rng.random() < 0.5:
                e[rng.choice(np.flatnonzero(live))] = 1e-3 * scale * rng.uniform(-1, 1)
            else:
                e = np.where(live, 1e-3 * scale * rng.uniform(-1, 1, S), 0.0)
            W = V + e
        d = float(np.max(np.abs(V - W)))
        if d == 0.0:
            W = V.copy()
            W[np.flatnonzero(live)[0]] += 1e-3 * scale
            d = float(np.max(np.abs(V - W)))
        TV, _ = bellman_optimality(mdp, V)
        TW, _ = bellman_optimality(mdp, W)
        ratios[i] = float(np.max(np.abs(TV - TW))) / d
    return ContractionEstimate(sup_ratio=float(ratios.max()), ratios=ratios, gamma=mdp.gamma)


def iteration_ratios(history: np.ndarray, floor: float = 1e-8) -> np.ndarray:
    """``||V_{n+1} - V_n||_inf / ||V_n - V_{n-1}||_inf`` along recorded iterates (n_iter+1, S).

    Shape ``(n_iter - 1,)``; ``nan`` where the denominator is at most
    ``floor * max(1, max|V|)``: there the run has (nearly) stopped moving and the ratio of
    two rounding errors says nothing. At ``gamma < 1`` every finite entry is ``<= gamma``.
    """
    H = np.asarray(history, dtype=np.float64)
    if H.ndim != 2 or len(H) < 3:
        raise invalid("history", got=f"shape {H.shape}", accepted="shape (n, S) with n >= 3")
    if not floor >= 0:
        raise invalid("floor", floor, "a number >= 0")
    d = np.max(np.abs(np.diff(H, axis=0)), axis=1)
    thr = floor * max(1.0, float(np.max(np.abs(H))))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d[:-1] > thr, d[1:] / np.where(d[:-1] > thr, d[:-1], 1.0), np.nan)
