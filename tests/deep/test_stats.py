"""kspin.deep.stats: across-seed statistics against hand-computed answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from kspin.deep.stats import (
    STD_DDOF,
    Comparison,
    Interval,
    Summary,
    bonferroni_confidence,
    compare,
    iqm,
    seed_means,
    std_ratio_ci,
    summarize,
)

R = 999  # modest resample count: the whole file runs in about a second


# --- iqm, std, mean: known answers ----------------------------------------------------


def test_iqm_known_answers() -> None:
    assert iqm(np.arange(1, 9)) == 4.5  # middle 50% of 1..8: 3, 4, 5, 6
    assert iqm([1, 2, 3, 4, 100]) == 3.0  # floor(5/4) = 1 cut each end: 2, 3, 4
    assert iqm([1, 2, 3]) == 2.0  # n < 4: nothing cut, plain mean
    assert iqm([7.5]) == 7.5
    # order does not matter; outliers on both sides are cut
    assert iqm([100, -50, 3, 4, 5, 6, 1000, -1000]) == 4.5


def test_summarize_known_answers() -> None:
    x = [2, 4, 4, 4, 5, 5, 7, 9]  # sum of squared deviations from 5 = 32
    s = summarize(x, n_resamples=R, rng=0)
    assert isinstance(s, Summary)
    assert s.n == 8
    assert s.mean == 5.0
    assert STD_DDOF == 1
    assert s.std == pytest.approx(math.sqrt(32 / 7), rel=1e-15)  # ddof = 1, not 2.0
    assert s.iqm == 4.5  # 4, 4, 5, 5
    assert s.confidence == 0.95 and s.n_resamples == R


# --- bootstrap CIs ----------------------------------------------------------------------


def test_cis_contain_point_estimates_and_are_deterministic() -> None:
    x = np.random.default_rng(7).normal(1000.0, 300.0, size=10)
    s1 = summarize(x, n_resamples=R, rng=3)
    s2 = summarize(x, n_resamples=R, rng=3)
    s3 = summarize(x, n_resamples=R, rng=np.random.default_rng(3))
    assert s1 == s2 == s3  # an int seed and the Generator it seeds give the same result
    for ci, point in ((s1.mean_ci, s1.mean), (s1.std_ci, s1.std), (s1.iqm_ci, s1.iqm)):
        assert ci.method == "BCa"
        assert ci.low < point < ci.high
    assert summarize(x, n_resamples=R, rng=4).mean_ci != s1.mean_ci  # the seed matters
    # a lower level gives a narrower interval from the same resamples
    s50 = summarize(x, confidence=0.5, n_resamples=R, rng=3)
    assert s1.mean_ci.low < s50.mean_ci.low < s50.mean_ci.high < s1.mean_ci.high


def test_mean_ci_of_large_normal_sample_covers_true_mean() -> None:
    mu, sigma, n = 3.0, 2.0, 2000
    x = np.random.default_rng(1).normal(mu, sigma, size=n)
    s = summarize(x, n_resamples=R, rng=0)
    assert s.mean_ci.contains(mu)
    # width close to the normal-theory 2 * 1.96 * sigma / sqrt(n) = 0.175
    width = s.mean_ci.high - s.mean_ci.low
    assert 0.15 < width < 0.20
    assert s.std_ci.contains(sigma)


def test_std_ratio_of_half_spread_is_exactly_half() -> None:
    a = np.array([2871.0, 3551.0, 3445.0, 3506.0, 3460.0, 3000.0, 3300.0, 3100.0])
    b = a.mean() + (a - a.mean()) / 2  # same mean, half the spread about it
    c = compare(a, b, n_resamples=R, rng=0)
    assert isinstance(c, Comparison)
    assert c.n_a == c.n_b == 8
    assert c.std_ratio == pytest.approx(0.5, rel=1e-13)
    assert c.std_b == pytest.approx(c.std_a / 2, rel=1e-13)
    assert c.std_ratio_ci.method == "BCa"
    assert c.std_ratio_ci.low < 0.5 < c.std_ratio_ci.high
    assert c.std_reduction_pct == pytest.approx(50.0, rel=1e-12)
    lo, hi = c.std_ratio_ci.low, c.std_ratio_ci.high
    assert c.std_reduction_pct_ci == Interval(100 * (1 - hi), 100 * (1 - lo), "BCa")
    assert c.std_reduction_pct_ci.contains(50.0)
    assert c.mean_diff == pytest.approx(0.0, abs=1e-9)
    assert c.mean_diff_ci.contains(0.0)
    assert c == compare(a, b, n_resamples=R, rng=0)


def test_compare_independent_samples_of_different_sizes() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 4.0, size=30)
    b = rng.normal(10.0, 1.0, size=20)
    c = compare(a, b, n_resamples=R, rng=1)
    assert (c.n_a, c.n_b) == (30, 20)
    assert c.mean_diff == pytest.approx(b.mean() - a.mean())
    assert c.mean_diff_ci.low < c.mean_diff < c.mean_diff_ci.high
    assert c.mean_diff_ci.low > 5.0  # a clear shift is resolved
    assert c.std_ratio_ci.low < c.std_ratio < c.std_ratio_ci.high < 0.5  # so is the ratio
    assert c.std_reduction_pct_ci.low > 50.0


# --- degenerate cases: defined values, no warnings ---------------------------------------


@pytest.mark.filterwarnings("error")
def test_bonferroni_confidence_known_answers_and_errors() -> None:
    assert bonferroni_confidence(0.95, 1) == 0.95
    assert bonferroni_confidence(0.95, 6) == pytest.approx(1 - 0.05 / 6)
    assert bonferroni_confidence(0.9, 4) == pytest.approx(0.975)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n_tests"):
            bonferroni_confidence(0.95, bad)
    for bad in (0.0, 1.0, "0.95", True):
        with pytest.raises(ValueError, match="confidence"):
            bonferroni_confidence(bad, 6)


def test_bonferroni_interval_widens_the_same_bootstrap() -> None:
    # a std ratio of exactly 0.62 over 20 seeds: its 95% interval excludes 1, the
    # Bonferroni-adjusted one for six tests (99.17%, the same resamples) does not
    z = stats.norm.ppf((np.arange(20) + 0.5) / 20)
    a, b = 1000 + 300 * z, 1000 + 186 * z
    per_task = compare(a, b, 0.95, R, rng=0).std_ratio_ci
    family = compare(a, b, bonferroni_confidence(0.95, 6), R, rng=0).std_ratio_ci
    assert per_task.high < 1 < family.high
    assert family.low < per_task.low and family.method == per_task.method == "BCa"
    assert per_task.contains(0.62) and family.contains(0.62)


def test_one_seed_gives_nan_std_and_cis() -> None:
    s = summarize([5.0], rng=0)
    c = compare([5.0], [1.0, 2.0], n_resamples=R, rng=0)
    assert (s.n, s.mean, s.iqm) == (1, 5.0, 5.0)
    assert math.isnan(s.std)
    for ci in (s.mean_ci, s.std_ci, s.iqm_ci):
        assert ci.method is None and math.isnan(ci.low) and math.isnan(ci.high)
    assert math.isnan(c.std_ratio) and c.std_ratio_ci.method is None
    assert c.mean_diff == -3.5 and c.mean_diff_ci.method is None


@pytest.mark.filterwarnings("error")
def test_constant_sample_gives_zero_width_percentile_intervals() -> None:
    s = summarize([3.3, 3.3, 3.3, 3.3], n_resamples=R, rng=0)
    assert s.std == 0.0  # exactly, not round-off
    assert s.mean == pytest.approx(3.3)
    assert s.std_ci == Interval(0.0, 0.0, "percentile")
    assert s.mean_ci.method == "percentile"
    assert s.mean_ci.low == s.mean_ci.high == pytest.approx(3.3)


def test_two_seeds_std_ci_falls_back_to_percentile() -> None:
    s = summarize([1.0, 2.0], n_resamples=R, rng=0)
    assert s.std == pytest.approx(math.sqrt(0.5))
    assert s.std_ci.method == "percentile"  # jackknife samples of one value have no std
    assert s.std_ci.low == 0.0 and s.std_ci.high == pytest.approx(math.sqrt(0.5))


@pytest.mark.filterwarnings("error")
def test_zero_baseline_std() -> None:
    c = compare([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], n_resamples=R, rng=0)
    c0 = compare([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], n_resamples=R, rng=0)
    assert c.std_a == 0.0 and c.std_ratio == math.inf and c.std_reduction_pct == -math.inf
    assert c.std_ratio_ci.method is None and c.std_reduction_pct_ci.method is None
    assert c.mean_diff == 1.0 and c.mean_diff_ci.contains(1.0)
    assert math.isnan(c0.std_ratio) and math.isnan(c0.std_reduction_pct)
    assert c0.mean_diff_ci == Interval(1.0, 1.0, "percentile")


@pytest.mark.filterwarnings("error")
def test_few_seeds_with_constant_resamples_do_not_crash() -> None:
    # with 3 seeds 1 resample in 9 of each side is constant: ratios 0, inf and 0/0 occur
    c = compare([1.0, 2.0, 3.0], [1.0, 5.0, 3.0], n_resamples=R, rng=0)
    assert c.std_ratio == 2.0
    assert c.std_ratio_ci.low <= 2.0 <= c.std_ratio_ci.high
    assert c.std_ratio_ci.high == math.inf  # the data do not bound the ratio
    assert c.std_reduction_pct_ci.low == -math.inf
    json.dumps(c.to_dict(), allow_nan=False)


# --- to_dict --------------------------------------------------------------------------


def test_to_dict_is_json_ready() -> None:
    s = summarize([5.0], rng=0).to_dict()
    assert json.loads(json.dumps(s, allow_nan=False)) == s
    assert s["std"] is None and s["mean"] == 5.0 and s["n"] == 1 and s["std_ddof"] == 1
    assert s["std_ci"] == {"low": None, "high": None, "method": None}
    c = compare([1.0, 2.0, 4.0, 8.0], [1.0, 2.0, 3.0, 4.0], n_resamples=R, rng=0).to_dict()
    json.dumps(c, allow_nan=False)
    assert set(c) == {
        "n_a", "n_b", "mean_a", "mean_b", "std_a", "std_b", "std_ratio", "std_ratio_ci",
        "std_reduction_pct", "std_reduction_pct_ci", "mean_diff", "mean_diff_ci",
        "confidence", "n_resamples", "std_ddof",
    }
    assert type(c["std_ratio"]) is float and type(c["n_a"]) is int
    assert c["mean_diff_ci"]["method"] == "BCa"


# --- eval.json --------------------------------------------------------------------------


EVAL = {
    "env_id": "Hopper-v5",
    "episodes_per_seed": 3,
    "policy": "deterministic (Gaussian mean), clipped to the action bounds",
    "seeds": {
        "3": {"returns": [10.0, 20.0, 30.0], "lengths": [5, 5, 5], "reset_seeds": [1, 2, 3],
              "mean": 20.0, "std": 8.16},
        "0": {"returns": [1.0, 2.0, 6.0], "lengths": [5, 5, 5], "reset_seeds": [4, 5, 6],
              "mean": 3.0, "std": 2.16},
        "10": {"returns": [-4.0, 0.0, 1.0], "lengths": [5, 5, 5], "reset_seeds": [7, 8, 9],
               "mean": -1.0, "std": 2.16},
    },
    "mean_of_seed_means": 22.0 / 3,
    "std_of_seed_means": 9.03,
}


def test_seed_means_reads_eval_json() -> None:
    seeds, means = seed_means(json.loads(json.dumps(EVAL)))  # as read from a file
    assert seeds == [3, 0, 10]  # ints, in the file's order
    assert all(type(s) is int for s in seeds)
    np.testing.assert_array_equal(means, [20.0, 3.0, -1.0])
    assert means.dtype == np.float64
    s = summarize(means, n_resamples=R, rng=0)
    assert s.mean == pytest.approx(EVAL["mean_of_seed_means"])
    # eval.json's std_of_seed_means uses ddof = 0: sqrt((n - 1) / n) times this std
    assert s.std * math.sqrt(2 / 3) == pytest.approx(float(np.std(means)))


@pytest.mark.parametrize(
    ("bad", "fragment"),
    [
        ([1.0, 2.0], "got list"),
        ({}, "got seeds=None"),
        ({"seeds": {}}, "at least one seed"),
        ({"seeds": {"a": {"returns": [1.0]}}}, "seed key 'a'"),
        ({"seeds": {"0": {"mean": 1.0}}}, "without 'returns'"),
        ({"seeds": {"0": {"returns": [], "mean": None}}}, "no episodes"),
        ({"seeds": {"0": {"returns": [1.0, float("nan")]}}}, "non-finite"),
    ],
)
def test_seed_means_rejects_bad_input(bad: object, fragment: str) -> None:
    with pytest.raises(ValueError, match="^eval_result: got ") as e:
        seed_means(bad)  # type: ignore[arg-type]
    assert fragment in str(e.value)
    assert "accepted: " in str(e.value)


# --- bad input errors name the parameter ---------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"per_seed": []}, "per_seed"),
        ({"per_seed": [[1.0, 2.0], [3.0, 4.0]]}, "per_seed"),
        ({"per_seed": [1.0, float("nan")]}, "per_seed"),
        ({"per_seed": [1.0, math.inf]}, "per_seed"),
        ({"per_seed": ["x", "y"]}, "per_seed"),
        ({"per_seed": [1.0, 2.0], "confidence": 1.5}, "confidence"),
        ({"per_seed": [1.0, 2.0], "confidence": 0.0}, "confidence"),
        ({"per_seed": [1.0, 2.0], "n_resamples": 0}, "n_resamples"),
        ({"per_seed": [1.0, 2.0], "n_resamples": 10.5}, "n_resamples"),
        ({"per_seed": [1.0, 2.0], "rng": None}, "rng"),
        ({"per_seed": [1.0, 2.0], "rng": -1}, "rng"),
    ],
)
def test_summarize_errors_name_the_parameter(kwargs: dict, name: str) -> None:
    kwargs = {"rng": 0, **kwargs}
    with pytest.raises(ValueError, match=f"^{name}: got .*accepted: "):
        summarize(**kwargs)


def test_compare_and_iqm_errors_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="^a: got "):
        compare([], [1.0, 2.0], rng=0)
    with pytest.raises(ValueError, match="^b: got "):
        compare([1.0, 2.0], [1.0, float("nan")], rng=0)
    with pytest.raises(ValueError, match="^rng: got "):
        compare([1.0, 2.0], [1.0, 3.0], rng="0")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^x: got "):
        iqm([])
    with pytest.raises(TypeError):
        summarize([1.0, 2.0])  # type: ignore[call-arg]  # rng is required


# ------------------------------------------------------------ cross-seed policy agreement
from kspin.deep.stats import (  # noqa: E402
    compare_agreement,
    mean_diff_permutation_p,
    pairwise_action_distance,
    policy_disagreement,
    probe_states,
    uniform_disagreement,
)


def _seed_actions(n_seeds: int = 6, n_probe: int = 40, act_dim: int = 3, spread: float = 0.2,
                  seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.5, 0.5, size=(n_probe, act_dim))
    return np.clip(base + spread * rng.normal(size=(n_seeds, n_probe, act_dim)), -1, 1)


def test_identical_policies_disagree_by_zero() -> None:
    a = np.repeat(_seed_actions(1), 5, axis=0)
    assert policy_disagreement(a, -1, 1) == 0.0
    np.testing.assert_array_equal(pairwise_action_distance(a, -1, 1), np.zeros((5, 5)))


def test_a_known_shift_gives_its_known_distance() -> None:
    """Seed j acting as seed 0 shifted by j * c of the action range in every dimension:
    D[i, j] = |i - j| c exactly, and the mean over the 3 pairs of 3 seeds is 4c / 3."""
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 2.0])  # widths 2 and 4
    base = np.random.default_rng(1).uniform(-0.3, 0.3, size=(50, 2)) * (high - low) / 2
    c = 0.1
    a = np.stack([base + j * c * (high - low) for j in range(3)])
    d = pairwise_action_distance(a, low, high)
    np.testing.assert_allclose(d, c * np.abs(np.subtract.outer(range(3), range(3))), atol=1e-12)
    assert policy_disagreement(a, low, high) == pytest.approx(4 * c / 3, abs=1e-12)
    one_dim = a.copy()
    one_dim[..., 1] = base[..., 1]  # only dimension 0 differs: RMS over the 2 dims
    assert pairwise_action_distance(one_dim, low, high)[0, 1] == pytest.approx(c / np.sqrt(2))


def test_uniform_disagreement_known_answers() -> None:
    """The scale of independent uniform actions: E|u - v| = 1/3 in one dimension; the
    policy_disagreement of many such random 'seeds' equals it; towards sqrt(1/6) in many."""
    assert uniform_disagreement(1, 400_000, rng=0) == pytest.approx(1 / 3, abs=2e-3)
    assert uniform_disagreement(64, 200_000, rng=0) == pytest.approx(np.sqrt(1 / 6), abs=5e-3)
    assert uniform_disagreement(3, rng=5) == uniform_disagreement(3, rng=5)  # seeded
    random_seeds = np.random.default_rng(1).uniform(-1, 1, size=(8, 20_000, 3))
    assert policy_disagreement(random_seeds, -1, 1) == pytest.approx(
        uniform_disagreement(3, rng=2), abs=3e-3)
    with pytest.raises(ValueError, match="act_dim: got 0"):
        uniform_disagreement(0, rng=0)
    with pytest.raises(ValueError, match="n_samples: got 10"):
        uniform_disagreement(3, 10, rng=0)


def test_mean_diff_permutation_p_exact_known_answers() -> None:
    """Every split counted: 3 vs 3 fully separated is 2 of 20 splits as extreme (two-sided
    p = 0.1, the floor); 5 vs 5 separated 2 / 252; the same samples give p = 1; the order of
    a and b does not matter for the two-sided test."""
    assert mean_diff_permutation_p([1, 2, 3], [10, 11, 12], rng=0) == pytest.approx(0.1)
    assert mean_diff_permutation_p(range(5), range(100, 105), rng=0) == pytest.approx(2 / 252)
    assert mean_diff_permutation_p([1, 2, 3], [1, 2, 3], rng=0) == pytest.approx(1.0)
    assert mean_diff_permutation_p([4, 1, 7, 2], [3, 9, 8], rng=0) == pytest.approx(
        mean_diff_permutation_p([3, 9, 8], [4, 1, 7, 2], rng=0))
    with pytest.raises(ValueError, match="a: got 1 seed"):
        mean_diff_permutation_p([1.0], [2.0, 3.0], rng=0)


def test_agreement_does_not_depend_on_the_order_of_seeds() -> None:
    a, b = _seed_actions(7, seed=2), _seed_actions(6, spread=0.1, seed=3)
    first = compare_agreement(a, b, -1, 1, n_resamples=500, rng=0).to_dict()
    perm_a, perm_b = np.random.default_rng(4).permutation(7), np.random.default_rng(5).permutation(6)
    again = compare_agreement(a[perm_a], b[perm_b], -1, 1, n_resamples=500, rng=0).to_dict()
    assert first == again
    assert first["ratio"] == pytest.approx(policy_disagreement(b, -1, 1)
                                           / policy_disagreement(a, -1, 1))
    assert first["ratio"] < 1  # b's seeds spread half as much
    ci = first["ratio_ci"]
    assert ci["low"] < first["ratio"] < ci["high"] and ci["method"] == "BCa"


def test_agreement_ci_covers_no_difference_for_the_same_distribution() -> None:
    a, b = _seed_actions(10, seed=6), _seed_actions(10, seed=7)
    r = compare_agreement(a, b, -1, 1, n_resamples=1000, rng=1)
    assert r.ratio_ci.contains(1.0)
    assert r.n_a == r.n_b == 10 and r.n_probe_states == 40


def test_probe_states_draw_per_episode_without_replacement() -> None:
    eps = [np.arange(30.0).reshape(10, 3), 100 + np.arange(6.0).reshape(2, 3)]
    x, origin = probe_states(eps, 4, rng=0)
    assert x.shape == (6, 3) and origin.tolist() == [0] * 4 + [1] * 2
    assert len({tuple(r) for r in x[:4]}) == 4  # distinct states of episode 0
    y, _ = probe_states(eps, 4, rng=0)
    np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(("call", "message"), [
    (lambda: policy_disagreement(np.zeros((1, 3, 2)), -1, 1), r"actions: got 1 seed"),
    (lambda: policy_disagreement(np.zeros((3, 2)), -1, 1), r"actions: got shape \(3, 2\)"),
    (lambda: policy_disagreement(np.zeros((2, 3, 2)), 1, 1), r"high: got high - low"),
    (lambda: compare_agreement(np.zeros((2, 3, 2)), np.zeros((2, 4, 2)), -1, 1, rng=0),
     r"actions_b: got shape \(2, 4, 2\)"),
    (lambda: probe_states([np.zeros((3, 2))], 0, rng=0), r"per_episode: got 0"),
    (lambda: probe_states([np.zeros((3, 2)), np.zeros((3, 4))], 2, rng=0),
     r"episode_obs\[1\]: got shape \(3, 4\)"),
])
def test_agreement_refuses_bad_input_naming_it(call, message) -> None:
    with pytest.raises(ValueError, match=message):
        call()


def test_compare_percentile_is_the_percentile_of_the_same_resamples() -> None:
    """``method="percentile"``: the quantiles of the bootstrap distribution BCa also uses
    (same rng, same resamples), computed here by hand; the point values do not change."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(0, 3, 20), np.concatenate([rng.normal(0, 1, 14), rng.normal(8, 1, 6)])
    bca = compare(a, b, n_resamples=R, rng=3)
    pct = compare(a, b, n_resamples=R, rng=3, method="percentile")
    assert bca.std_ratio_ci.method == "BCa" and pct.std_ratio_ci.method == "percentile"
    assert (pct.std_ratio, pct.mean_diff) == (bca.std_ratio, bca.mean_diff)
    res = stats.bootstrap((a, b), lambda x, y, axis=-1: np.std(y, ddof=1, axis=axis)
                          / np.std(x, ddof=1, axis=axis), n_resamples=R, paired=False,
                          vectorized=True, method="percentile", rng=np.random.default_rng(3))
    dist = np.sort(res.bootstrap_distribution)
    assert pct.std_ratio_ci.low == pytest.approx(np.quantile(dist, 0.025), rel=0.02)
    assert pct.std_ratio_ci.high == pytest.approx(np.quantile(dist, 0.975), rel=0.02)
    with pytest.raises(ValueError, match="^method: got 'bca'"):
        compare(a, b, n_resamples=R, rng=3, method="bca")


def test_std_ratio_ci_is_compares_interval_alone() -> None:
    """``std_ratio_ci``: the interval ``compare`` gives for the std ratio, from the same
    arguments, in both methods and at a Bonferroni level; bad arguments refused by name."""
    rng = np.random.default_rng(11)
    a, b = rng.normal(0, 3, 12), np.concatenate([rng.normal(0, 1, 8), rng.normal(9, 1, 4)])
    for method in ("BCa", "percentile"):
        for conf in (0.95, bonferroni_confidence(0.95, 6)):
            got = std_ratio_ci(a, b, conf, R, rng=5, method=method)
            assert got == compare(a, b, conf, R, rng=5, method=method).std_ratio_ci
    one = std_ratio_ci(a[:1], b, rng=0)  # one seed: undefined, as in compare
    assert one.method is None and math.isnan(one.low) and math.isnan(one.high)
    with pytest.raises(ValueError, match="^method: got 'bca'"):
        std_ratio_ci(a, b, rng=3, method="bca")
    with pytest.raises(ValueError, match="^confidence"):
        std_ratio_ci(a, b, 1.5, rng=3)
