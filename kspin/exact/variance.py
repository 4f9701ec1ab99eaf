"""The variance claim of Appendix E, measured: ``Var[grad J - lam grad H] <= Var[grad J]``?

Everything is on a :class:`~kspin.exact.mdp.TabularMDP` with a softmax policy
``pi = softmax(theta)``, ``theta[s, a]``; gradients have the shape (S, A) and are flattened to
S*A coordinates.  The score is ``d log pi(s', a)/d theta[s, b] = 1[s' = s](1[a = b] - pi(s, b))``.

Sampling.  A trajectory starts at ``s_0 ~ d0`` and takes at most ``T = horizon`` steps
``mu_t = (s_t, a_t)``, ``t = 0..T-1``; it stops at a terminal state (steps after that are
padding with zero reward and no score; terminal states are absorbing with zero reward, so
this is the same as continuing).  The reward of step t is ``R_sas[s_t, a_t, s_{t+1}]`` when
the MDP has one (FrozenLake: 1 on entering the goal), else ``R[s_t, a_t]``.

Estimators (one estimate per repetition; a repetition uses ``batch_size = N`` trajectories):

``reinforce_paper``  eq. (18) as written::

        (1/(N T)) sum_i sum_{t<T} G_t^i grad log pi(mu_t^i),
        G_t = sum_{t'=t+1}^{T} gamma^{t'-t-1} R(mu_{t'})

    with R(mu_T) := 0 (mu_T is not part of a T-step trajectory).  Three departures from the
    policy-gradient theorem: G_t skips the reward of step t itself (off by one), there is no
    gamma^t weight, and the 1/T factor rescales.  Its exact mean is computed by
    :func:`reinforce_paper_expectation`; it is *not* grad J.

``reinforce``  the standard unbiased REINFORCE (Williams 1992; Sutton et al. 2000)::

        (1/N) sum_i sum_{t<T} gamma^t G_t^i grad log pi(mu_t^i),   G_t = sum_{t'>=t} gamma^{t'-t} r_{t'}

    Its exact mean is ``grad J_T = -grad H_T`` (Theorem 1 with K = T); it differs from grad J
    only by the horizon truncation.

``h_first``  eq. (17) on the first window (steps 0..K-1) of each of the same N trajectories:
    the only window that starts from d0, so its mean is exactly ``grad H_K`` (Theorem 1).
``h_same``   eq. (17) on all windows of length K of the same N trajectories (no ranking).
``h_d2``     eq. (17) on ``n_windows = B'`` windows drawn uniformly (with replacement) from a
    D2 buffer filled by ``buffer_rollouts`` *separate* rollouts: each trajectory of length L
    is cut into its L-K+1 windows (one window, the whole episode, if L < K; windows never
    cross an episode end), the windows of each trajectory are ranked by cumulative
    (undiscounted) reward, ties broken at random, and the top ``ceil(0.8 n)`` are kept
    (Sec. 4.1, "Implementation of replay buffer D2").

    eq. (17): ``-(1/N') sum_windows sum_{k<K} gamma^k R(mu_k) grad log[pi(mu_0)...pi(mu_k)]``
    with k counted from the window's start, evaluated in O(K) by reordering the sums.

Combined estimators ``<base>-lam*<h>`` for base in {reinforce, reinforce_paper} and h in
{h_first, h_same, h_d2}: the same-repetition estimates combined, i.e. Alg. 1 line 15's
``grad J^ - lam grad H^``.

What to expect (and what the measurements show, see docs/lq_and_variance.md):

* ``H = -J``.  With K = T, eq. (17) on the same trajectories is *exactly* minus REINFORCE,
  sample by sample, so ``reinforce - lam h_first = (1 + lam) reinforce`` and the variance
  ratio is exactly (1 + lam)^2 > 1.  For K < T it is close to that when the early steps carry
  most of the gradient.
* ``h_d2`` is computed on separate rollouts, hence independent of the REINFORCE batch:
  ``Var[a - lam b] = Var[a] + lam^2 Var[b] >= Var[a]`` for every lam, so the ratio is >= 1.
* Appendix E's argument uses baseline results (Greensmith et al. 2004, Theorems 8 and 10):
  those are about ``(f - b) grad log p`` with a baseline b that leaves the mean unchanged.
  The H-term is not a baseline: its mean is ``grad H ~ -grad J != 0``; it changes the mean of
  the update to about ``(1 + lam) grad J``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frozenlake import frozenlake
from .gradients import grad_hamiltonian, policy_gradient
from .mdp import (
    TabularMDP,
    check_positive_int,
    invalid,
    random_mdp,
    softmax_policy,
    validate_logits,
)
from .values import value

__all__ = [
    "Rollouts",
    "sample_rollouts",
    "reinforce_paper_expectation",
    "estimate_gradients",
    "bootstrap_variance_ratio",
    "bootstrap_variance_ratios",
    "variance_study",
    "variance_verdict",
    "appendix_e_study",
    "format_study_table",
    "BASES",
    "H_ESTIMATORS",
]

BASES = ("reinforce", "reinforce_paper")
H_ESTIMATORS = ("h_first", "h_same", "h_d2")
KEEP_FRACTION = 0.8


# ----------------------------------------------------------------------------------------
# sampling
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rollouts:
    """``n`` trajectories of at most ``T`` steps, padded after termination.

    ``states[i, t]``, ``actions[i, t]`` (int64), ``rewards[i, t]`` (float64, 0 when padded),
    ``alive[i, t]`` (step t was taken: s_t is not terminal), ``lengths[i]`` = steps taken.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    alive: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        return self.alive.sum(axis=1)

    @property
    def horizon(self) -> int:
        return self.states.shape[1]


def _sparse_rows(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(idx[S, A, m], cdf[S, A, m]) of the nonzero next states of each row (m = max nnz)."""
    nz = P > 0
    m = int(nz.sum(axis=2).max())
    order = np.argsort(~nz, axis=2, kind="stable")[:, :, :m]
    probs = np.take_along_axis(P, order, axis=2)
    cdf = np.cumsum(probs, axis=2)
    # guard against round-off: from the last nonzero entry on, every u < 1 is caught
    last = nz.sum(axis=2, keepdims=True) - 1
    cdf[np.arange(m)[None, None, :] >= last] = np.inf
    return order, cdf


def sample_rollouts(
    mdp: TabularMDP, pi: np.ndarray, n: int, horizon: int, rng: np.random.Generator
) -> Rollouts:
    """Sample ``n`` trajectories of policy ``pi`` from ``d0``, vectorised over trajectories.

    Draw order (so a seeded Generator is deterministic): ``n`` uniforms for s_0, then per
    step ``n`` uniforms for the actions and ``n`` for the next states."""
    n = check_positive_int("n", n)
    T = check_positive_int("horizon", horizon)
    if not isinstance(rng, np.random.Generator):
        raise invalid("rng", rng, "a numpy.random.Generator")
    pi = np.asarray(pi, dtype=np.float64)
    nxt_idx, nxt_cdf = _sparse_rows(mdp.P)
    pi_cdf = np.cumsum(pi, axis=1)
    pi_cdf[:, -1] = np.inf
    d0_cdf = np.cumsum(mdp.d0)
    d0_cdf[-1] = np.inf
    R_sas = mdp.R_sas
    states = np.zeros((n, T), dtype=np.int64)
    actions = np.zeros((n, T), dtype=np.int64)
    rewards = np.zeros((n, T))
    alive = np.zeros((n, T), dtype=bool)
    s = np.searchsorted(d0_cdf, rng.random(n), side="right")
    term = mdp.terminal
    for t in range(T):
        u_a = rng.random(n)
        u_s = rng.random(n)
        live = ~term[s]
        a = (u_a[:, None] >= pi_cdf[s]).sum(axis=1)
        j = (u_s[:, None] >= nxt_cdf[s, a]).sum(axis=1)
        s2 = nxt_idx[s, a, j]
        r = R_sas[s, a, s2] if R_sas is not None else mdp.R[s, a]
        states[:, t] = s
        actions[:, t] = a
        alive[:, t] = live
        rewards[:, t] = np.where(live, r, 0.0)
        s = np.where(live, s2, s)
    return Rollouts(states, actions, rewards, alive)


# ----------------------------------------------------------------------------------------
# score-function accumulation
# ----------------------------------------------------------------------------------------


def _accumulate(
    group: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    weights: np.ndarray,
    pi: np.ndarray,
    n_groups: int,
) -> np.ndarray:
    """sum over steps of weight * grad log pi(s, a), per group: array (n_groups, S*A)."""
    S, A = pi.shape
    g = group.ravel()
    s = states.ravel()
    a = actions.ravel()
    w = weights.ravel()
    first = np.bincount(g * (S * A) + s * A + a, weights=w, minlength=n_groups * S * A)
    per_s = np.bincount(g * S + s, weights=w, minlength=n_groups * S).reshape(n_groups, S)
    out = first.reshape(n_groups, S, A) - per_s[:, :, None] * pi[None]
    return out.reshape(n_groups, S * A)


def _window_weights(ro: Rollouts, traj: np.ndarray, start: np.ndarray, K: int, gamma: float):
    """Per-step weights of eq. (17) on windows (traj, start): w_j = -sum_{k=j}^{K-1} gamma^k r_k.

    Returns (states, actions, weights), each (n_windows, K)."""
    cols = start[:, None] + np.arange(K)[None, :]
    rows = traj[:, None]
    r = ro.rewards[rows, cols]
    disc_r = r * gamma ** np.arange(K)[None, :]
    w = -np.cumsum(disc_r[:, ::-1], axis=1)[:, ::-1]
    w = np.where(ro.alive[rows, cols], w, 0.0)
    return ro.states[rows, cols], ro.actions[rows, cols], w


def _all_windows(ro: Rollouts, K: int) -> tuple[np.ndarray, np.ndarray]:
    """(traj, start) of every window of length K of every trajectory (see module doc)."""
    n_starts = np.maximum(ro.lengths - K, 0) + 1
    traj = np.repeat(np.arange(ro.states.shape[0]), n_starts)
    first = np.cumsum(n_starts) - n_starts
    start = np.arange(traj.shape[0]) - np.repeat(first, n_starts)
    return traj, start


def _d2_windows(ro: Rollouts, K: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(traj, start) of the windows kept in D2: per trajectory, top ceil(0.8 n) by reward."""
    n, T = ro.rewards.shape
    m = T - K + 1
    csum = np.concatenate([np.zeros((n, 1)), np.cumsum(ro.rewards, axis=1)], axis=1)
    win_r = csum[:, K : K + m] - csum[:, 0:m]  # reward of window starting at 0..m-1
    n_starts = np.maximum(ro.lengths - K, 0) + 1
    valid = np.arange(m)[None, :] < n_starts[:, None]
    key = np.where(valid, -win_r, np.inf)
    tie = rng.random((n, m))
    order = np.lexsort((tie, key), axis=-1)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(m)[None, :].repeat(n, axis=0), axis=1)
    keep_n = np.ceil(KEEP_FRACTION * n_starts).astype(np.int64)
    kept = valid & (rank < keep_n[:, None])
    traj, start = np.nonzero(kept)
    return traj, start


def reinforce_paper_expectation(mdp: TabularMDP, theta: np.ndarray, horizon: int) -> np.ndarray:
    """Exact mean of eq. (18) as written (``reinforce_paper``), shape (S, A).

    ``E = (1/T) sum_{t<T} sum_s d_t(s) pi(s, b) (U_{T-1-t}(s, b) - sum_a pi(s, a) U_{T-1-t}(s, a))``
    with ``d_t = d0 P_pi^t`` and ``U_n(s, a) = sum_s' P(s'|s, a) V^{(n)}(s')``, ``V^{(n)}`` the
    n-step value (the expected G_t given mu_t, which starts at t+1)."""
    theta = validate_logits(mdp, theta)
    T = check_positive_int("horizon", horizon)
    pi = softmax_policy(theta)
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    r_pi = np.sum(pi * mdp.R, axis=1)
    Vn = [np.zeros(mdp.n_states)]
    for _ in range(T - 1):
        Vn.append(r_pi + mdp.gamma * P_pi @ Vn[-1])
    d = mdp.d0.copy()
    out = np.zeros_like(pi)
    for t in range(T):
        U = mdp.P @ Vn[T - 1 - t]
        U = np.where(mdp.terminal[:, None], 0.0, U)
        adv = U - np.sum(pi * U, axis=1, keepdims=True)
        out += d[:, None] * pi * adv
        d = d @ P_pi
    return out / T


# ----------------------------------------------------------------------------------------
# the estimators, by repetition
# ----------------------------------------------------------------------------------------


def _check_inputs(mdp, theta, lam, K, n_rep, batch_size, horizon, rng):
    if not isinstance(mdp, TabularMDP):
        raise invalid("mdp", mdp, "a kspin.exact.TabularMDP")
    theta = validate_logits(mdp, theta)
    if isinstance(lam, bool) or not isinstance(lam, (int, float, np.integer, np.floating)):
        raise invalid("lam", lam, "a real number")
    if not math.isfinite(float(lam)):
        raise invalid("lam", lam, "a finite number")
    K = check_positive_int("K", K)
    n_rep = check_positive_int("n_rep", n_rep)
    batch_size = check_positive_int("batch_size", batch_size)
    horizon = check_positive_int("horizon", horizon)
    if K > horizon:
        raise invalid("K", K, f"an integer <= horizon = {horizon} (paper: K <= T)")
    if not isinstance(rng, np.random.Generator):
        raise invalid("rng", rng, "a numpy.random.Generator")
    return theta, float(lam), K, n_rep, batch_size, horizon


def estimate_gradients(
    mdp: TabularMDP,
    theta: np.ndarray,
    K: int,
    n_rep: int,
    batch_size: int,
    horizon: int,
    rng: np.random.Generator,
    *,
    n_windows: int | None = None,
    buffer_rollouts: int | None = None,
    chunk: int = 256,
) -> dict[str, np.ndarray]:
    """Per-repetition estimates, ``{name: array (n_rep, S*A)}`` for ``reinforce``,
    ``reinforce_paper``, ``h_first``, ``h_same``, ``h_d2`` (see the module docstring).

    ``n_windows`` (B', windows per H estimate from D2) defaults to
    ``max(1, batch_size * horizon // K)`` (the H-term sees about as many steps as eq. (18));
    ``buffer_rollouts`` (separate rollouts filling D2 per repetition) defaults to
    ``batch_size``.  Repetitions are simulated ``chunk`` at a time."""
    theta, _, K, n_rep, N, T = _check_inputs(mdp, theta, 0.0, K, n_rep, batch_size, horizon, rng)
    Bp = max(1, N * T // K) if n_windows is None else check_positive_int("n_windows", n_windows)
    Nb = N if buffer_rollouts is None else check_positive_int("buffer_rollouts", buffer_rollouts)
    chunk = check_positive_int("chunk", chunk)
    pi = softmax_policy(theta)
    g = mdp.gamma
    disc = g ** np.arange(T)
    out = {name: [] for name in (*BASES, *H_ESTIMATORS)}
    done = 0
    while done < n_rep:
        c = min(chunk, n_rep - done)
        done += c
        ro = sample_rollouts(mdp, pi, c * N, T, rng)
        group = np.repeat(np.arange(c), N)[:, None] * np.ones((1, T), dtype=np.int64)
        # standard REINFORCE: weight gamma^t G_t = sum_{t'>=t} gamma^t' r_t'
        dr = ro.rewards * disc
        w_std = np.cumsum(dr[:, ::-1], axis=1)[:, ::-1]
        w_std = np.where(ro.alive, w_std, 0.0) / N
        out["reinforce"].append(_accumulate(group, ro.states, ro.actions, w_std, pi, c))
        # eq. (18) as written: G_t = sum_{t'=t+1}^{T-1} gamma^{t'-t-1} r_t', factor 1/(N T)
        G = np.zeros_like(ro.rewards)
        for t in range(T - 2, -1, -1):
            G[:, t] = ro.rewards[:, t + 1] + g * G[:, t + 1]
        w_lit = np.where(ro.alive, G, 0.0) / (N * T)
        out["reinforce_paper"].append(_accumulate(group, ro.states, ro.actions, w_lit, pi, c))
        # eq. (17), first window of each trajectory
        n_traj = c * N
        traj = np.arange(n_traj)
        st, ac, w = _window_weights(ro, traj, np.zeros(n_traj, dtype=np.int64), K, g)
        grp = (traj // N)[:, None] * np.ones((1, K), dtype=np.int64)
        out["h_first"].append(_accumulate(grp, st, ac, w / N, pi, c))
        # eq. (17), all windows of the same trajectories
        traj, start = _all_windows(ro, K)
        st, ac, w = _window_weights(ro, traj, start, K, g)
        rep = traj // N
        n_win = np.bincount(rep, minlength=c).astype(np.float64)
        grp = rep[:, None] * np.ones((1, K), dtype=np.int64)
        out["h_same"].append(_accumulate(grp, st, ac, w / n_win[rep][:, None], pi, c))
        # eq. (17) on B' windows from a D2 buffer of separate rollouts
        ro2 = sample_rollouts(mdp, pi, c * Nb, T, rng)
        traj, start = _d2_windows(ro2, K, rng)
        rep = traj // Nb
        counts = np.bincount(rep, minlength=c)
        offsets = np.cumsum(counts) - counts
        pick = offsets[:, None] + np.floor(rng.random((c, Bp)) * counts[:, None]).astype(np.int64)
        pick = pick.ravel()
        st, ac, w = _window_weights(ro2, traj[pick], start[pick], K, g)
        grp = np.repeat(np.arange(c), Bp)[:, None] * np.ones((1, K), dtype=np.int64)
        out["h_d2"].append(_accumulate(grp, st, ac, w / Bp, pi, c))
    return {k: np.concatenate(v, axis=0) for k, v in out.items()}


# ----------------------------------------------------------------------------------------
# variance, bootstrap, study
# ----------------------------------------------------------------------------------------


def _total_variance(X: np.ndarray) -> float:
    """Trace of the sample covariance (ddof = 1) of the rows of X."""
    return float(np.sum(np.var(X, axis=0, ddof=1)))


def _as_2d(name: str, X: object) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2:
        raise invalid(name, got=f"shape {X.shape}", accepted="an array (n,) or (n, d)")
    return X


def bootstrap_variance_ratios(
    Y: np.ndarray,
    Xs: dict[str, np.ndarray],
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
) -> dict[str, tuple[float, float, float]]:
    """``{name: (ratio, lo, hi)}`` with ratio = ``tr Cov(X) / tr Cov(Y)`` for each ``X`` in
    ``Xs`` and its percentile bootstrap interval at ``level``.

    Rows (repetitions) are resampled jointly for Y and every X (the same resamples for all),
    so the pairing of X and Y on the same repetitions is kept."""
    Y = _as_2d("Y", Y)
    n = Y.shape[0]
    if n < 2:
        raise invalid("Y", got=f"{n} rows", accepted=">= 2 rows")
    Xs = {k: _as_2d(k, v) for k, v in Xs.items()}
    for k, X in Xs.items():
        if X.shape[0] != n:
            raise invalid(k, got=f"{X.shape[0]} rows", accepted=f"{n} rows, like Y")
    if not 0.0 < level < 1.0:
        raise invalid("level", level, "a number in (0, 1)")
    n_boot = check_positive_int("n_boot", n_boot)
    vy = _total_variance(Y)
    if vy == 0.0:
        raise invalid("Y", got="zero variance (the ratio is undefined)",
                      accepted="rows with non-zero total variance")
    mats = {"__Y__": Y, **Xs}
    sq = {k: np.sum(M * M, axis=1) for k, M in mats.items()}
    boot = {k: np.empty(n_boot) for k in mats}
    step = max(1, int(4e6 // n))
    p = np.full(n, 1.0 / n)
    for b0 in range(0, n_boot, step):
        b1 = min(n_boot, b0 + step)
        W = rng.multinomial(n, p, size=b1 - b0).astype(np.float64)
        for k, M in mats.items():
            m = W @ M / n
            boot[k][b0:b1] = (W @ sq[k] / n - np.sum(m * m, axis=1)) * n / (n - 1)
    a = (1.0 - level) / 2.0
    out = {}
    for k, X in Xs.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            r = boot[k] / boot["__Y__"]
        r = r[np.isfinite(r)]
        lo, hi = np.quantile(r, [a, 1.0 - a])
        out[k] = (_total_variance(X) / vy, float(lo), float(hi))
    return out


def bootstrap_variance_ratio(
    X: np.ndarray,
    Y: np.ndarray,
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """(ratio, lo, hi): ``tr Cov(X) / tr Cov(Y)`` (trace of the sample covariance, i.e. the
    total variance over coordinates) and its paired percentile bootstrap interval.
    ``X``, ``Y``: (n, d) or (n,) arrays of the same n repetitions."""
    X = _as_2d("X", X)
    Y = _as_2d("Y", Y)
    if X.shape[0] != Y.shape[0]:
        raise invalid("X, Y", got=f"shapes {X.shape}, {Y.shape}",
                      accepted="the same number of rows")
    return bootstrap_variance_ratios(Y, {"X": X}, rng, n_boot=n_boot, level=level)["X"]


def _bias_entry(X: np.ndarray, target: np.ndarray) -> dict[str, float]:
    mean = X.mean(axis=0)
    t = target.ravel()
    bias = float(np.linalg.norm(mean - t))
    noise = math.sqrt(_total_variance(X) / X.shape[0])
    tn = float(np.linalg.norm(t))
    mn = float(np.linalg.norm(mean))
    cos = float(mean @ t / (mn * tn)) if mn > 0 and tn > 0 else float("nan")
    return {
        "bias_norm": bias,
        "relative_bias": bias / tn if tn > 0 else float("nan"),
        "mc_error": noise,  # ~ the bias norm expected from noise alone if unbiased
        "bias_z": bias / noise if noise > 0 else float("nan"),
        "cosine": cos,
    }


def _summarise(
    mdp: TabularMDP,
    theta: np.ndarray,
    est: dict[str, np.ndarray],
    lam: float,
    K: int,
    T: int,
    rng: np.random.Generator,
    n_boot: int,
    config: dict,
    exact: dict[str, np.ndarray] | None = None,
) -> dict:
    """The dict of :func:`variance_study` from per-repetition estimates ``est``."""
    if exact is None:
        exact = _exact_gradients(mdp, theta, K, T)
    gJ, gJT, gHK, g_paper = exact["gJ"], exact["gJT"], exact["gHK"], exact["g_paper"]
    targets = {
        "reinforce": gJ,
        "reinforce_paper": gJ,
        "h_first": gHK,
        "h_same": gHK,
        "h_d2": gHK,
    }
    exact_means = {"reinforce": gJT, "reinforce_paper": g_paper, "h_first": gHK}
    estimators = {}
    for name, X in est.items():
        e = {
            "total_variance": _total_variance(X),
            "target": "grad_H_K" if name.startswith("h_") else "grad_J",
        }
        e.update(_bias_entry(X, targets[name]))
        e["bias_vs_grad_J"] = _bias_entry(X, gJ)["bias_norm"]
        if name in exact_means:
            e["bias_vs_exact_mean"] = _bias_entry(X, exact_means[name])["bias_norm"]
        estimators[name] = e
    ratios = {}
    tgt = gJ - lam * gHK
    for base in BASES:
        B = est[base]
        vb = np.var(B, axis=0, ddof=1)
        nz = vb > 0
        combos = {f"{base}-lam*{h}": B - lam * est[h] for h in H_ESTIMATORS}
        boot = bootstrap_variance_ratios(B, combos, rng, n_boot=n_boot)
        for h in H_ESTIMATORS:
            name = f"{base}-lam*{h}"
            C = combos[name]
            r, lo, hi = boot[name]
            vc = np.var(C, axis=0, ddof=1)
            vs_j = _bias_entry(C, gJ)
            Hh = est[h]
            cov = float(np.sum((B - B.mean(0)) * (Hh - Hh.mean(0))) / (B.shape[0] - 1))
            vh = _total_variance(Hh)
            vbt = float(np.sum(vb))
            ratios[name] = {
                "ratio": r,
                "lo": lo,
                "hi": hi,
                "predicted_same_sample": (1.0 + lam) ** 2,
                # Var[b - lam h] < Var[b] iff 0 < lam < 2 tr Cov(b, h) / tr Var(h)
                "correlation": cov / math.sqrt(vbt * vh) if vbt > 0 and vh > 0 else float("nan"),
                "lam_reduction_upper": 2.0 * cov / vh if vh > 0 else float("nan"),
                "frac_coords_reduced": float(np.mean(vc[nz] < vb[nz]))
                if nz.any()
                else float("nan"),
                "total_variance": _total_variance(C),
                "bias_vs_target": _bias_entry(C, tgt)["bias_norm"],
                "bias_vs_grad_J": vs_j["bias_norm"],
                "cosine_with_grad_J": vs_j["cosine"],
            }
    nJ, nP, nH = (float(np.linalg.norm(g)) for g in (gJ, g_paper, gHK))
    return {
        "config": {**config, "lam": float(lam), "n_boot": int(n_boot)},
        "exact": {
            "norm_grad_J": nJ,
            "norm_grad_J_T": float(np.linalg.norm(gJT)),
            "norm_grad_H_K": nH,
            "truncation_bias_reinforce": float(np.linalg.norm(gJT - gJ)),
            "bias_reinforce_paper_exact": float(np.linalg.norm(g_paper - gJ)),
            "cosine_reinforce_paper_exact": float(np.sum(g_paper * gJ) / (nP * nJ))
            if nP > 0 and nJ > 0
            else float("nan"),
            "cosine_grad_H_K_vs_minus_grad_J": float(-np.sum(gHK * gJ) / (nH * nJ))
            if nH > 0 and nJ > 0
            else float("nan"),
        },
        "estimators": estimators,
        "ratios": ratios,
    }


def _exact_gradients(mdp: TabularMDP, theta: np.ndarray, K: int, T: int) -> dict[str, np.ndarray]:
    return {
        "gJ": policy_gradient(mdp, theta),
        "gJT": -grad_hamiltonian(mdp, theta, T),
        "gHK": grad_hamiltonian(mdp, theta, K),
        "g_paper": reinforce_paper_expectation(mdp, theta, T),
    }


def _config(mdp, theta, K, n_rep, N, T, n_windows, buffer_rollouts, quick) -> dict:
    lengths = sample_rollouts(mdp, softmax_policy(theta), 2000, T, np.random.default_rng(0)).lengths
    return {
        "mdp": str(mdp.name),
        "n_states": int(mdp.n_states),
        "n_actions": int(mdp.n_actions),
        "gamma": float(mdp.gamma),
        "K": int(K),
        "n_rep": int(n_rep),
        "batch_size": int(N),
        "horizon": int(T),
        "n_windows": max(1, N * T // K) if n_windows is None else int(n_windows),
        "buffer_rollouts": int(N) if buffer_rollouts is None else int(buffer_rollouts),
        "quick": bool(quick),
        "mean_episode_length": float(lengths.mean()),
        "J": float(mdp.d0 @ value(mdp, softmax_policy(theta))),
    }


def variance_study(
    mdp: TabularMDP,
    theta: np.ndarray,
    lam: float,
    K: int,
    n_rep: int,
    batch_size: int,
    horizon: int,
    rng: np.random.Generator,
    quick: bool = False,
    *,
    n_windows: int | None = None,
    buffer_rollouts: int | None = None,
    n_boot: int = 1000,
) -> dict:
    """Measure Appendix E's claim on ``mdp`` at ``theta``: a JSON-serialisable dict of floats.

    ``n_rep`` repetitions of every estimator of the module docstring, each on its own
    ``batch_size`` trajectories of at most ``horizon`` steps (D2: ``buffer_rollouts`` separate
    rollouts, ``n_windows`` windows; see :func:`estimate_gradients`).  ``quick`` caps
    ``n_rep`` at 1000 and ``n_boot`` at 300 (claims audit ``--quick``).

    Returns ``{"config", "exact", "estimators", "ratios"}``:

    * ``estimators[name]``: ``total_variance`` (trace of the covariance of one repetition's
      estimate), ``bias_norm`` / ``relative_bias`` / ``cosine`` against the exact gradient the
      estimator claims (``target``: grad J for eq. (18), grad H_K for eq. (17)),
      ``bias_vs_grad_J``, ``bias_vs_exact_mean`` (where the exact mean is known:
      ``reinforce`` -> grad J_T, ``reinforce_paper`` -> :func:`reinforce_paper_expectation`,
      ``h_first`` -> grad H_K) and ``mc_error`` = sqrt(total_variance / n_rep), the bias norm
      an unbiased estimator would show from noise alone (``bias_z`` = bias / mc_error).
    * ``ratios["<base>-lam*<h>"]``: ``ratio`` = tr Var[base - lam h] / tr Var[base] with its
      paired bootstrap 95% interval ``lo, hi``; ``predicted_same_sample`` = (1 + lam)^2;
      ``correlation`` of base and h; ``lam_reduction_upper`` = 2 tr Cov / tr Var(h) (the
      variance goes down iff 0 < lam < that, so a negative value means: for no lam > 0);
      ``frac_coords_reduced``; biases of the combination against grad J - lam grad H_K and
      against grad J, and its cosine with grad J."""
    theta, lam, K, n_rep, N, T = _check_inputs(mdp, theta, lam, K, n_rep, batch_size, horizon, rng)
    if quick:
        n_rep = min(n_rep, 1000)
        n_boot = min(n_boot, 300)
    n_boot = check_positive_int("n_boot", n_boot)
    est = estimate_gradients(
        mdp, theta, K, n_rep, N, T, rng, n_windows=n_windows, buffer_rollouts=buffer_rollouts
    )
    cfg = _config(mdp, theta, K, n_rep, N, T, n_windows, buffer_rollouts, quick)
    return _summarise(mdp, theta, est, lam, K, T, rng, n_boot, cfg)


def variance_verdict(study: dict) -> dict[str, str]:
    """One verdict per combined estimator, plus ``"claim"`` for Appendix E as a whole.

    Per combination: ``"holds"`` if the bootstrap 95% interval of Var[combined] / Var[base]
    lies below 1, ``"does not hold"`` if it lies above 1, ``"no effect"`` if the H estimate
    was 0 in every repetition (the combination is the base), ``"inconclusive"`` otherwise.
    ``"claim"``: ``"holds"`` if every combination holds, ``"does not hold"`` if none holds
    and at least one does not, else ``"holds only for: <names>"`` (or ``"inconclusive"``)."""
    out = {}
    for name, r in study["ratios"].items():
        h = name.split("-lam*")[1]
        if study["estimators"][h]["total_variance"] == 0.0:
            out[name] = "no effect"
        elif r["hi"] < 1.0:
            out[name] = "holds"
        elif r["lo"] > 1.0:
            out[name] = "does not hold"
        else:
            out[name] = "inconclusive"
    vals = list(out.values())
    held = sorted(k for k, v in out.items() if v == "holds")
    if held and len(held) == len(vals):
        out["claim"] = "holds"
    elif held:
        out["claim"] = "holds only for: " + ", ".join(held)
    elif "does not hold" in vals:
        out["claim"] = "does not hold"
    else:
        out["claim"] = "inconclusive"
    return out


# ----------------------------------------------------------------------------------------
# the standard configurations for the claims audit
# ----------------------------------------------------------------------------------------


def _greedyish_logits(mdp: TabularMDP, beta: float, n_iter: int = 2000) -> np.ndarray:
    """theta = beta * Q* (Q* by value iteration): a reasonable, still stochastic, policy."""
    V = np.zeros(mdp.n_states)
    for _ in range(n_iter):
        Q = mdp.R + mdp.gamma * (mdp.P @ V)
        V_new = np.where(mdp.terminal, 0.0, Q.max(axis=1))
        if np.max(np.abs(V_new - V)) < 1e-12:
            V = V_new
            break
        V = V_new
    Q = mdp.R + mdp.gamma * (mdp.P @ V)
    return beta * Q / max(float(np.max(np.abs(Q))), 1e-300)


def appendix_e_study(
    quick: bool = False, seed: int = 0, lams=(0.125, 1.0), cases: tuple[str, ...] | None = None
) -> dict:
    """The runs reported in docs/lq_and_variance.md, batch 10 trajectories per repetition,
    10^4 repetitions (``quick``: 10^3, 300 bootstrap resamples instead of 1000):

    * ``frozenlake8x8_K16``: FrozenLake 8x8 slippery, gamma 0.99, T = 200, K = 16 (the
      paper's default), theta = 50 Q*/max|Q*| (success probability ~ 1/3);
    * ``frozenlake8x8_K200``: the same with K = T (eq. (17) on a whole trajectory);
    * ``random10x4_K16``: ``random_mdp(10, 4, 0.9, default_rng(seed + 1), n_terminal=1)``,
      theta ~ N(0, 1) (``default_rng(seed + 2)``), T = 50, K = 16;
    * ``random10x4_K50``: the same with K = T.

    Each at every lam in ``lams`` (the estimates are shared across lam); ``cases`` selects a
    subset by name (default: all four).
    Returns ``{case: {"lam=<lam>": {"study": <variance_study dict>, "verdict": {...}}}}``."""
    rng = np.random.default_rng(seed)
    fl = frozenlake("8x8", is_slippery=True, gamma=0.99)
    th_fl = _greedyish_logits(fl, 50.0)
    rnd = random_mdp(10, 4, 0.9, np.random.default_rng(seed + 1), n_terminal=1)
    th_rnd = np.random.default_rng(seed + 2).normal(size=(10, 4))
    all_cases = {
        "frozenlake8x8_K16": (fl, th_fl, 200, 16),
        "frozenlake8x8_K200": (fl, th_fl, 200, 200),
        "random10x4_K16": (rnd, th_rnd, 50, 16),
        "random10x4_K50": (rnd, th_rnd, 50, 50),
    }
    if cases is not None:
        unknown = sorted(set(cases) - set(all_cases))
        if unknown:
            raise invalid("cases", got=f"unknown {unknown}",
                          accepted=f"names from {sorted(all_cases)}")
        all_cases = {k: v for k, v in all_cases.items() if k in cases}
    n_rep = 1000 if quick else 10_000
    n_boot = 300 if quick else 1000
    out = {}
    for cname, (mdp, theta, T, K) in all_cases.items():
        est = estimate_gradients(mdp, theta, K, n_rep, 10, T, rng)
        cfg = _config(mdp, theta, K, n_rep, 10, T, None, None, quick)
        exact = _exact_gradients(mdp, theta, K, T)
        out[cname] = {}
        for lam in lams:
            st = _summarise(mdp, theta, est, float(lam), K, T, rng, n_boot, cfg, exact)
            out[cname][f"lam={lam:g}"] = {"study": st, "verdict": variance_verdict(st)}
    return out


def _fmt_ratio(x: float) -> str:
    """4 significant digits, or 1 + the deviation when the ratio is within 1% of 1."""
    if abs(x - 1.0) < 0.01:
        return f"1 {'+' if x >= 1 else '-'} {abs(x - 1.0):.2g}"
    return f"{x:.4g}"


def format_study_table(results: dict) -> str:
    """Markdown table of :func:`appendix_e_study` results (one row per case, lam, estimator)."""
    lines = [
        "| case | lam | combination | Var ratio | 95% CI | corr | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for case, by_lam in results.items():
        if case.startswith("_"):
            continue
        for lam, e in by_lam.items():
            for name, r in e["study"]["ratios"].items():
                lines.append(
                    f"| {case} | {lam[4:]} | {name} | {_fmt_ratio(r['ratio'])} | "
                    f"[{_fmt_ratio(r['lo'])}, {_fmt_ratio(r['hi'])}] | "
                    f"{r['correlation']:.3f} | {e['verdict'][name]} |"
                )
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    import argparse
    import json
    import time

    ap = argparse.ArgumentParser(description="Appendix E variance study (docs/lq_and_variance.md)")
    ap.add_argument("--quick", action="store_true", help="10^3 repetitions instead of 10^4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the full results as JSON to this file")
    args = ap.parse_args()
    t0 = time.time()
    res = appendix_e_study(quick=args.quick, seed=args.seed)
    res["_wall_s"] = time.time() - t0
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
    print(format_study_table(res))
    print(f"\nwall time {res['_wall_s']:.1f} s")
