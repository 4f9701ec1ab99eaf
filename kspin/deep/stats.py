"""Across-seed statistics of RL results: mean, std, IQM and bootstrap CIs over seeds.

The unit of observation is one *seed* (one independent training run); its value is the
mean return of its test episodes (:func:`seed_means` reads it from an ``eval.json``, the
dict :func:`kspin.deep.evaluate.evaluate` writes). Returns are in the environment's reward
units (undiscounted sum of rewards per episode). Typical use::

    ev_a = json.loads(Path("runs/q/hopper-ppo/eval.json").read_text())
    ev_b = json.loads(Path("runs/q/hopper-pph/eval.json").read_text())
    _, a = seed_means(ev_a)
    _, b = seed_means(ev_b)
    summarize(a, rng=0).to_dict()   # mean, std, IQM over seeds, each with a 95% CI
    compare(a, b, rng=0).to_dict()  # std(b)/std(a), 100 * (1 - that), mean(b) - mean(a)

Conventions
-----------
* **std over seeds uses ddof = 1** (the sample std, :data:`STD_DDOF`). The seeds are a
  sample from the distribution of training outcomes and the question is that
  distribution's spread; ``benchmarks/bench_ppo_quality.py report`` and every
  "mean ± std over seeds" in ``docs/results.md`` use ddof = 1 too (as does the paper's
  "± over 20 seeds"). Note that ``eval.json``'s own ``std_of_seed_means`` (and each seed's
  ``std`` over its episodes) use ddof = 0: for n seeds it is ``sqrt((n - 1) / n)`` times
  the value here.
* **IQM** is rliable's interquartile mean, ``scipy.stats.trim_mean(x, 0.25)``: the mean
  after cutting ``floor(n / 4)`` values from each end (for n < 4 nothing is cut).
* **Confidence intervals** are two-sided bootstrap intervals over seeds from
  :func:`scipy.stats.bootstrap`, BCa (bias-corrected and accelerated) by default, with
  ``n_resamples`` resamples (default 9999, scipy's). Two configurations are resampled as two
  *independent* samples (``paired=False``): their runs are separate trainings, and the two
  samples may have different sizes. ``scipy.stats.bootstrap`` is used rather than a
  hand-written bootstrap (as in ``bench_ppo_quality.py``'s percentile bootstrap, which this
  module supersedes for new analyses; its published numbers are left as they are) or
  rliable because scipy is already a dependency, it gives BCa intervals (second-order
  accurate, unlike the percentile interval, and correcting for the skew of the bootstrap
  distribution of a std or a ratio of stds), and it handles statistics of two independent
  samples (resampling each separately, with the BCa acceleration from a jackknife over
  both). Its numbers therefore differ from the percentile intervals in ``docs/results.md``.
  :func:`compare` takes ``method="percentile"`` for the percentile interval of the same
  resamples (a sensitivity check: at extreme levels, a Bonferroni-adjusted one say, BCa's
  corrections can move a bound far on a skewed or two-mode sample).
* **Reproducibility**: every function that resamples takes a required ``rng`` (an int seed
  or a :class:`numpy.random.Generator`); an int gives the same result on every call (a
  Generator passed in is advanced). The CIs of one call are drawn one after another from
  that generator, in field order. Nothing else is read or changed: the functions are pure.
* **Degenerate cases**, all without warnings (numpy's and scipy's are silenced inside):

  - n == 1 (one seed): ``mean`` and ``iqm`` are that value, ``std`` is NaN (undefined with
    ddof = 1) and every CI is NaN (method ``None``): one value gives no spread to resample.
  - a bootstrap distribution for which BCa is undefined (for example all seeds equal, so
    every resample gives the same value; or n == 2, whose jackknife samples of one value
    have no std): the interval falls back to the percentile interval of the same
    resamples (method ``"percentile"``); for a constant distribution that is the
    zero-width interval at its value.
  - ratio of stds: ``std(b) / std(a)`` is ``inf`` when ``std(a) == 0 < std(b)`` and NaN when
    both are 0, and then its CI is NaN (every resample of ``a`` has std 0 as well).
    Resamples in which both resampled stds are 0 (0 / 0, possible for few seeds) carry no
    information on the ratio and are dropped before the interval is formed; resamples in
    which only ``std(a*)`` is 0 give ``inf`` and are kept, so an upper bound can be
    ``inf`` (the data do not bound the ratio).
  - a std of a sample whose values are all equal is exactly 0 (not round-off).

* :meth:`to_dict` gives JSON-ready dicts (``json.dumps(d, allow_nan=False)`` works):
  Python floats, with every non-finite value (NaN, ``inf``) as ``None``; the dataclass
  fields keep the distinction.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy import stats

from kspin.deep.divergence import describe
from kspin.validation import invalid

__all__ = [
    "CI_METHODS",
    "STD_DDOF",
    "AgreementComparison",
    "Comparison",
    "Interval",
    "Summary",
    "bonferroni_confidence",
    "compare",
    "compare_agreement",
    "iqm",
    "mean_diff_permutation_p",
    "pairwise_action_distance",
    "policy_disagreement",
    "probe_states",
    "seed_means",
    "summarize",
    "uniform_disagreement",
]

STD_DDOF = 1
"""ddof of every std over seeds in this module (the sample std; see the module docstring)."""

IQM_CUT = 0.25
"""Fraction cut from each end for the interquartile mean (rliable's IQM)."""

DEFAULT_RESAMPLES = 9999
"""Default number of bootstrap resamples (scipy's default)."""

_BATCH_CELLS = 2**22  # resampled values held at once (32 MiB of float64); bounds memory only

# scipy >= 1.15 names the random source ``rng``; older versions (pyproject allows >= 1.10)
# call it ``random_state``. Both accept a numpy Generator.
_RNG_KW = "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"

Rng = int | np.integer | np.random.Generator


# ---------------------------------------------------------------------------------------
# result types


def _jsonable(v: Any) -> Any:
    if isinstance(v, Interval):
        return v.to_dict()
    if isinstance(v, bool | str) or v is None:
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, Sequence):
        return [_jsonable(x) for x in v]
    raise TypeError(f"not JSON-ready: {v!r}")


@dataclass(frozen=True)
class Interval:
    """A two-sided confidence interval ``[low, high]`` in the units of its statistic.

    ``method`` is ``"BCa"``, ``"percentile"`` (BCa undefined for these resamples, see the
    module docstring) or ``None`` (no interval: ``low`` and ``high`` are NaN).
    """

    low: float
    high: float
    method: str | None

    def contains(self, value: float) -> bool:
        """``low <= value <= high`` (False for an undefined interval)."""
        return bool(self.low <= value <= self.high)

    def to_dict(self) -> dict[str, Any]:
        """``{"low": ..., "high": ..., "method": ...}``, non-finite bounds as ``None``."""
        return {"low": _jsonable(self.low), "high": _jsonable(self.high), "method": self.method}


_UNDEFINED = Interval(math.nan, math.nan, None)


@dataclass(frozen=True)
class Summary:
    """Across-seed summary of one configuration (returns in reward units).

    Attributes:
        n: number of seeds.
        mean: mean over seeds of the per-seed values.
        std: std over seeds, ddof = 1 (NaN for n == 1).
        iqm: interquartile mean over seeds (``trim_mean(x, 0.25)``).
        mean_ci, std_ci, iqm_ci: bootstrap CIs over seeds of the three.
        confidence: the CIs' confidence level, e.g. 0.95.
        n_resamples: bootstrap resamples per CI.
    """

    n: int
    mean: float
    std: float
    iqm: float
    mean_ci: Interval
    std_ci: Interval
    iqm_ci: Interval
    confidence: float
    n_resamples: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the fields (CIs as dicts), plus ``"std_ddof": 1``."""
        d = {f.name: _jsonable(getattr(self, f.name)) for f in fields(self)}
        d["std_ddof"] = STD_DDOF
        return d


@dataclass(frozen=True)
class Comparison:
    """Configuration ``b`` (e.g. PPO+H) against configuration ``a`` (e.g. PPO), over seeds.

    Attributes:
        n_a, n_b: numbers of seeds.
        mean_a, mean_b, std_a, std_b: means and stds (ddof = 1) over seeds, reward units.
        std_ratio: ``std_b / std_a`` (dimensionless; ``inf`` if ``std_a == 0 < std_b``,
            NaN if both are 0 or either is undefined).
        std_ratio_ci: its bootstrap CI (the two samples resampled independently).
        std_reduction_pct: ``100 * (1 - std_ratio)``, percent (positive: ``b`` spreads less).
        std_reduction_pct_ci: ``[100 * (1 - high), 100 * (1 - low)]`` of ``std_ratio_ci``.
        mean_diff: ``mean_b - mean_a``, reward units.
        mean_diff_ci: its bootstrap CI.
        confidence, n_resamples: as in :class:`Summary`.
    """

    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    std_a: float
    std_b: float
    std_ratio: float
    std_ratio_ci: Interval
    std_reduction_pct: float
    std_reduction_pct_ci: Interval
    mean_diff: float
    mean_diff_ci: Interval
    confidence: float
    n_resamples: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the fields (CIs as dicts), plus ``"std_ddof": 1``."""
        d = {f.name: _jsonable(getattr(self, f.name)) for f in fields(self)}
        d["std_ddof"] = STD_DDOF
        return d


# ---------------------------------------------------------------------------------------
# input


def seed_means(eval_result: Mapping[str, Any], skip_diverged: bool = False
               ) -> tuple[list[int], np.ndarray]:
    """The seeds of an ``eval.json`` dict and each seed's mean test return.

    Args:
        eval_result: the dict :func:`kspin.deep.evaluate.evaluate` returns (and a run
            writes to ``eval.json``): ``{"seeds": {"<seed>": {"returns": [...], ...}}, ...}``.
        skip_diverged: leave out the seeds whose training diverged (their entry has a
            ``diverged`` record and no returns); by default such a seed is an error, so
            that no comparison silently drops it.

    Returns:
        ``(seeds, means)``: the seeds as ints in the dict's order, and a float64 array of
        shape ``[len(seeds)]`` with each seed's mean over its episodes' ``returns`` (reward
        units; recomputed from the returns, not read from ``"mean"``).

    Raises:
        ValueError: ``"eval_result: got ..., accepted: ..."`` when it is not such a dict, has
            no seeds, a seed key is not an int, or a seed has no (finite) episode returns;
            naming the divergence when a seed diverged (unless ``skip_diverged``).
    """
    accepted = 'an eval.json dict {"seeds": {"<int seed>": {"returns": [float, ...]}}}'
    if not isinstance(eval_result, Mapping):
        raise ValueError(f"eval_result: got {type(eval_result).__name__}, accepted: {accepted}")
    per_seed = eval_result.get("seeds")
    if not isinstance(per_seed, Mapping) or not per_seed:
        raise ValueError(f"eval_result: got seeds={per_seed!r}, accepted: {accepted} "
                         "with at least one seed")
    seeds: list[int] = []
    means: list[float] = []
    for key, rec in per_seed.items():
        try:
            seed = int(key)
        except (TypeError, ValueError):
            raise ValueError(f"eval_result: got seed key {key!r}, accepted: {accepted}") from None
        if isinstance(rec, Mapping) and isinstance(rec.get("diverged"), Mapping):
            if skip_diverged:
                continue
            try:
                what = describe(rec["diverged"])
            except KeyError:
                what = f"seed {key} diverged"
            raise ValueError(f"eval_result: {what}, so it has no test return; accepted: "
                             "seeds that finished (skip_diverged=True leaves it out)")
        returns = rec.get("returns") if isinstance(rec, Mapping) else None
        if returns is None:
            raise ValueError(f"eval_result: got seed {key!r} without 'returns', "
                             f"accepted: {accepted}")
        r = np.asarray(returns, dtype=np.float64)
        if r.ndim != 1 or r.size == 0:
            raise ValueError(f"eval_result: got seed {key!r} with no episodes "
                             f"(returns={returns!r}), accepted: at least one episode per seed")
        if not np.isfinite(r).all():
            raise ValueError(f"eval_result: got non-finite returns for seed {key!r}, "
                             "accepted: finite returns")
        seeds.append(seed)
        means.append(float(r.mean()))
    return seeds, np.asarray(means, dtype=np.float64)


def _sample(x: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise invalid(name, x, "a 1-D array of per-seed values") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name}: got shape {arr.shape}, accepted: a non-empty 1-D array "
                         "of per-seed values")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: got non-finite values {arr.tolist()}, accepted: finite values")
    return arr


def _check_confidence(confidence: float) -> None:
    if isinstance(confidence, bool) or not isinstance(confidence, int | float | np.floating) \
            or not 0.0 < float(confidence) < 1.0:
        raise invalid("confidence", confidence, "a float in (0, 1)")


def _check_method(method: str) -> None:
    if method not in CI_METHODS:
        raise invalid("method", method, f"one of {list(CI_METHODS)}")


def _options(confidence: float, n_resamples: int, rng: Rng) -> np.random.Generator:
    _check_confidence(confidence)
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int | np.integer) \
            or n_resamples < 1:
        raise invalid("n_resamples", n_resamples, "an int >= 1")
    return _generator(rng)


def _generator(rng: Rng) -> np.random.Generator:
    """``rng`` itself if it is a Generator, else a new one seeded with the int ``rng``."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise invalid("rng", rng, "an int seed >= 0 or a numpy.random.Generator")


# ---------------------------------------------------------------------------------------
# statistics (vectorised along ``axis``, as scipy.stats.bootstrap calls them)


def _std(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sample std (ddof = 1) along ``axis``; NaN for fewer than 2 values, 0 when all equal."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[axis] <= STD_DDOF:
        return np.full(np.delete(x.shape, axis if axis >= 0 else x.ndim + axis), np.nan)
    s = np.std(x, axis=axis, ddof=STD_DDOF)
    return np.where(np.ptp(x, axis=axis) == 0, 0.0, s)


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def _iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(x, IQM_CUT, axis=axis)


def _std_ratio(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return _std(b, axis) / _std(a, axis)


def _mean_diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(b, axis=axis) - np.mean(a, axis=axis)


def iqm(x: Any) -> float:
    """Interquartile mean of a 1-D sample (rliable's IQM): ``scipy.stats.trim_mean(x, 0.25)``.

    The mean after cutting ``floor(n / 4)`` values from each end; in the units of ``x``.
    Raises ValueError (``"x: got ..."``) for an empty, non-1-D or non-finite ``x``.
    """
    return float(_iqm(_sample(x, "x")))


CI_METHODS = ("BCa", "percentile")


def _ci(
    data: tuple[np.ndarray, ...],
    statistic: Callable[..., np.ndarray],
    point: float,
    confidence: float,
    n_resamples: int,
    gen: np.random.Generator,
    method: str = "BCa",
) -> Interval:
    """BCa (or, with ``method="percentile"``, percentile) interval of ``statistic`` over
    ``data`` (independent samples), see module doc."""
    if not math.isfinite(point) or any(x.size < 2 for x in data):
        return _UNDEFINED
    batch = max(1, _BATCH_CELLS // sum(x.size for x in data))
    common = dict(paired=False, vectorized=True, confidence_level=confidence, batch=batch)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        # draw the resamples once (the percentile CI of this call is not used) ...
        res = stats.bootstrap(data, statistic, n_resamples=n_resamples, method="percentile",
                              **common, **{_RNG_KW: gen})
        dist = np.asarray(res.bootstrap_distribution, dtype=np.float64)
        dist = dist[~np.isnan(dist)]  # 0 / 0 resamples of a ratio
        if dist.size == 0:
            return _UNDEFINED
        prev = SimpleNamespace(bootstrap_distribution=dist)
        # ... then form BCa (or, where BCa is undefined, percentile) from the kept ones
        for m in CI_METHODS[CI_METHODS.index(method):]:
            r = stats.bootstrap(data, statistic, n_resamples=0, bootstrap_result=prev,
                                method=m, **common, **{_RNG_KW: gen})
            lo, hi = float(r.confidence_interval.low), float(r.confidence_interval.high)
            if not (math.isnan(lo) or math.isnan(hi)):
                return Interval(lo, hi, m)
    return _UNDEFINED


# ---------------------------------------------------------------------------------------
# API


def summarize(
    per_seed: Any,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    *,
    rng: Rng,
) -> Summary:
    """Mean, std (ddof = 1) and IQM over seeds, each with a bootstrap CI over seeds.

    Args:
        per_seed: 1-D array of shape ``[n_seeds]``, one value per seed (e.g. the mean test
            return from :func:`seed_means`); finite, at least one.
        confidence: confidence level of the two-sided CIs, in (0, 1).
        n_resamples: bootstrap resamples per CI.
        rng: int seed or numpy Generator (the three CIs are drawn from it in turn).

    Returns:
        :class:`Summary`. With one seed, ``std`` and every CI are NaN (module docstring).

    Raises:
        ValueError: naming ``per_seed``, ``confidence``, ``n_resamples`` or ``rng``.
    """
    x = _sample(per_seed, "per_seed")
    gen = _options(confidence, n_resamples, rng)
    conf, nres = float(confidence), int(n_resamples)
    mean, std, q = float(_mean(x)), float(_std(x)), float(_iqm(x))
    return Summary(
        n=int(x.size),
        mean=mean,
        std=std,
        iqm=q,
        mean_ci=_ci((x,), _mean, mean, conf, nres, gen),
        std_ci=_ci((x,), _std, std, conf, nres, gen),
        iqm_ci=_ci((x,), _iqm, q, conf, nres, gen),
        confidence=conf,
        n_resamples=nres,
    )


def compare(
    a: Any,
    b: Any,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    *,
    rng: Rng,
    method: str = "BCa",
) -> Comparison:
    """Configuration ``b`` against baseline ``a``: ratio and reduction of the std, mean shift.

    ``std_ratio = std(b) / std(a)``, ``std_reduction_pct = 100 * (1 - std_ratio)`` (the
    paper's "reduces the across-seed std by X%") and ``mean_diff = mean(b) - mean(a)``, with
    bootstrap CIs in which ``a`` and ``b`` are resampled independently (``paired=False``).

    Args:
        a: 1-D array ``[n_a]`` of per-seed values of the baseline (e.g. PPO), finite.
        b: 1-D array ``[n_b]`` of per-seed values of the other configuration (e.g. PPO+H).
        confidence: confidence level of the two-sided CIs, in (0, 1).
        n_resamples: bootstrap resamples per CI.
        rng: int seed or numpy Generator (the ratio's CI is drawn first, then the mean's).
        method: ``"BCa"`` (the default; percentile where BCa is undefined) or
            ``"percentile"``: the interval formed from the resamples. The same ``rng`` gives
            the same resamples either way, so the two can be read side by side.

    Returns:
        :class:`Comparison`. ``std_a == 0`` gives ``std_ratio`` ``inf`` (or NaN if
        ``std_b == 0`` too) with NaN CIs; one seed on either side gives a NaN ratio and NaN
        CIs (module docstring).

    Raises:
        ValueError: naming ``a``, ``b``, ``confidence``, ``n_resamples`` or ``rng``.
    """
    xa, xb = _sample(a, "a"), _sample(b, "b")
    gen = _options(confidence, n_resamples, rng)
    _check_method(method)
    conf, nres = float(confidence), int(n_resamples)
    ratio = float(_std_ratio(xa, xb))
    ratio_ci = _ci((xa, xb), _std_ratio, ratio, conf, nres, gen, method)
    red_ci = (_UNDEFINED if ratio_ci.method is None
              else Interval(100.0 * (1.0 - ratio_ci.high), 100.0 * (1.0 - ratio_ci.low),
                            ratio_ci.method))
    diff = float(_mean_diff(xa, xb))
    return Comparison(
        n_a=int(xa.size),
        n_b=int(xb.size),
        mean_a=float(_mean(xa)),
        mean_b=float(_mean(xb)),
        std_a=float(_std(xa)),
        std_b=float(_std(xb)),
        std_ratio=ratio,
        std_ratio_ci=ratio_ci,
        std_reduction_pct=100.0 * (1.0 - ratio),
        std_reduction_pct_ci=red_ci,
        mean_diff=diff,
        mean_diff_ci=_ci((xa, xb), _mean_diff, diff, conf, nres, gen, method),
        confidence=conf,
        n_resamples=nres,
    )


def std_ratio_ci(a: Any, b: Any, confidence: float = 0.95,
                 n_resamples: int = DEFAULT_RESAMPLES, *, rng: Rng, method: str = "BCa"
                 ) -> Interval:
    """The bootstrap CI of ``std(b) / std(a)`` alone: :func:`compare`'s ``std_ratio_ci``
    without the mean difference's resamples (the same arguments give the same interval).

    Args and Raises: as :func:`compare`'s.
    """
    xa, xb = _sample(a, "a"), _sample(b, "b")
    gen = _options(confidence, n_resamples, rng)
    _check_method(method)
    return _ci((xa, xb), _std_ratio, float(_std_ratio(xa, xb)), float(confidence),
               int(n_resamples), gen, method)


def bonferroni_confidence(confidence: float, n_tests: int) -> float:
    """The per-interval confidence level that makes ``n_tests`` intervals hold jointly.

    Bonferroni: ``1 - (1 - confidence) / n_tests``. With that level for each of ``n_tests``
    two-sided intervals, the chance that any of them misses its true value is at most
    ``1 - confidence``, whatever the dependence between the tests (for six tasks at 0.95:
    ``1 - 0.05 / 6 = 0.99167`` per interval). Pass the result as ``confidence`` to
    :func:`compare` or :func:`summarize` (same bootstrap, same ``rng``: the same resamples,
    wider quantiles); an interval that excludes a value at this level rejects it with a
    family-wise error rate of at most ``1 - confidence``. Simpler and more conservative
    than Holm's step-down, which needs a p-value per test. Pure.

    Args:
        confidence: the family-wise confidence level, in (0, 1).
        n_tests: the number of intervals in the family, an int >= 1 (1 gives
            ``confidence`` itself).

    Raises:
        ValueError: naming ``confidence`` or ``n_tests``.
    """
    _check_confidence(confidence)
    if isinstance(n_tests, bool) or not isinstance(n_tests, int | np.integer) or n_tests < 1:
        raise invalid("n_tests", n_tests, "an int >= 1")
    return 1.0 - (1.0 - float(confidence)) / int(n_tests)


# ---------------------------------------------------------------------------------------
# cross-seed policy agreement (docs/results.md, "Cross-seed policy agreement")
#
# The paper's claim is that the H-term makes training converge to one stationary policy
# whatever the seed. Measured directly: the seeds' deterministic actions on one common set
# of probe states, and how far apart they are.


def probe_states(episode_obs: Sequence[Any], per_episode: int, *, rng: Rng) -> tuple[
        np.ndarray, np.ndarray]:
    """The probe set: ``per_episode`` states drawn uniformly without replacement from each
    recorded test episode (all of its states if it is shorter), concatenated.

    Args:
        episode_obs: one ``[T_i, obs_dim]`` array of raw observations per test episode (one
            episode per seed of every arm compared: the same set for all arms).
        per_episode: states drawn per episode, >= 1.
        rng: int seed or numpy Generator (the draws, episode after episode).

    Returns:
        ``(states [P, obs_dim], origin [P])``: the states, and the index in
        ``episode_obs`` of the episode each came from.
    """
    if isinstance(per_episode, bool) or not isinstance(per_episode, int | np.integer) \
            or per_episode < 1:
        raise invalid("per_episode", per_episode, "an int >= 1")
    gen = _generator(rng)
    if len(episode_obs) == 0:
        raise invalid("episode_obs", got="no episodes", accepted="one [T, obs_dim] array per "
                      "test episode, at least one")
    chosen, origin = [], []
    dim = None
    for i, ep in enumerate(episode_obs):
        x = np.asarray(ep, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] == 0 or (dim is not None and x.shape[1] != dim):
            raise ValueError(f"episode_obs[{i}]: got shape {x.shape}, accepted: [T >= 1, "
                             f"{'obs_dim' if dim is None else dim}]")
        dim = x.shape[1]
        take = np.sort(gen.choice(x.shape[0], min(per_episode, x.shape[0]), replace=False))
        chosen.append(x[take])
        origin.append(np.full(take.size, i))
    return np.concatenate(chosen), np.concatenate(origin)


def _actions(actions: Any, low: Any, high: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: got shape {a.shape}, accepted: [n_seeds, n_probe_states, "
                         "act_dim]")
    if not np.isfinite(a).all():
        raise invalid(name, got="non-finite entries", accepted="finite actions")
    lo = np.broadcast_to(np.asarray(low, dtype=np.float64), a.shape[-1:])
    hi = np.broadcast_to(np.asarray(high, dtype=np.float64), a.shape[-1:])
    width = hi - lo
    if not (np.isfinite(width).all() and (width > 0).all()):
        raise invalid("high", got=f"high - low = {width.tolist()}", accepted="finite action "
                      "bounds with high > low in every dimension")
    return a, width


def mean_diff_permutation_p(a: Any, b: Any, n_resamples: int = DEFAULT_RESAMPLES, *,
                            rng: Rng) -> float:
    """Two-sided permutation test of ``mean(b) - mean(a)`` over seed means, over the splits
    of the pooled seeds into groups of ``len(a)`` and ``len(b)``
    (``scipy.stats.permutation_test``, independent samples; exact, over every split, when
    there are at most ``n_resamples`` of them, as for 3 or 5 seeds a side). The p is
    scipy's two-sided one: twice the smaller of the two one-sided shares (the splits whose
    difference is at least, and at most, the observed one), capped at 1. With equal group
    sizes that is the share of splits at least as extreme in absolute value.

    Where a bootstrap over 3 to 5 seeds undercovers, this test holds its level; its p cannot
    go below ``2 / C(len(a) + len(b), len(a))`` (0.1 for 3 seeds a side).

    Args:
        a: ``[n_a]`` per-seed means of one side (e.g. kspin), at least 2.
        b: ``[n_b]`` per-seed means of the other (e.g. SB3), at least 2.
        n_resamples: random splits drawn when the exact test has more splits than this.
        rng: int seed or numpy Generator (used only when the test is not exact).
    """
    x, y = _sample(a, "a"), _sample(b, "b")
    for name, v in (("a", x), ("b", y)):
        if v.size < 2:
            raise ValueError(f"{name}: got {v.size} seed, accepted: at least 2 seeds")
    gen = _options(0.95, n_resamples, rng)  # the confidence is not used here
    res = stats.permutation_test((x, y), _mean_diff, permutation_type="independent",
                                 alternative="two-sided", n_resamples=int(n_resamples),
                                 vectorized=True, **{_RNG_KW: gen})
    return float(res.pvalue)


def pairwise_action_distance(actions: Any, low: Any, high: Any) -> np.ndarray:
    """``D[i, j]``: how far apart seeds ``i`` and ``j`` act on the probe set.

        D[i, j] = mean_x sqrt( mean_d ((a_i(x)_d - a_j(x)_d) / (high_d - low_d))^2 )

    the root-mean-square difference of the two deterministic actions per probe state, each
    action dimension in units of its range (so 0 <= D <= 1 for actions within the bounds),
    averaged over the probe states.

    Args:
        actions: ``[n_seeds, P, act_dim]``, seed ``i``'s deterministic action on probe state
            ``x`` (clipped to the bounds, as it acts in the env).
        low: the action lower bounds, ``[act_dim]`` (or a scalar).
        high: the action upper bounds, ``[act_dim]`` (or a scalar).

    Returns:
        ``[n_seeds, n_seeds]``, symmetric, zero diagonal.
    """
    a, width = _actions(actions, low, high, "actions")
    z = a / width
    diff = z[:, None] - z[None, :]  # [S, S, P, d]
    dist = np.sqrt(np.mean(diff**2, axis=-1)).mean(axis=-1)
    np.fill_diagonal(dist, 0.0)
    return dist


def _pair_mean(dist: np.ndarray, idx: np.ndarray, axis: int = -1) -> np.ndarray:
    """Mean of ``dist[p, q]`` over the pairs of resampled seeds ``idx`` that are two
    different seeds (a seed drawn twice is not a pair of seeds); NaN if there is none."""
    idx = np.moveaxis(np.asarray(idx), axis, -1).astype(np.int64)
    vals = dist[idx[..., :, None], idx[..., None, :]]
    distinct = idx[..., :, None] != idx[..., None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (vals * distinct).sum((-1, -2)) / distinct.sum((-1, -2))


def policy_disagreement(actions: Any, low: Any, high: Any) -> float:
    """The mean pairwise action distance between seeds (:func:`pairwise_action_distance`
    over all pairs ``i < j``): 0 when every seed acts alike on every probe state."""
    a, _ = _actions(actions, low, high, "actions")
    if a.shape[0] < 2:
        raise ValueError(f"actions: got {a.shape[0]} seed, accepted: at least 2 seeds")
    return _mean_over_pairs(pairwise_action_distance(a, low, high))


def uniform_disagreement(act_dim: int, n_samples: int = 1_000_000, *, rng: Rng) -> float:
    """The disagreement of two policies that act independently and uniformly at random on
    the action box: a scale for :func:`policy_disagreement`'s values (seeds whose policies
    differ about this much agree no more than random actions would).

        E_{u, v ~ U[0, 1]^d} sqrt( mean_d (u_d - v_d)^2 )

    estimated by Monte Carlo (standard error below 3e-4 at the default ``n_samples``).
    ``act_dim = 1``: ``E|u - v| = 1/3``; it rises towards ``sqrt(1/6) = 0.408`` as ``d``
    grows (0.382 at Hopper's 3, 0.395 at HalfCheetah's 6, with ``rng=0``).

    Args:
        act_dim: ``d``, the action dimensions, an int >= 1.
        n_samples: Monte Carlo draws, an int >= 1000.
        rng: int seed or numpy Generator.
    """
    if not (isinstance(act_dim, (int, np.integer)) and not isinstance(act_dim, bool)
            and act_dim >= 1):
        raise ValueError(f"act_dim: got {act_dim!r}, accepted: an int >= 1")
    if not (isinstance(n_samples, (int, np.integer)) and not isinstance(n_samples, bool)
            and n_samples >= 1000):
        raise ValueError(f"n_samples: got {n_samples!r}, accepted: an int >= 1000")
    gen = np.random.default_rng(rng)
    total, left, chunk = 0.0, int(n_samples), 100_000
    while left:
        n = min(chunk, left)
        u, v = gen.random((n, act_dim)), gen.random((n, act_dim))
        total += float(np.sqrt(np.mean((u - v) ** 2, axis=-1)).sum())
        left -= n
    return total / int(n_samples)


def _mean_over_pairs(dist: np.ndarray) -> float:
    """Mean of a symmetric distance matrix over its pairs ``i < j``."""
    return float(dist[np.triu_indices(len(dist), 1)].mean())


@dataclass(frozen=True)
class AgreementComparison:
    """Cross-seed disagreement of configuration ``b`` against ``a`` on one probe set.

    Attributes:
        n_a, n_b: numbers of seeds.
        disagreement_a, disagreement_b: mean pairwise action distance between seeds
            (:func:`policy_disagreement`; fractions of the action range).
        ratio: ``disagreement_b / disagreement_a`` (below 1: ``b``'s seeds agree more).
        ratio_ci: bootstrap CI over seeds (each configuration's seeds resampled
            independently; pairs of a seed with itself left out).
        n_probe_states: probe states.
        confidence, n_resamples: as in :class:`Summary`.
    """

    n_a: int
    n_b: int
    disagreement_a: float
    disagreement_b: float
    ratio: float
    ratio_ci: Interval
    n_probe_states: int
    confidence: float
    n_resamples: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the fields (the CI as a dict)."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in fields(self)}


def compare_agreement(
    actions_a: Any,
    actions_b: Any,
    low: Any,
    high: Any,
    confidence: float = 0.95,
    n_resamples: int = DEFAULT_RESAMPLES,
    *,
    rng: Rng,
) -> AgreementComparison:
    """How much more (ratio < 1) or less the seeds of ``b`` agree than those of ``a``.

    Args:
        actions_a: ``[n_a, P, act_dim]`` deterministic actions of ``a``'s seeds (e.g. PPO)
            on the probe set, at least 2 seeds.
        actions_b: ``[n_b, P, act_dim]`` of ``b``'s seeds (e.g. PPO+H) on the *same* probe
            states (the same ``P``).
        low: the action lower bounds.
        high: the action upper bounds.
        confidence: of the bootstrap CI (BCa, percentile where BCa is undefined, as
            :func:`compare`).
        n_resamples: bootstrap resamples of the CI.
        rng: int seed or numpy Generator.

    Returns:
        :class:`AgreementComparison`; its values do not depend on the order of the seeds.
    """
    a, _ = _actions(actions_a, low, high, "actions_a")
    b, _ = _actions(actions_b, low, high, "actions_b")
    if a.shape[1:] != b.shape[1:]:
        raise ValueError(f"actions_b: got shape {b.shape}, accepted: [n_b, {a.shape[1]}, "
                         f"{a.shape[2]}] (the same probe states and action size as actions_a)")
    for name, x in (("actions_a", a), ("actions_b", b)):
        if x.shape[0] < 2:
            raise ValueError(f"{name}: got {x.shape[0]} seed, accepted: at least 2 seeds")
    gen = _options(confidence, n_resamples, rng)
    # the seeds in a canonical order (by their actions' bytes), so that the bootstrap's
    # draws, and so the interval too, do not depend on the order the seeds were given in
    a = a[sorted(range(len(a)), key=lambda i: a[i].tobytes())]
    b = b[sorted(range(len(b)), key=lambda i: b[i].tobytes())]
    da, db = pairwise_action_distance(a, low, high), pairwise_action_distance(b, low, high)
    dis_a, dis_b = _mean_over_pairs(da), _mean_over_pairs(db)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = float(np.float64(dis_b) / dis_a)

    def stat(ia: np.ndarray, ib: np.ndarray, axis: int = -1) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return _pair_mean(db, ib, axis) / _pair_mean(da, ia, axis)

    idx = (np.arange(len(da), dtype=np.float64), np.arange(len(db), dtype=np.float64))
    return AgreementComparison(
        n_a=len(da), n_b=len(db), disagreement_a=dis_a, disagreement_b=dis_b, ratio=ratio,
        ratio_ci=_ci(idx, stat, ratio, float(confidence), int(n_resamples), gen),
        n_probe_states=int(a.shape[1]), confidence=float(confidence),
        n_resamples=int(n_resamples))
