"""Proportional PER (Schaul et al. 2016): sum tree invariants, sampling law, IS weights."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

from kspin.deep.prioritized import PrioritizedSampler, SumTree, beta_schedule


class FixedUniforms:
    """Stands in for a ``numpy.random.Generator``: ``random(n)`` returns given values."""

    def __init__(self, u: list[float]) -> None:
        self.u = np.asarray(u, dtype=np.float64)

    def random(self, n: int) -> np.ndarray:
        assert n == len(self.u)
        return self.u.copy()


def assert_tree_consistent(tree: SumTree) -> None:
    """Every internal node is exactly the sum of its children; padding leaves are 0."""
    t = tree.tree
    k = np.arange(1, tree.pow2)
    np.testing.assert_array_equal(t[:, k], t[:, 2 * k] + t[:, 2 * k + 1])
    np.testing.assert_array_equal(t[:, tree.pow2 + tree.capacity :], 0.0)
    leaves = tree.leaves(tree.capacity)
    np.testing.assert_allclose(tree.total(), leaves.sum(axis=1), rtol=1e-12, atol=0.0)


def draw_counts(sampler: PrioritizedSampler, seed: int, n_draws: int, batch: int, size: int):
    rng = np.random.default_rng(seed)
    counts = np.zeros(sampler.capacity, dtype=np.int64)
    for _ in range(n_draws // batch):
        idx, _ = sampler.sample([rng], batch=batch, size=size, beta=0.4)
        counts += np.bincount(idx[0], minlength=sampler.capacity)
    return counts


# ---------------------------------------------------------------- sampling law


TD = np.array([0.1, 0.5, 1.0, 2.0, 3.0, 0.0, 4.0, 0.2])


def sampler_with_td(alpha: float = 0.6, capacity: int = 10) -> PrioritizedSampler:
    smp = PrioritizedSampler(1, capacity, alpha=alpha)
    idx = np.arange(len(TD))[None, :]
    smp.add(idx)
    smp.update(idx, TD[None, :])
    return smp


@pytest.mark.parametrize("batch", [1, 64])
def test_sampling_is_proportional_to_priority(batch: int) -> None:
    """Chi-square goodness of fit of ~20k draws to P(i) = p_i^alpha / sum p^alpha.

    batch=1 is a plain multinomial draw (the test is calibrated); batch=64 is stratified
    (less variance than multinomial, so the test is conservative but still has power).
    """
    alpha, n = 0.6, len(TD)
    smp = sampler_with_td(alpha, capacity=10)  # slots 8, 9 are never added
    counts = draw_counts(smp, seed=2024, n_draws=20_032, batch=batch, size=n)
    assert counts[n:].sum() == 0  # empty slots are never drawn
    obs = counts[:n]
    p_true = (TD + smp.eps) ** alpha
    p_true /= p_true.sum()
    assert chisquare(obs, obs.sum() * p_true).pvalue > 1e-3
    # Power: the same test rejects wrong laws (alpha 0.5 instead of 0.6, alpha ignored, uniform).
    for wrong in ((TD + smp.eps) ** 0.5, TD + smp.eps, np.ones(n)):
        wrong = wrong / wrong.sum()
        assert chisquare(obs, obs.sum() * wrong).pvalue < 1e-3


def test_alpha_zero_is_uniform() -> None:
    smp = sampler_with_td(alpha=0.0, capacity=8)
    np.testing.assert_array_equal(smp.tree.leaves(8), 1.0)
    _, w = smp.sample([np.random.default_rng(0)], batch=16, size=8, beta=1.0)
    np.testing.assert_array_equal(w, 1.0)


# ---------------------------------------------------------------- sum tree


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_updates_keep_totals(data: st.DataObject) -> None:
    n_seeds = data.draw(st.integers(1, 3))
    capacity = data.draw(st.integers(1, 37))
    tree = SumTree(n_seeds, capacity)
    model = np.zeros((n_seeds, capacity))
    pri = st.one_of(st.just(0.0), st.floats(0.0, 1e3, allow_nan=False, allow_infinity=False))
    for _ in range(data.draw(st.integers(1, 6))):
        b = data.draw(st.integers(0, 12))
        idx = np.array(
            data.draw(
                st.lists(
                    st.lists(st.integers(0, capacity - 1), min_size=b, max_size=b),
                    min_size=n_seeds,
                    max_size=n_seeds,
                )
            ),
            dtype=np.int64,
        ).reshape(n_seeds, b)
        val = np.array(
            data.draw(
                st.lists(st.lists(pri, min_size=b, max_size=b), min_size=n_seeds, max_size=n_seeds)
            ),
            dtype=np.float64,
        ).reshape(n_seeds, b)
        tree.update(idx, val)
        for s in range(n_seeds):
            for j in range(b):  # reference model: sequential writes, the last one wins
                model[s, idx[s, j]] = val[s, j]
        np.testing.assert_array_equal(tree.leaves(capacity), model)
        assert_tree_consistent(tree)


def test_duplicate_index_last_wins() -> None:
    tree = SumTree(2, 5)
    tree.update(
        np.array([[3, 3, 1, 3], [0, 0, 0, 0]]), np.array([[1.0, 2.0, 5.0, 7.0], [4, 3, 2, 9]])
    )
    np.testing.assert_array_equal(tree.leaves(5), [[0, 5, 0, 7, 0], [9, 0, 0, 0, 0]])
    np.testing.assert_array_equal(tree.total(), [12.0, 9.0])
    assert_tree_consistent(tree)


def random_tree(rng: np.random.Generator, n_seeds: int, capacity: int, zero_frac: float):
    tree = SumTree(n_seeds, capacity)
    leaves = rng.exponential(size=(n_seeds, capacity)) * (
        rng.random((n_seeds, capacity)) > zero_frac
    )
    leaves[:, 0] += (leaves.sum(axis=1) == 0) * 1.0  # at least one positive leaf per seed
    tree.update(np.tile(np.arange(capacity), (n_seeds, 1)), leaves)
    return tree, leaves


@settings(max_examples=80, deadline=None)
@given(
    leaves=st.lists(st.integers(0, 9), min_size=1, max_size=33).filter(lambda v: sum(v) > 0),
    fracs=st.lists(st.floats(0.0, 1.0, exclude_max=True), min_size=1, max_size=20),
)
def test_find_matches_searchsorted_exact(leaves: list[int], fracs: list[float]) -> None:
    """Integer-valued leaves make every partial sum exact, so agreement must be exact,
    including masses that sit exactly on a partial sum (side="right")."""
    cap = len(leaves)
    tree = SumTree(1, cap)
    lv = np.array(leaves, dtype=np.float64)
    tree.update(np.arange(cap)[None, :], lv[None, :])
    cum = np.cumsum(lv)
    total = cum[-1]
    mass = np.concatenate([np.array(fracs) * total, cum[:-1], [0.0, np.nextafter(total, 0.0)]])
    mass = mass[mass < total]
    got = tree.find(mass[None, :])[0]
    np.testing.assert_array_equal(got, np.searchsorted(cum, mass, side="right"))
    assert (lv[got] > 0).all()


def test_find_matches_searchsorted_float() -> None:
    """Real-valued leaves: agreement wherever the mass is not within round-off of a boundary."""
    rng = np.random.default_rng(7)
    for capacity in (1, 2, 5, 64, 100, 1000):
        tree, leaves = random_tree(rng, 3, capacity, zero_frac=0.3)
        total = tree.total()
        mass = rng.random((3, 500)) * total[:, None]
        got = tree.find(mass)
        for s in range(3):
            cum = np.cumsum(leaves[s])
            ref = np.searchsorted(cum, mass[s], side="right")
            near = np.abs(mass[s][:, None] - cum[None, :]).min(axis=1) < 1e-9 * total[s]
            np.testing.assert_array_equal(got[s][~near], ref[~near])
            assert (leaves[s][got[s]] > 0).all()


def test_find_never_returns_zero_leaf_near_total() -> None:
    rng = np.random.default_rng(11)
    for capacity in (3, 5, 17, 100, 513):
        for _ in range(20):
            tree, leaves = random_tree(rng, 2, capacity, zero_frac=0.6)
            leaves[:, -capacity // 3 :] = 0.0  # long run of trailing zeros
            leaves[:, 0] = 0.5
            tree.load_state_dict({"leaves": leaves})
            total = tree.total()[:, None]
            below = [np.nextafter(total, 0.0)]
            for _ in range(8):
                below.append(np.nextafter(below[-1], 0.0))
            mass = np.concatenate([*below, total, total * (1 - 1e-15)], axis=1)
            got = tree.find(mass)
            assert (got < capacity).all()
            assert (np.take_along_axis(leaves, got, axis=1) > 0).all()


def naive_descent(tree: SumTree, mass: np.ndarray) -> np.ndarray:
    """The tree descent without the round-off guard (row 0 only)."""
    node = np.ones(mass.shape, dtype=np.int64)
    m = mass.copy()
    for _ in range(tree.depth):
        left = tree.tree[0, 2 * node]
        right = m >= left
        m = np.where(right, m - left, m)
        node = 2 * node + right
    return node - tree.pow2


def test_find_round_off_at_partial_sums() -> None:
    """Masses one ulp around each partial sum: round-off in the descent sometimes lands on a zero
    leaf (checked with the unguarded descent, so the test exercises the guard); find() never
    returns one, and its leaf's interval [cum_i - leaf_i, cum_i) holds the mass up to round-off."""
    rng = np.random.default_rng(1)
    unguarded_misses = 0
    for _ in range(600):
        capacity = int(rng.integers(2, 64))
        tree, leaves = random_tree(rng, 1, capacity, zero_frac=0.5)
        lv, total = leaves[0], tree.total()[0]
        cum = np.cumsum(lv)
        mass = np.concatenate([np.nextafter(cum, 0.0), cum, np.nextafter(cum, np.inf), [0.0]])
        mass = mass[mass < total]
        got = tree.find(mass[None, :])[0]
        assert (got < capacity).all() and (lv[got] > 0).all()
        tol = 1e-12 * total
        assert (mass >= cum[got] - lv[got] - tol).all() and (mass < cum[got] + tol).all()
        naive = naive_descent(tree, mass)
        unguarded_misses += int(
            ((naive >= capacity) | (tree.tree[0, tree.pow2 + naive] <= 0)).sum()
        )
    assert unguarded_misses > 0


def test_find_guard_walks_back_to_last_positive_leaf() -> None:
    """mass == total descends to the right edge (a padding leaf: capacity 5 -> P = 8); the guard
    maps it to the last positive leaf."""
    tree = SumTree(2, 5)
    tree.update(np.array([[0, 1, 2, 3, 4]] * 2), np.array([[1.0, 0, 2, 0, 0], [0, 0, 0, 0, 3]]))
    got = tree.find(tree.total()[:, None].repeat(2, axis=1))
    np.testing.assert_array_equal(got, [[2, 2], [4, 4]])
    # Exactly on a partial sum followed by zero leaves: skip them to the next positive leaf.
    np.testing.assert_array_equal(tree.find(np.array([[1.0, 0.0], [0.0, 2.5]])), [[2, 0], [4, 4]])


# ---------------------------------------------------------------- weights and priorities


def test_importance_weights_by_hand() -> None:
    """alpha = 0.5, eps = 1, td = [0, 3, 8, 15] -> p = [1, 4, 9, 16], p^alpha = [1, 2, 3, 4],
    total 10, P = [0.1, 0.2, 0.3, 0.4]. batch 4 -> segments of width 2.5; uniforms
    [0.2, 0.5, 0.5, 0.9] -> masses [0.5, 3.75, 6.25, 9.75]; partial sums [1, 3, 6, 10] ->
    idx [0, 2, 3, 3]. N = 4: N P = [0.4, 0.8, 1.2, 1.6].
    beta = 0.5: w = (N P)^-0.5 = [1.5811388, 0.9128709, 0.7905694, 0.7905694] / 1.5811388
              = [1, 0.5773503, 0.5, 0.5].
    beta = 1:   w = [2.5, 0.8333333, 0.625, 0.625] / 2.5 = [1, 1/3, 1/4, 1/4].
    """
    smp = PrioritizedSampler(1, 4, alpha=0.5, eps=1.0)
    idx = np.array([[0, 1, 2, 3]])
    smp.add(idx)
    smp.update(idx, np.array([[0.0, 3.0, 8.0, 15.0]]))
    np.testing.assert_allclose(smp.tree.leaves(4), [[1.0, 2.0, 3.0, 4.0]], rtol=1e-15)
    assert smp.max_priority[0] == 16.0
    u = [0.2, 0.5, 0.5, 0.9]
    got_idx, w = smp.sample([FixedUniforms(u)], batch=4, size=4, beta=0.5)
    np.testing.assert_array_equal(got_idx, [[0, 2, 3, 3]])
    assert got_idx.dtype == np.int64 and w.dtype == np.float64
    np.testing.assert_allclose(w, [[1.0, 0.5773503, 0.5, 0.5]], rtol=1e-6)
    np.testing.assert_allclose(
        w * 1.5811388, [[1.5811388, 0.9128709, 0.7905694, 0.7905694]], rtol=1e-6
    )
    _, w1 = smp.sample([FixedUniforms(u)], batch=4, size=4, beta=1.0)
    np.testing.assert_allclose(w1, [[1.0, 1 / 3, 0.25, 0.25]], rtol=1e-12)
    _, w0 = smp.sample([FixedUniforms(u)], batch=4, size=4, beta=0.0)
    np.testing.assert_array_equal(w0, 1.0)


def test_new_transitions_get_running_max_priority() -> None:
    alpha, eps = 0.6, 1e-6
    smp = PrioritizedSampler(2, 6, alpha=alpha, eps=eps)
    np.testing.assert_array_equal(smp.max_priority, [1.0, 1.0])
    smp.add(np.array([0, 0]))  # [S] form
    np.testing.assert_array_equal(smp.tree.leaves(2), [[1.0, 0.0], [1.0, 0.0]])
    smp.update(np.array([[0], [0]]), np.array([[4.0], [0.5]]))
    np.testing.assert_array_equal(smp.max_priority, [4.0 + eps, 1.0])  # 0.5 + eps < 1
    smp.add(np.array([[1, 2], [1, 2]]))  # [S, B] form
    lv = smp.tree.leaves(3)
    np.testing.assert_allclose(lv[0], [(4 + eps) ** alpha] * 3, rtol=1e-15)
    np.testing.assert_allclose(lv[1], [(0.5 + eps) ** alpha, 1.0, 1.0], rtol=1e-15)
    smp.update(np.array([[1, 2], [1, 2]]), np.array([[0.0, 2.0], [7.0, 3.0]]))
    np.testing.assert_array_equal(smp.max_priority, [4.0 + eps, 7.0 + eps])  # never lowered
    smp.add(np.array([3, 3]))
    np.testing.assert_allclose(smp.tree.leaves(4)[:, 3], np.array([4.0, 7.0]) ** alpha, rtol=1e-6)
    assert_tree_consistent(smp.tree)


def test_beta_schedule() -> None:
    assert beta_schedule(0, 100) == pytest.approx(0.4)
    assert beta_schedule(50, 100) == pytest.approx(0.7)
    assert beta_schedule(100, 100) == 1.0
    assert beta_schedule(500, 100) == 1.0
    assert beta_schedule(-5, 100) == pytest.approx(0.4)
    assert beta_schedule(25, 100, beta0=0.0) == pytest.approx(0.25)


# ---------------------------------------------------------------- seeds, checkpoints


def fill(smp: PrioritizedSampler, td: np.ndarray) -> None:
    """Add ``td.shape[1]`` transitions one step at a time, then update them with ``td``."""
    n = td.shape[1]
    for i in range(n):
        smp.add(np.full(smp.n_seeds, i))
    smp.update(np.tile(np.arange(n), (smp.n_seeds, 1)), td)


def test_seeds_are_independent() -> None:
    td = np.random.default_rng(3).exponential(size=(3, 40))
    many = PrioritizedSampler(3, 50)
    fill(many, td)
    rngs = [np.random.default_rng(100 + s) for s in range(3)]
    one = PrioritizedSampler(1, 50)
    fill(one, td[1:2])
    rng1 = np.random.default_rng(101)
    for step in range(5):
        idx3, w3 = many.sample(rngs, batch=32, size=40, beta=0.5)
        idx1, w1 = one.sample([rng1], batch=32, size=40, beta=0.5)
        np.testing.assert_array_equal(idx3[1:2], idx1)
        np.testing.assert_array_equal(w3[1:2], w1)
        new = np.abs(np.sin(idx3 + step))  # the update of seed 1 depends on seed 1 only
        many.update(idx3, new)
        one.update(idx1, new[1:2])
    assert not np.array_equal(idx3[0], idx3[1])


def test_state_dict_round_trip() -> None:
    smp = PrioritizedSampler(2, 30, alpha=0.7, eps=1e-3)
    fill(smp, np.random.default_rng(5).exponential(size=(2, 25)))
    rngs = [np.random.default_rng(s) for s in range(2)]
    smp.sample(rngs, batch=8, size=25, beta=0.5)
    sd = smp.state_dict()
    assert set(sd) == {"leaves", "max_priority", "alpha", "eps"}
    assert sd["leaves"].shape == (2, 30) and sd["leaves"].dtype == np.float64
    rngs_copy = copy.deepcopy(rngs)
    other = PrioritizedSampler(2, 30)  # different alpha / eps: restored from the state
    other.load_state_dict(copy.deepcopy(sd))
    assert (other.alpha, other.eps) == (0.7, 1e-3)
    np.testing.assert_array_equal(other.tree.tree, smp.tree.tree)  # rebuilt nodes identical
    sd["leaves"][:] = 0.0  # the state is a copy
    assert smp.tree.total().min() > 0
    for step in range(4):
        a_idx, a_w = smp.sample(rngs, batch=8, size=25, beta=0.6)
        b_idx, b_w = other.sample(rngs_copy, batch=8, size=25, beta=0.6)
        np.testing.assert_array_equal(a_idx, b_idx)
        np.testing.assert_array_equal(a_w, b_w)
        td = np.cos(a_idx * (step + 1.0)) ** 2 * 5
        smp.update(a_idx, td)
        other.update(b_idx, td)
        smp.add(np.array([25 + step] * 2))
        other.add(np.array([25 + step] * 2))
    np.testing.assert_array_equal(other.max_priority, smp.max_priority)


# ---------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": 1.5}, r"^alpha: got 1.5, accepted: a float in \[0, 1\]"),
        ({"alpha": -0.1}, r"^alpha: got -0.1, accepted"),
        ({"alpha": float("nan")}, r"^alpha: got nan, accepted"),
        ({"alpha": "0.5"}, r"^alpha: got '0.5', accepted"),
        ({"eps": 0.0}, r"^eps: got 0.0, accepted: a float > 0"),
        ({"eps": -1e-6}, r"^eps: got -1e-06, accepted"),
        ({"eps": float("inf")}, r"^eps: got inf, accepted"),
        ({"n_seeds": 0}, r"^n_seeds: got 0, accepted: an int >= 1"),
        ({"capacity": 0}, r"^capacity: got 0, accepted: an int >= 1"),
        ({"capacity": 2.5}, r"^capacity: got 2.5, accepted: an int >= 1"),
        ({"capacity": True}, r"^capacity: got True, accepted"),
    ],
)
def test_bad_init_raises(kwargs: dict, match: str) -> None:
    args = {"n_seeds": 2, "capacity": 4, **kwargs}
    with pytest.raises(ValueError, match=match):
        PrioritizedSampler(**args)


def test_bad_calls_raise() -> None:
    tree = SumTree(2, 4)
    ok_idx = np.array([[0, 1], [2, 3]])
    with pytest.raises(ValueError, match=r"^priority: got -1.0, accepted: finite floats >= 0"):
        tree.update(ok_idx, np.array([[1.0, -1.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match=r"^priority: got nan, accepted"):
        tree.update(ok_idx, np.array([[1.0, np.nan], [1.0, 1.0]]))
    with pytest.raises(ValueError, match=r"^priority: got inf, accepted"):
        tree.update(ok_idx, np.array([[1.0, 1.0], [np.inf, 1.0]]))
    with pytest.raises(ValueError, match=r"^priority: got shape \(2, 3\), accepted: shape"):
        tree.update(ok_idx, np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"^idx: got 4, accepted: ints in \[0, 4\)"):
        tree.update(np.array([[0, 4], [0, 0]]), np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"^idx: got -1, accepted"):
        tree.update(np.array([[0, -1], [0, 0]]), np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"^idx: got dtype float64, accepted: integers"):
        tree.update(np.array([[0.0, 1.0], [0.0, 0.0]]), np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"^idx: got shape \(2,\), accepted: shape \[S=2, B\]"):
        tree.update(np.array([0, 1]), np.ones(2))
    assert_tree_consistent(tree)  # nothing was written by the failed calls
    assert tree.total().max() == 0.0
    with pytest.raises(ValueError, match=r"^mass: got a query on seeds \[0, 1\]"):
        tree.find(np.zeros((2, 1)))
    tree.update(ok_idx, np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"^mass: got -0.5, accepted"):
        tree.find(np.array([[0.5], [-0.5]]))
    with pytest.raises(ValueError, match=r"^mass: got nan, accepted"):
        tree.find(np.array([[np.nan], [0.5]]))
    with pytest.raises(ValueError, match=r"^leaves: got shape \(2, 3\), accepted"):
        tree.load_state_dict({"leaves": np.ones((2, 3))})

    smp = PrioritizedSampler(2, 4)
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    with pytest.raises(ValueError, match=r"^size: got 1 but seeds \[0, 1\] have no added"):
        smp.sample(rngs, batch=2, size=1, beta=0.5)
    smp.add(np.array([0, 0]))
    with pytest.raises(ValueError, match=r"^rngs: got 1 generators, accepted: S=2"):
        smp.sample(rngs[:1], batch=2, size=1, beta=0.5)
    with pytest.raises(ValueError, match=r"^batch: got 0, accepted: an int >= 1"):
        smp.sample(rngs, batch=0, size=1, beta=0.5)
    with pytest.raises(ValueError, match=r"^size: got 0, accepted: an int in \[1, 4\]"):
        smp.sample(rngs, batch=2, size=0, beta=0.5)
    with pytest.raises(ValueError, match=r"^size: got 5, accepted"):
        smp.sample(rngs, batch=2, size=5, beta=0.5)
    with pytest.raises(ValueError, match=r"^beta: got 1.5, accepted: a float in \[0, 1\]"):
        smp.sample(rngs, batch=2, size=1, beta=1.5)
    with pytest.raises(ValueError, match=r"^td_abs: got -0.1, accepted: finite floats >= 0"):
        smp.update(np.array([[0], [0]]), np.array([[-0.1], [0.0]]))
    with pytest.raises(ValueError, match=r"^td_abs: got nan, accepted"):
        smp.update(np.array([[0], [0]]), np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match=r"^idx: got 9, accepted: ints in \[0, 4\)"):
        smp.add(np.array([9, 0]))
    with pytest.raises(ValueError, match=r"^total_steps: got 0, accepted: an int >= 1"):
        beta_schedule(0, 0)
    with pytest.raises(ValueError, match=r"^beta0: got 1.2, accepted: a float in \[0, 1\]"):
        beta_schedule(0, 10, beta0=1.2)
    sd = smp.state_dict()
    with pytest.raises(ValueError, match=r"^alpha: got 2.0, accepted"):
        smp.load_state_dict({**sd, "alpha": 2.0})
    with pytest.raises(ValueError, match=r"^max_priority: got shape \(3,\), accepted"):
        smp.load_state_dict({**sd, "max_priority": np.ones(3)})
    np.testing.assert_array_equal(smp.state_dict()["leaves"], sd["leaves"])  # unchanged
