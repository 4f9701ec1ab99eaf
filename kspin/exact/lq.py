"""Closed forms for Theorem 2 and Corollaries 2-3 on a scalar linear-quadratic (LQ) system.

The deterministic-policy results of the paper (Sec. 4.2, eq. (16); App. D.3-D.5, eqs.
(28)-(30), (33)-(38)) need continuous actions.  The smallest system where every object of
those statements has a closed form is the scalar LQ system

    s_{k+1} = A s_k + B a_k + w_k,          w_k ~ N(0, sigma_w^2)   (i.i.d.)
    r_k     = -(q s_k^2 + rho a_k^2)
    a_k     = theta s_k + delta eps_k,      eps_k ~ N(0, 1)          (i.i.d.)
    s_0     ~ N(m0, v0)

i.e. the deterministic linear policy eta_theta(s) = theta s explored with Gaussian noise of
standard deviation delta: this Gaussian policy is the paper's pi~_{theta,delta}.  With
delta = 0 it is the deterministic policy itself.  Rewards depend on the state only through
second moments, so s_0 enters every formula through M0 = E[s_0^2] = m0^2 + v0 (a non-zero
mean is allowed).

Notation used in every docstring below (all scalars):

    F  = A + B theta            closed-loop gain,     f = F^2,  f' = df/dtheta = 2 B F
    x  = gamma f                per-step discounted growth of E[s^2]
    c  = B^2 delta^2 + sigma_w^2    variance injected per step
    kappa = q + rho theta^2     cost per unit E[s^2]:  -E[r_k] = kappa M_k + rho delta^2
    M_k = E[s_k^2] = f^k M0 + c G_k(f),       M_{k+1} = f M_k + c
    G_n(y) = sum_{j<n} y^j = (1 - y^n)/(1 - y)      (G_n(1) = n),   G_inf(y) = 1/(1-y)
    T_n = gamma^n G_n(f)
    Sigma_K = sum_{k<K} gamma^k G_k(f) = gamma/(1-gamma) * (G_{K-1}(x) - T_{K-1})

The Hamiltonian truncated at K (eq. (7) of the paper, H = -J) is the *cost*

    H_K(theta) = -sum_{k<K} gamma^k E[r_k] = kappa (M0 G_K(x) + c Sigma_K) + rho delta^2 G_K(gamma)

and J(theta) = -lim_K H_K = -[kappa W + rho delta^2/(1-gamma)] with
W = sum_k gamma^k M_k = (M0 + c gamma/(1-gamma)) / (1 - x), which needs x < 1 (the
"stability" condition gamma (A + B theta)^2 < 1 used by every infinite-horizon quantity).

Results (derived in docs/lq_and_variance.md, checked in tests/test_lq.py):

* Corollary 2 (K -> inf).  With Q = Q^{pi~} of the *noisy* policy and d the *unnormalised*
  discounted state occupancy of the *noisy* policy (Silver et al. 2014, rho^mu),
      lim_K dH_K/dtheta = -dJ/dtheta = -E_{s~d}[dQ/da(s, theta s) * s]
                        = 2 (rho theta + gamma P B F) W,       P = kappa / (1 - x),
  exactly, for every delta (Stein's lemma is exact because dQ/da is affine in a).
  The last line of the paper's eq. (35) takes the expectation over s ~ d0 instead; that
  is 2 (rho theta + gamma P B F) M0, wrong by the factor M0 / W (right sign only because
  theta is a scalar).  Normalising d (the "s ~ d_theta" of eq. (29) read as a probability)
  is wrong by the factor (1 - gamma).
* Truncation error: |dH_K/dtheta - dH_inf/dtheta| ~ C K^p r^K with
  r = max(gamma, gamma F^2) when c > 0 and p = 0 if F^2 < 1, p = 1 if F^2 > 1, p = 2 if
  F^2 = 1; when c = 0 (no noise at all), r = gamma F^2 and p = 1.  (Not "K gamma^K" in
  general: the stationary noise keeps paying kappa c / (1 - f) per step, which decays
  like gamma^K alone.)  See `lq_truncation_rate`.
* Corollary 3 (delta -> 0).  H_K depends on delta only through c (affine) and the
  theta-free term rho delta^2 G_K(gamma), so
      dH_K/dtheta(delta) - dH_K/dtheta(0) = B^2 delta^2 (2 rho theta Sigma_K + kappa dSigma_K/dtheta)
  exactly: the limit holds with rate exactly delta^2 (`lq_delta_coefficient`), for every
  K including K = inf.  The Monte Carlo estimator of eq. (16) has no delta -> 0 limit: its
  score (a - theta s) s / delta^2 = eps s / delta blows up, its variance grows like 1/delta^2.

All functions take plain floats (``theta``, ``K``) and return floats, except the Monte Carlo
estimator, which uses a seeded ``numpy.random.Generator``.  ``K`` may be ``math.inf`` in
the closed forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .mdp import invalid

__all__ = [
    "LQSystem",
    "lq_second_moment",
    "lq_hamiltonian",
    "lq_grad_hamiltonian",
    "lq_return",
    "lq_grad_return",
    "lq_value_coefficients",
    "lq_value",
    "lq_q_function",
    "lq_dq_da",
    "lq_dpg",
    "lq_truncation_rate",
    "lq_measured_truncation_rate",
    "lq_delta_coefficient",
    "lq_mc_grad_hamiltonian",
    "lq_sample_trajectories",
    "lq_report",
]


# ----------------------------------------------------------------------------------------
# the system
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LQSystem:
    """Scalar LQ system ``s' = A s + B a + w``, reward ``-(q s^2 + rho a^2)``, policy
    ``a = theta s + delta eps`` (theta is the argument of the functions, not a field).

    Fields (all floats): ``A``, ``B`` (any finite value), ``q >= 0``, ``rho >= 0``,
    ``sigma_w >= 0`` (std of the process noise), ``delta >= 0`` (std of the exploration
    noise; 0 = deterministic policy), ``m0`` (finite) and ``v0 >= 0`` (mean and variance of
    s_0), ``gamma`` in (0, 1).  Raises ``ValueError`` naming the field and its range.
    """

    A: float = 0.9
    B: float = 1.0
    q: float = 1.0
    rho: float = 0.5
    sigma_w: float = 0.3
    delta: float = 0.2
    m0: float = 1.0
    v0: float = 0.25
    gamma: float = 0.9

    def __post_init__(self) -> None:
        for fld in fields(self):
            val = getattr(self, fld.name)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
                raise invalid(f"LQSystem.{fld.name}", val, "a real number")
            val = float(val)
            if not math.isfinite(val):
                raise invalid(f"LQSystem.{fld.name}", val, "a finite number")
            object.__setattr__(self, fld.name, val)
        for name in ("q", "rho", "sigma_w", "delta", "v0"):
            if getattr(self, name) < 0.0:
                raise invalid(f"LQSystem.{name}", getattr(self, name), "a number >= 0")
        if not 0.0 < self.gamma < 1.0:
            raise invalid("LQSystem.gamma", self.gamma, "a number in (0, 1)")

    # derived quantities -----------------------------------------------------------------
    @property
    def M0(self) -> float:
        """E[s_0^2] = m0^2 + v0."""
        return self.m0**2 + self.v0

    @property
    def c(self) -> float:
        """Variance injected per step, c = B^2 delta^2 + sigma_w^2."""
        return self.B**2 * self.delta**2 + self.sigma_w**2

    def closed_loop(self, theta: float) -> float:
        """F = A + B theta."""
        return self.A + self.B * _check_theta(theta)

    def is_stable(self, theta: float) -> bool:
        """gamma (A + B theta)^2 < 1: the infinite-horizon quantities are finite."""
        return self.gamma * self.closed_loop(theta) ** 2 < 1.0

    def require_stable(self, theta: float) -> None:
        x = self.gamma * self.closed_loop(theta) ** 2
        if not x < 1.0:
            raise invalid("theta", got=f"{theta!r}, which is not stabilising: "
                                      f"gamma*(A+B*theta)^2 = {x:.6g} >= 1, so J, Q, V and the "
                                      "DPG are infinite (finite-K quantities still exist)",
                          accepted="a stabilising theta, gamma*(A+B*theta)^2 < 1")


def _check_theta(theta: float) -> float:
    if isinstance(theta, bool) or not isinstance(theta, (int, float, np.integer, np.floating)):
        raise invalid("theta", theta, "a real number")
    theta = float(theta)
    if not math.isfinite(theta):
        raise invalid("theta", theta, "a finite number")
    return theta


def _check_K(K: float, allow_inf: bool = True) -> float | int:
    if isinstance(K, bool):
        raise invalid("K", K, "a non-negative integer or math.inf")
    if allow_inf and isinstance(K, float) and K == math.inf:
        return math.inf
    if isinstance(K, (int, np.integer)) and K >= 0:
        return int(K)
    if isinstance(K, float) and K.is_integer() and K >= 0:
        return int(K)
    rng_txt = "a non-negative integer or math.inf" if allow_inf else "a non-negative integer"
    raise invalid("K", K, rng_txt)


# ----------------------------------------------------------------------------------------
# geometric sums (numerically stable near y = 1 and for large n)
# ----------------------------------------------------------------------------------------


def _geom(y: float, n: float) -> float:
    """G_n(y) = sum_{j<n} y^j for y >= 0; G_inf(y) = 1/(1-y) (y < 1)."""
    if n == math.inf:
        return 1.0 / (1.0 - y)
    if n == 0:
        return 0.0
    if y == 0.0:
        return 1.0
    u = y - 1.0
    if u == 0.0:
        return float(n)
    if abs(n * u) < 0.5:
        # G_n(1+u) = sum_{m>=0} C(n, m+1) u^m
        total, term = 0.0, float(n)  # term = C(n, m+1) u^m
        for m in range(60):
            total += term
            term *= (n - m - 1) / (m + 2) * u
            if term == 0.0 or abs(term) < 1e-18 * abs(total):
                break
        return total
    try:
        return -math.expm1(n * math.log1p(u)) / (-u)
    except OverflowError:
        return math.inf


def _dgeom(y: float, n: float) -> float:
    """G'_n(y) = sum_{j<n} j y^{j-1} = [1 - n y^{n-1} + (n-1) y^n] / (1-y)^2; G'_inf = 1/(1-y)^2."""
    if n == math.inf:
        return 1.0 / (1.0 - y) ** 2
    if n <= 1:
        return 0.0
    if y == 0.0:
        return 1.0
    u = y - 1.0
    if abs(n * u) < 0.5:
        # G'_n(1+u) = sum_{m>=1} m C(n, m+1) u^{m-1}
        total = 0.0
        binom = n * (n - 1) / 2.0  # C(n, 2)
        upow = 1.0
        for m in range(1, 60):
            term = m * binom * upow
            total += term
            binom *= (n - m - 1) / (m + 2)
            upow *= u
            if binom == 0.0 or abs(term) < 1e-18 * abs(total):
                break
        return total
    try:
        yn1 = math.exp((n - 1) * math.log(y))
        # 1 - n y^{n-1} + (n-1) y^n = (1 - y^n) - n y^{n-1} (1 - y)
        num = -math.expm1(n * math.log1p(u)) - n * yn1 * (-u)
    except OverflowError:
        return math.inf
    return num / (u * u)


def _scaled_geom(g: float, f: float, n: float) -> tuple[float, float]:
    """T_n = g^n G_n(f) and dT_n/df, without overflowing f^n when g f <= 1."""
    if n == math.inf:
        return 0.0, 0.0  # only used with g < 1 and g f < 1
    if n == 0:
        return 0.0, 0.0
    if f <= 1.0:
        gn = g**n
        return gn * _geom(f, n), gn * _dgeom(f, n)
    # f > 1: G_n(f) = f^{n-1} G_n(1/f), so T_n = g (g f)^{n-1} G_n(1/f)
    x = g * f
    inv = 1.0 / f
    gi, dgi = _geom(inv, n), _dgeom(inv, n)
    try:
        xn1 = x ** (n - 1)
        xn2 = x ** (n - 2) if n >= 2 else 0.0
    except OverflowError:
        return math.inf, math.inf
    val = g * xn1 * gi
    der = g * ((n - 1) * xn2 * g * gi - xn1 * dgi / (f * f))
    return val, der


def _sigma(g: float, f: float, K: float) -> tuple[float, float]:
    """Sigma_K = sum_{k<K} g^k G_k(f) and dSigma_K/df.

    Sigma_K = g/(1-g) [G_{K-1}(g f) - T_{K-1}],  Sigma_inf = g / ((1-g)(1-g f)).
    """
    x = g * f
    if K == math.inf:
        return g / ((1.0 - g) * (1.0 - x)), g * g / ((1.0 - g) * (1.0 - x) ** 2)
    if K <= 1:
        return 0.0, 0.0
    n = K - 1
    t, dt = _scaled_geom(g, f, n)
    pre = g / (1.0 - g)
    return pre * (_geom(x, n) - t), pre * (g * _dgeom(x, n) - dt)


# ----------------------------------------------------------------------------------------
# closed forms
# ----------------------------------------------------------------------------------------


def lq_second_moment(sys: LQSystem, theta: float, k: int) -> float:
    """M_k = E[s_k^2] = f^k M0 + c G_k(f), the solution of M_{k+1} = f M_k + c, M_0 = m0^2 + v0,
    under the exploring policy a = theta s + delta eps (f = (A + B theta)^2,
    c = B^2 delta^2 + sigma_w^2)."""
    k = _check_K(k, allow_inf=False)
    f = sys.closed_loop(theta) ** 2
    try:
        fk = f**k
    except OverflowError:
        return math.inf
    return fk * sys.M0 + sys.c * _geom(f, k)


def lq_hamiltonian(sys: LQSystem, theta: float, K: float) -> float:
    """Truncated K-spin Hamiltonian (paper eq. (7), H = -J, truncated as in Sec. 3.2):

        H_K(theta) = -sum_{k<K} gamma^k E[r_k]
                   = kappa (M0 G_K(gamma f) + c Sigma_K) + rho delta^2 G_K(gamma),

    kappa = q + rho theta^2.  ``K = math.inf`` gives H = -J (requires gamma f < 1).
    Finite K works for any theta (it may be huge when gamma f > 1)."""
    theta = _check_theta(theta)
    K = _check_K(K)
    if K == math.inf:
        sys.require_stable(theta)
    g = sys.gamma
    f = sys.closed_loop(theta) ** 2
    kappa = sys.q + sys.rho * theta**2
    sig, _ = _sigma(g, f, K)
    out = kappa * (sys.M0 * _geom(g * f, K) + sys.c * sig) + sys.rho * sys.delta**2 * _geom(g, K)
    # every term of H_K is >= 0: a NaN can only come from inf - inf in an overflowed sum
    return math.inf if math.isnan(out) else out


def lq_grad_hamiltonian(sys: LQSystem, theta: float, K: float) -> float:
    """dH_K/dtheta in closed form (the expectation of eqs. (16)/(28), Theorem 2):

        dH_K/dtheta = 2 rho theta (M0 G_K(x) + c Sigma_K)
                      + kappa (M0 gamma G'_K(x) + c dSigma_K/df) * 2 B F,

    x = gamma f, F = A + B theta.  ``K = math.inf`` gives -dJ/dtheta = -DPG (Corollary 2)."""
    theta = _check_theta(theta)
    K = _check_K(K)
    if K == math.inf:
        sys.require_stable(theta)
    g = sys.gamma
    F = sys.closed_loop(theta)
    f = F * F
    df = 2.0 * sys.B * F
    kappa = sys.q + sys.rho * theta**2
    sig, dsig = _sigma(g, f, K)
    x = g * f
    part = sys.M0 * _geom(x, K) + sys.c * sig
    dpart = (sys.M0 * g * _dgeom(x, K) + sys.c * dsig) * df
    out = 2.0 * sys.rho * theta * part + kappa * dpart
    if not math.isfinite(out):
        raise OverflowError(
            f"dH_K/dtheta overflows float64 at theta={theta!r}, K={K!r} "
            f"(gamma*(A+B*theta)^2 = {x:.6g} > 1 grows like its K-th power)"
        )
    return out


def lq_return(sys: LQSystem, theta: float) -> float:
    """J(theta) = sum_k gamma^k E[r_k] = -kappa W - rho delta^2 / (1 - gamma),
    W = (M0 + c gamma/(1-gamma)) / (1 - gamma f).  Requires gamma (A + B theta)^2 < 1."""
    return -lq_hamiltonian(sys, theta, math.inf)


def lq_grad_return(sys: LQSystem, theta: float) -> float:
    """dJ/dtheta = -2 W (rho theta + gamma P B F), P = kappa/(1 - gamma f)
    (equal to `lq_dpg` with the unnormalised discounted occupancy, for every delta)."""
    return -lq_grad_hamiltonian(sys, theta, math.inf)


def _discounted_second_moment(sys: LQSystem, theta: float) -> float:
    """W = sum_k gamma^k E[s_k^2] = (M0 + c gamma/(1-gamma)) / (1 - gamma f)."""
    sys.require_stable(theta)
    x = sys.gamma * sys.closed_loop(theta) ** 2
    return (sys.M0 + sys.c * sys.gamma / (1.0 - sys.gamma)) / (1.0 - x)


def lq_value_coefficients(sys: LQSystem, theta: float) -> tuple[float, float]:
    """(P, p0) with V^{pi~}(s) = -(P s^2 + p0) for the exploring policy pi~_{theta,delta}:

        P  = (q + rho theta^2) / (1 - gamma F^2),
        p0 = (rho delta^2 + gamma P c) / (1 - gamma),    c = B^2 delta^2 + sigma_w^2.

    (the fixed point of V(s) = E[r] + gamma E[V(s')]).  Requires gamma F^2 < 1."""
    theta = _check_theta(theta)
    sys.require_stable(theta)
    g = sys.gamma
    P = (sys.q + sys.rho * theta**2) / (1.0 - g * sys.closed_loop(theta) ** 2)
    p0 = (sys.rho * sys.delta**2 + g * P * sys.c) / (1.0 - g)
    return P, p0


def lq_value(sys: LQSystem, theta: float, s):
    """V^{pi~}(s) = -(P s^2 + p0) (see `lq_value_coefficients`); ``s`` float or array."""
    P, p0 = lq_value_coefficients(sys, theta)
    s = np.asarray(s, dtype=np.float64)
    out = -(P * s**2 + p0)
    return float(out) if out.ndim == 0 else out


def lq_q_function(sys: LQSystem, theta: float, s, a):
    """Q^{pi~}(s, a) of the exploring policy pi~_{theta,delta} (the Q of eq. (29)):

        Q(s, a) = -(q s^2 + rho a^2) - gamma [P ((A s + B a)^2 + sigma_w^2) + p0].

    Quadratic in (s, a); the action a is given, so only sigma_w (not delta) enters the
    next-state variance.  ``s``, ``a`` floats or broadcastable arrays."""
    P, p0 = lq_value_coefficients(sys, theta)
    s = np.asarray(s, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    nxt = sys.A * s + sys.B * a
    out = -(sys.q * s**2 + sys.rho * a**2) - sys.gamma * (P * (nxt**2 + sys.sigma_w**2) + p0)
    return float(out) if out.ndim == 0 else out


def lq_dq_da(sys: LQSystem, theta: float, s, a):
    """dQ^{pi~}/da (s, a) = -2 rho a - 2 gamma P B (A s + B a).
    At a = eta_theta(s) = theta s:  -2 s (rho theta + gamma P B F)."""
    P, _ = lq_value_coefficients(sys, theta)
    s = np.asarray(s, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    out = -2.0 * sys.rho * a - 2.0 * sys.gamma * P * sys.B * (sys.A * s + sys.B * a)
    return float(out) if out.ndim == 0 else out


_DISTRIBUTIONS = ("discounted", "normalised", "d0")


def lq_dpg(sys: LQSystem, theta: float, state_distribution: str = "discounted") -> float:
    """Deterministic policy gradient of eq. (29) (Silver et al. 2014, Theorem 1):

        E_{s ~ d}[ dQ^{pi~}/da (s, a)|_{a = theta s} * d eta_theta(s)/dtheta ]
            = -2 (rho theta + gamma P B F) * E_d[s^2],      d eta/dtheta = s,

    with Q = Q^{pi~_{theta,delta}} (the noisy policy's Q, as the paper writes) and

    * ``"discounted"`` (default, correct): d = unnormalised discounted occupancy of the noisy
      policy, E_d[s^2] = W = sum_k gamma^k E[s_k^2].  Then DPG = dJ/dtheta exactly and
      lim_K dH_K/dtheta = -DPG (Corollary 2, eq. (29)).
    * ``"normalised"``: d normalised to a probability, E_d[s^2] = (1 - gamma) W: (1 - gamma)
      times the true gradient.
    * ``"d0"``: the last line of the paper's eq. (35), s ~ d0, E[s^2] = M0: wrong by M0 / W.

    With ``sys.delta = 0`` this is the deterministic policy gradient of eta_theta itself."""
    if state_distribution not in _DISTRIBUTIONS:
        raise invalid("state_distribution", state_distribution, f"one of {_DISTRIBUTIONS}")
    theta = _check_theta(theta)
    P, _ = lq_value_coefficients(sys, theta)
    slope = -2.0 * (sys.rho * theta + sys.gamma * P * sys.B * sys.closed_loop(theta))
    if state_distribution == "d0":
        return slope * sys.M0
    W = _discounted_second_moment(sys, theta)
    if state_distribution == "normalised":
        return slope * (1.0 - sys.gamma) * W
    return slope * W


def lq_truncation_rate(sys: LQSystem, theta: float) -> tuple[float, int]:
    """(r, p) with |dH_K/dtheta - dH_inf/dtheta| = C K^p r^K (1 + o(1)) as K -> inf.

    From the closed form, the tail sum_{k>=K} gamma^k d/dtheta[kappa M_k] contains the terms
    K x^K (through d f^k/dtheta), x^K, and, when c > 0, gamma^K G_K(f) and its f-derivative:
        r = max(gamma, gamma F^2) if c > 0, else gamma F^2;
        p = 1 if F^2 > 1 (or c = 0), p = 0 if F^2 < 1 and c > 0, p = 2 if F^2 = 1 and c > 0.
    (C can vanish for special parameter values, e.g. B = 0 and rho theta = 0.)
    Requires gamma F^2 < 1."""
    theta = _check_theta(theta)
    sys.require_stable(theta)
    f = sys.closed_loop(theta) ** 2
    g = sys.gamma
    if sys.c == 0.0:
        return g * f, 1
    if f < 1.0:
        return g, 0
    if f > 1.0:
        return g * f, 1
    return g, 2


def lq_measured_truncation_rate(
    sys: LQSystem, theta: float, *, max_K: int = 3000, rtol: float = 1e-9
) -> tuple[float, np.ndarray]:
    """The rate ``r`` fitted to the closed-form tail ``|dH_K/dtheta - dH_inf/dtheta|``.

    Tails are computed for ``K = 1, 2, ...`` until they fall below ``rtol`` times the limit
    (round-off) or ``K = max_K``; on the second half of that range ``log(tail) - p log K``
    (``p`` from :func:`lq_truncation_rate`) is fitted by a line whose slope is ``log r``.
    Returns ``(r, Ks)``, ``Ks`` the K values used in the fit."""
    _, p = lq_truncation_rate(sys, theta)
    lim = lq_grad_hamiltonian(sys, theta, math.inf)
    Ks, ts = [], []
    for K in range(1, max_K):
        t = abs(lq_grad_hamiltonian(sys, theta, K) - lim)
        if t < rtol * abs(lim):
            break
        Ks.append(K)
        ts.append(t)
    Ks_a = np.array(Ks[len(Ks) // 2 :], dtype=float)
    ts_a = np.array(ts[len(ts) // 2 :])
    if len(Ks_a) < 2:
        raise invalid("theta", got=f"{theta!r}, whose tail falls below rtol = {rtol} after "
                                  f"{len(Ks)} terms, too few to fit a rate",
                      accepted="a theta whose tail stays above rtol for at least 3 terms")
    slope = np.polyfit(Ks_a, np.log(ts_a) - p * np.log(Ks_a), 1)[0]
    return math.exp(slope), Ks_a


def lq_delta_coefficient(sys: LQSystem, theta: float, K: float) -> float:
    """C_K with dH_K/dtheta(delta) = dH_K/dtheta(0) + C_K delta^2 exactly (Corollary 3):

        C_K = B^2 (2 rho theta Sigma_K + kappa dSigma_K/df * 2 B F),

    since delta enters H_K only through c = B^2 delta^2 + sigma_w^2 (affinely) and through
    the theta-independent term rho delta^2 G_K(gamma).  K = math.inf allowed (stable theta)."""
    theta = _check_theta(theta)
    K = _check_K(K)
    if K == math.inf:
        sys.require_stable(theta)
    F = sys.closed_loop(theta)
    sig, dsig = _sigma(sys.gamma, F * F, K)
    kappa = sys.q + sys.rho * theta**2
    return sys.B**2 * (2.0 * sys.rho * theta * sig + kappa * dsig * 2.0 * sys.B * F)


# ----------------------------------------------------------------------------------------
# Monte Carlo estimator of eq. (16) / (28)
# ----------------------------------------------------------------------------------------


def lq_sample_trajectories(
    sys: LQSystem, theta: float, K: int, n_traj: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample ``n_traj`` trajectories of length ``K`` of the exploring policy.

    Returns arrays ``s, a, r`` of shape (n_traj, K) (float64).  Draw order: s_0 for all
    trajectories, then for each step k: eps_k, w_k (deterministic for a seeded rng)."""
    theta = _check_theta(theta)
    K = _check_K(K, allow_inf=False)
    if not isinstance(n_traj, (int, np.integer)) or isinstance(n_traj, bool) or n_traj < 1:
        raise invalid("n_traj", n_traj, "a positive integer")
    if not isinstance(rng, np.random.Generator):
        raise invalid("rng", rng, "a numpy.random.Generator")
    n = int(n_traj)
    S = np.empty((n, K))
    Aa = np.empty((n, K))
    s = sys.m0 + math.sqrt(sys.v0) * rng.standard_normal(n)
    for k in range(K):
        eps = rng.standard_normal(n)
        w = rng.standard_normal(n)
        a = theta * s + sys.delta * eps
        S[:, k] = s
        Aa[:, k] = a
        s = sys.A * s + sys.B * a + sys.sigma_w * w
    R = -(sys.q * S**2 + sys.rho * Aa**2)
    return S, Aa, R


def lq_mc_grad_hamiltonian(
    sys: LQSystem,
    theta: float,
    K: int,
    n_traj: int,
    rng: np.random.Generator,
) -> tuple[float, float]:
    """Monte Carlo estimator of eq. (16)/(28) (Theorem 2) on ``n_traj`` fresh trajectories:

        dH_K/dtheta ~= -(1/N) sum_i sum_{k<K} gamma^k r_k^i d/dtheta log(pi~(mu_0^i) ... pi~(mu_k^i)),
        d/dtheta log N(a; theta s, delta^2) = (a - theta s) s / delta^2,

    evaluated in O(K) per trajectory (cumulative score).  Returns (estimate, standard error),
    the standard error being the sample std of the per-trajectory terms / sqrt(N).
    Requires delta > 0 (the score does not exist for a deterministic policy)."""
    if sys.delta <= 0.0:
        raise invalid("LQSystem.delta", sys.delta,
                      "a number > 0 for the Monte Carlo estimator of eq. (16) (the score "
                      "(a - theta s) s / delta^2 is undefined at delta = 0)")
    theta = _check_theta(theta)
    K = _check_K(K, allow_inf=False)
    if K < 1:
        raise invalid("K", K, "an integer >= 1 for the Monte Carlo estimator")
    S, Aa, R = lq_sample_trajectories(sys, theta, K, n_traj, rng)
    score = (Aa - theta * S) * S / sys.delta**2
    cum_score = np.cumsum(score, axis=1)
    disc = sys.gamma ** np.arange(K)
    per_traj = -np.sum(disc * R * cum_score, axis=1)
    n = per_traj.shape[0]
    est = float(per_traj.mean())
    se = float(per_traj.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf
    return est, se


# ----------------------------------------------------------------------------------------
# the numbers of docs/lq_and_variance.md:  python -m kspin.exact.lq
# ----------------------------------------------------------------------------------------


def lq_report(seed: int = 0, n_traj: int = 200_000) -> dict:
    """Every LQ number quoted in docs/lq_and_variance.md (plain floats)."""
    from dataclasses import replace

    sys = LQSystem()  # A 0.9, B 1, q 1, rho 0.5, sigma_w 0.3, delta 0.2, s0 ~ N(1, 0.25), gamma 0.9
    out: dict = {"system": {f.name: getattr(sys, f.name) for f in fields(sys)}}
    rng = np.random.default_rng(seed)
    mc = []
    for theta, K in [(-0.5, 1), (-0.5, 5), (-0.3, 10), (0.0, 20), (-0.5, 40)]:
        est, se = lq_mc_grad_hamiltonian(sys, theta, K, n_traj, rng)
        exact = lq_grad_hamiltonian(sys, theta, K)
        mc.append(
            {"theta": theta, "K": K, "mc": est, "se": se, "exact": exact, "z": (est - exact) / se}
        )
    out["mc_vs_exact"] = mc
    theta = -0.5
    out["corollary2"] = {
        "theta": theta,
        "grad_H_inf": lq_grad_hamiltonian(sys, theta, math.inf),
        "minus_dpg_discounted": -lq_dpg(sys, theta, "discounted"),
        "minus_dpg_normalised": -lq_dpg(sys, theta, "normalised"),
        "minus_dpg_d0_eq35": -lq_dpg(sys, theta, "d0"),
        "grad_H_K": {K: lq_grad_hamiltonian(sys, theta, K) for K in (1, 5, 10, 20, 40, 80, 160)},
    }
    rates = []
    for name, s_, th in [
        ("|F|<1, noise", sys, -0.5),
        ("F=1, noise", LQSystem(A=0.5, B=1.0), 0.5),
        ("|F|>1, noise", LQSystem(A=1.3, B=0.5, rho=0.2, sigma_w=0.5, gamma=0.5), -0.5),
        (
            "no noise",
            LQSystem(A=0.8, B=-1.2, sigma_w=0.0, delta=0.0, m0=0.0, v0=1.0, gamma=0.95),
            0.2,
        ),
    ]:
        r, p = lq_truncation_rate(s_, th)
        measured, Ks_a = lq_measured_truncation_rate(s_, th)
        rates.append(
            {
                "case": name,
                "theta": th,
                "F": s_.closed_loop(th),
                "predicted_r": r,
                "p": p,
                "measured_r": measured,
                "K_range": [int(Ks_a[0]), int(Ks_a[-1])],
                "K_gamma_F2_guess": s_.gamma * s_.closed_loop(th) ** 2,
            }
        )
    out["truncation_rates"] = rates
    deltas = [0.4, 0.2, 0.1, 0.05, 0.025]
    dl = []
    for K in (5, 30, math.inf):
        g0 = lq_grad_hamiltonian(replace(sys, delta=0.0), theta, K)
        diffs = [lq_grad_hamiltonian(replace(sys, delta=d), theta, K) - g0 for d in deltas]
        slope = float(np.polyfit(np.log(deltas), np.log(np.abs(diffs)), 1)[0])
        dl.append(
            {
                "K": K if K != math.inf else "inf",
                "grad_delta0": g0,
                "coef": lq_delta_coefficient(sys, theta, K),
                "diffs": diffs,
                "loglog_slope": slope,
            }
        )
    out["corollary3"] = {"theta": theta, "deltas": deltas, "rows": dl}
    ses = []
    for d in (0.4, 0.2, 0.1, 0.05, 0.025):
        est, se = lq_mc_grad_hamiltonian(
            replace(sys, delta=d), theta, 5, 20_000, np.random.default_rng(5)
        )
        ses.append(
            {
                "delta": d,
                "mc": est,
                "se": se,
                "exact": lq_grad_hamiltonian(replace(sys, delta=d), theta, 5),
            }
        )
    out["mc_se_vs_delta"] = ses
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(lq_report(), indent=1, default=str))
