"""Tabular MDPs and policies: the one array convention of ``kspin.exact``.

Conventions (stated once, checked here at the boundary, relied on everywhere else):

* ``P[s, a, s']``: transition probabilities, shape ``(S, A, S)``; every row ``P[s, a, :]``
  sums to 1.
* ``R[s, a]``: expected immediate reward, shape ``(S, A)``. A reward ``R[s, a, s']`` of shape
  ``(S, A, S)`` is accepted and reduced with ``P``: ``R[s, a] = sum_s' P[s, a, s'] R[s, a, s']``
  (paper, text after eq. (3)); the unreduced array is kept as ``R_sas`` for samplers.
* ``d0[s]``: initial-state distribution, shape ``(S,)``.
* ``gamma`` in ``(0, 1]``.
* Terminal states are absorbing (``P[t, a, t] = 1``) with zero reward.
* Policies are arrays ``pi[s, a]`` of shape ``(S, A)``, rows on the simplex.
* All exact code computes in float64.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kspin.validation import invalid

PROB_TOL = 1e-9

__all__ = [
    "TabularMDP",
    "softmax_policy",
    "validate_policy",
    "validate_logits",
    "random_mdp",
    "check_positive_int",
    "invalid",
    "PROB_TOL",
]



def _as_float_array(name: str, x: object) -> np.ndarray:
    try:
        arr = np.array(x, dtype=np.float64)  # a copy: the MDP freezes its arrays
    except (TypeError, ValueError) as exc:
        raise invalid(name, got=f"a value of type {type(x).__name__} ({exc})",
                      accepted="an array of real numbers") from None
    if not np.all(np.isfinite(arr)):
        raise invalid(name, got="non-finite entries (NaN or inf)", accepted="finite numbers")
    return arr


def check_positive_int(name: str, v: object) -> int:
    """``v`` as an ``int`` if it is an integer >= 1 (bools refused), else a ``ValueError``."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise invalid(name, v, "an integer >= 1")
    return int(v)


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A finite MDP ``<S, A, P, R, gamma>`` with initial distribution ``d0``.

    Parameters
    ----------
    P : array (S, A, S)
        ``P[s, a, s']``, rows sum to 1 (tolerance 1e-9), no negative entries.
    R : array (S, A) or (S, A, S)
        Expected reward ``R[s, a]``, or ``R[s, a, s']`` reduced with ``P``.
    d0 : array (S,)
        Initial-state distribution, sums to 1.
    gamma : float in (0, 1]
        Discount factor.
    terminal : None, bool mask (S,) or iterable of state indices
        Absorbing zero-reward states. ``None`` infers them: every state that is absorbing
        under every action with zero reward. Given explicitly, each must satisfy that rule.
    name : str, optional
        Used in messages and reports.
    state_labels, action_labels : optional sequences of str, for reports and figures.
    info : dict, optional
        Free-form description of a built-in MDP (layout, coordinates, parameters).

    Raises
    ------
    ValueError
        Naming the field and the rule it breaks.
    """

    P: np.ndarray
    R: np.ndarray
    d0: np.ndarray
    gamma: float
    terminal: np.ndarray | None = None
    name: str | None = None
    state_labels: tuple[str, ...] | None = None
    action_labels: tuple[str, ...] | None = None
    R_sas: np.ndarray | None = field(default=None, repr=False)
    info: dict | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        P = _as_float_array("P", self.P)
        if P.ndim != 3 or P.shape[0] != P.shape[2] or P.shape[0] < 1 or P.shape[1] < 1:
            raise invalid("P", got=f"shape {P.shape}", accepted="shape (S, A, S) with S, A >= 1")
        S, A = P.shape[0], P.shape[1]
        if np.any(P < 0):
            s, a, s2 = np.argwhere(P < 0)[0]
            raise invalid("P", got=f"P[{s}, {a}, {s2}] = {P[s, a, s2]:.3g}",
                          accepted="probabilities >= 0")
        row = P.sum(axis=2)
        bad = np.abs(row - 1.0) > PROB_TOL
        if np.any(bad):
            s, a = np.argwhere(bad)[0]
            raise invalid("P", got=f"row P[{s}, {a}, :] summing to {row[s, a]:.12g}",
                          accepted=f"every row P[s, a, :] summing to 1 (tolerance {PROB_TOL:g})")
        R = _as_float_array("R", self.R)
        R_sas = None
        if R.shape == (S, A, S):
            R_sas = R
            R = np.einsum("ijk,ijk->ij", P, R)
        elif R.shape != (S, A):
            raise invalid("R", got=f"shape {R.shape}",
                          accepted=f"shape (S, A) = {(S, A)} or (S, A, S) = {(S, A, S)}")
        d0 = _as_float_array("d0", self.d0)
        if d0.shape != (S,):
            raise invalid("d0", got=f"shape {d0.shape}", accepted=f"shape (S,) = ({S},)")
        if np.any(d0 < 0):
            s = int(np.argmin(d0))
            raise invalid("d0", got=f"d0[{s}] = {d0[s]:.3g}", accepted="probabilities >= 0")
        if abs(d0.sum() - 1.0) > PROB_TOL:
            raise invalid("d0", got=f"entries summing to {d0.sum():.12g}",
                          accepted=f"entries summing to 1 (tolerance {PROB_TOL:g})")
        try:
            gamma = float(self.gamma)
        except (TypeError, ValueError):
            raise invalid("gamma", self.gamma, "a number in (0, 1]") from None
        if not (0.0 < gamma <= 1.0):
            raise invalid("gamma", gamma, "a number in (0, 1]")

        absorbing_zero = np.all(np.isclose(P[np.arange(S), :, np.arange(S)], 1.0, atol=PROB_TOL),
                                axis=1) & np.all(R == 0.0, axis=1)
        if self.terminal is None:
            term = absorbing_zero.copy()
        else:
            t = np.asarray(self.terminal)
            if t.dtype == bool:
                if t.shape != (S,):
                    raise invalid("terminal", got=f"a boolean mask of shape {t.shape}",
                                  accepted=f"a boolean mask of shape ({S},)")
                term = t.copy()
            else:
                idx = np.atleast_1d(t).astype(np.int64)
                if np.any((idx < 0) | (idx >= S)):
                    raise invalid("terminal", got=f"state indices {idx.tolist()}",
                                  accepted=f"state indices in [0, {S - 1}]")
                term = np.zeros(S, dtype=bool)
                term[idx] = True
            not_ok = term & ~absorbing_zero
            if np.any(not_ok):
                raise invalid("terminal",
                              got=f"states {np.flatnonzero(not_ok).tolist()}, which are not "
                                  "absorbing with zero reward",
                              accepted="terminal states absorbing (P[t, a, t] = 1 for every a) "
                                       "with zero reward")
        for lab, n, nm in ((self.state_labels, S, "state_labels"),
                           (self.action_labels, A, "action_labels")):
            if lab is not None and len(lab) != n:
                raise invalid(nm, got=f"{len(lab)} labels",
                              accepted=f"{n} labels, one per {nm[:-7]}")
        for arr in (P, R, d0, term):
            arr.setflags(write=False)
        if R_sas is not None:
            R_sas.setflags(write=False)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "R_sas", R_sas)
        object.__setattr__(self, "d0", d0)
        object.__setattr__(self, "gamma", gamma)
        object.__setattr__(self, "terminal", term)
        if self.state_labels is not None:
            object.__setattr__(self, "state_labels", tuple(self.state_labels))
        if self.action_labels is not None:
            object.__setattr__(self, "action_labels", tuple(self.action_labels))

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    @property
    def r_max(self) -> float:
        """``max |R[s, a]|``: the reward scale in the truncation bounds."""
        return float(np.max(np.abs(self.R)))

    def with_gamma(self, gamma: float) -> TabularMDP:
        """The same MDP with another discount factor."""
        return TabularMDP(
            self.P, self.R if self.R_sas is None else self.R_sas, self.d0, gamma,
            terminal=self.terminal, name=self.name, state_labels=self.state_labels,
            action_labels=self.action_labels, info=self.info,
        )

    def with_d0(self, d0: np.ndarray) -> TabularMDP:
        """The same MDP started from another initial distribution."""
        return TabularMDP(
            self.P, self.R if self.R_sas is None else self.R_sas, d0, self.gamma,
            terminal=self.terminal, name=self.name, state_labels=self.state_labels,
            action_labels=self.action_labels, info=self.info,
        )

    def __repr__(self) -> str:
        nm = f"{self.name!r}, " if self.name else ""
        return (f"TabularMDP({nm}S={self.n_states}, A={self.n_actions}, gamma={self.gamma:g}, "
                f"terminal={np.flatnonzero(self.terminal).tolist()})")


def validate_policy(mdp: TabularMDP, pi: object, name: str = "pi") -> np.ndarray:
    """Check ``pi[s, a]`` has shape (S, A), entries >= 0, rows summing to 1; return float64."""
    arr = _as_float_array(name, pi)
    if arr.shape != (mdp.n_states, mdp.n_actions):
        raise invalid(name, got=f"shape {arr.shape}",
                      accepted=f"shape (S, A) = {(mdp.n_states, mdp.n_actions)}")
    if np.any(arr < 0):
        s, a = np.argwhere(arr < 0)[0]
        raise invalid(name, got=f"{name}[{s}, {a}] = {arr[s, a]:.3g}",
                      accepted="probabilities >= 0")
    rs = arr.sum(axis=1)
    bad = np.abs(rs - 1.0) > PROB_TOL
    if np.any(bad):
        s = int(np.flatnonzero(bad)[0])
        raise invalid(name, got=f"row {s} summing to {rs[s]:.12g}",
                      accepted=f"every row {name}[s, :] summing to 1 (tolerance {PROB_TOL:g})")
    return arr


def validate_logits(mdp: TabularMDP, theta: object, name: str = "theta") -> np.ndarray:
    """Check softmax logits ``theta[s, a]`` have shape (S, A) and are finite."""
    arr = _as_float_array(name, theta)
    if arr.shape != (mdp.n_states, mdp.n_actions):
        raise invalid(name, got=f"shape {arr.shape}",
                      accepted=f"shape (S, A) = {(mdp.n_states, mdp.n_actions)}")
    return arr


def softmax_policy(theta: object) -> np.ndarray:
    """``pi[s, a] = exp(theta[s, a]) / sum_b exp(theta[s, b])`` for logits of shape (S, A)."""
    th = _as_float_array("theta", theta)
    if th.ndim != 2 or th.shape[1] < 1:
        raise invalid("theta", got=f"shape {th.shape}", accepted="shape (S, A) with A >= 1")
    z = th - th.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def random_mdp(
    n_states: int,
    n_actions: int,
    gamma: float,
    rng: np.random.Generator,
    *,
    n_terminal: int = 0,
    sparsity: float = 0.0,
) -> TabularMDP:
    """A random MDP for tests and studies: Dirichlet rows, normal rewards, random ``d0``.

    ``n_terminal`` of the states (the last ones) are made absorbing with zero reward;
    ``sparsity`` in [0, 1) zeroes that fraction of transition entries (each row keeps one).
    """
    if n_states < 1 or n_actions < 1:
        raise invalid("n_states, n_actions", got=f"{n_states!r}, {n_actions!r}",
                      accepted="integers >= 1")
    if not 0 <= n_terminal < n_states:
        raise invalid("n_terminal", n_terminal, f"an integer in [0, {n_states - 1}]")
    if not 0.0 <= sparsity < 1.0:
        raise invalid("sparsity", sparsity, "a number in [0, 1)")
    P = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))
    if sparsity > 0:
        mask = rng.random(P.shape) >= sparsity
        keep = rng.integers(n_states, size=(n_states, n_actions))
        mask[np.arange(n_states)[:, None], np.arange(n_actions)[None, :], keep] = True
        P = P * mask
        P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(n_states, n_actions))
    for t in range(n_states - n_terminal, n_states):
        P[t] = 0.0
        P[t, :, t] = 1.0
        R[t] = 0.0
    d0 = rng.dirichlet(np.ones(n_states))
    return TabularMDP(P, R, d0, gamma, name=f"random({n_states}x{n_actions})")
