"""Proportional prioritised experience replay (Schaul et al. 2016, Sec. 3.3 and Alg. 1).

For ``S`` independent seeds in stacked arrays (seed on axis 0), as used by a DDPG+PER critic.

Semantics:

- Priority of transition ``i``: ``p_i = |delta_i| + eps`` (``delta_i`` its last TD error).
  The sum tree stores ``p_i^alpha``; a transition is drawn with probability
  ``P(i) = p_i^alpha / sum_k p_k^alpha``.
- New transitions enter at the seed's running maximum priority ``max_priority`` (a value of
  ``p``, before the power ``alpha``; 1.0 at the start), so each is replayed at least once
  with high probability. ``max_priority`` only grows: every :meth:`PrioritizedSampler.update`
  raises it to the largest ``p`` of the batch.
- Sampling is stratified, as in the paper: ``[0, total)`` is split into ``batch`` equal
  segments and one uniform draw falls in each. Seed ``s`` uses ``rngs[s].random(batch)``
  (one call per seed per batch), so its draws do not depend on the other seeds.
- Importance-sampling weights: ``w_i = (N * P(i))^(-beta)`` with ``N`` the number of filled
  slots, divided by the largest ``w`` of the seed's sampled batch (so that weights only
  scale the update downwards; the paper normalises by ``max_i w_i`` for stability).
  ``beta`` is annealed linearly to 1 (:func:`beta_schedule`).

Slots ``>= size`` must keep priority 0 (only :meth:`PrioritizedSampler.add` slots that are
filled), so they are never drawn. Eviction is the caller's business: writing a new transition
over an old slot and calling :meth:`PrioritizedSampler.add` on that slot replaces its priority.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kspin.validation import invalid


def _check_int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise invalid(name, value, f"an int >= {lo}")
    return int(value)


def _check_float(name: str, value: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        left = "(" if lo_open else "["
        accepted = f"a float > {lo:g}" if hi == math.inf else f"a float in {left}{lo:g}, {hi:g}]"
        raise invalid(name, value, accepted)
    return float(value)


def _check_values(name: str, x: np.ndarray) -> None:
    """Raise unless every entry of ``x`` is finite and >= 0."""
    bad = ~np.isfinite(x) | (x < 0)
    if bad.any():
        raise ValueError(f"{name}: got {x[bad].flat[0].item()!r}, accepted: finite floats >= 0")


def _as_index(name: str, idx: Any, n_seeds: int, capacity: int) -> np.ndarray:
    """``idx`` as int64 ``[S, B]`` with entries in ``[0, capacity)``."""
    arr = np.asarray(idx)
    if arr.ndim != 2 or arr.shape[0] != n_seeds:
        raise invalid(name, got=f"shape {arr.shape}", accepted=f"shape [S={n_seeds}, B]")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise invalid(name, got=f"dtype {arr.dtype}", accepted="integers")
    arr = arr.astype(np.int64, copy=False)
    bad = (arr < 0) | (arr >= capacity)
    if bad.any():
        raise ValueError(
            f"{name}: got {arr[bad].flat[0].item()!r}, accepted: ints in [0, {capacity})"
        )
    return arr


def _as_values(name: str, x: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as float64 of ``shape``, finite and >= 0."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != shape:
        raise invalid(name, got=f"shape {arr.shape}", accepted=f"shape {list(shape)}")
    _check_values(name, arr)
    return arr


class SumTree:
    """``S`` independent sum trees over ``capacity`` leaves each.

    ``tree`` is float64 ``[S, 2P]`` with ``P`` (``pow2``) the smallest power of two
    ``>= capacity``: node 1 is the root, node ``k`` has children ``2k`` and ``2k + 1``, leaf
    ``i`` sits at node ``P + i`` (node 0 is unused). Leaves ``>= capacity`` stay 0. After
    every operation each internal node equals the float sum of its two children exactly.

    Args:
        n_seeds: ``S``.
        capacity: leaves per seed.
    """

    def __init__(self, n_seeds: int, capacity: int) -> None:
        self.n_seeds = _check_int("n_seeds", n_seeds, 1)
        self.capacity = _check_int("capacity", capacity, 1)
        self.pow2 = 1 << (self.capacity - 1).bit_length()
        self.depth = self.pow2.bit_length() - 1  # log2(P)
        self.tree = np.zeros((self.n_seeds, 2 * self.pow2), dtype=np.float64)

    def update(self, idx: np.ndarray, priority: np.ndarray) -> None:
        """Set leaves ``idx [S, B]`` of each seed to ``priority [S, B]`` (finite, >= 0).

        Where an index repeats within a row, the last one wins. Parents are recomputed level by
        level (a loop over the depth only).
        """
        idx = _as_index("idx", idx, self.n_seeds, self.capacity)
        priority = _as_values("priority", priority, idx.shape)
        width = 2 * self.pow2
        rows = np.broadcast_to(np.arange(self.n_seeds)[:, None], idx.shape)
        key = (rows * width + self.pow2 + idx).ravel()[::-1]  # flat node ids, reversed
        key, first = np.unique(key, return_index=True)  # first in reversed = last in row
        flat = self.tree.reshape(-1)  # a view: self.tree is C-contiguous
        flat[key] = priority.ravel()[::-1][first]
        row, node = np.divmod(key, width)
        for _ in range(self.depth):
            node = node // 2
            self.tree[row, node] = self.tree[row, 2 * node] + self.tree[row, 2 * node + 1]

    def total(self) -> np.ndarray:
        """``[S]`` sum of each seed's leaves (the root)."""
        return self.tree[:, 1].copy()

    def leaves(self, n: int) -> np.ndarray:
        """``[S, n]`` copy of the first ``n`` leaves (``0 <= n <= capacity``)."""
        if (
            isinstance(n, bool)
            or not isinstance(n, (int, np.integer))
            or not (0 <= n <= self.capacity)
        ):
            raise invalid("n", n, f"an int in [0, {self.capacity}]")
        return self.tree[:, self.pow2 : self.pow2 + n].copy()

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf indices ``[S, B]`` (int64) for prefix masses ``mass [S, B]`` in ``[0, total)``.

        Entry ``(s, b)`` is the smallest ``i`` with ``leaf_0 + ... + leaf_i > mass[s, b]``
        (``np.searchsorted(np.cumsum(leaves), mass, side="right")``), found by descending the
        tree. Round-off guard: a result that is a zero leaf or ``>= capacity`` (possible when
        ``mass`` is within round-off of, or at or above, the total) is replaced by the last
        positive leaf before it, so a zero-priority leaf is never returned.
        """
        mass = np.asarray(mass, dtype=np.float64)
        if mass.ndim != 2 or mass.shape[0] != self.n_seeds:
            raise ValueError(f"mass: got shape {mass.shape}, accepted: shape [S={self.n_seeds}, B]")
        _check_values("mass", mass)
        if mass.shape[1] and not (self.tree[:, 1] > 0).all():
            empty = np.flatnonzero(self.tree[:, 1] <= 0).tolist()
            raise ValueError(
                f"mass: got a query on seeds {empty} whose total priority is 0, accepted: "
                "queries on trees with a positive leaf"
            )
        rows = np.arange(self.n_seeds)[:, None]
        node = np.ones(mass.shape, dtype=np.int64)
        m = mass.copy()
        for _ in range(self.depth):
            left = self.tree[rows, 2 * node]
            go_right = m >= left
            m = np.where(go_right, m - left, m)
            node = 2 * node + go_right
        leaf = node - self.pow2
        bad = (leaf >= self.capacity) | (self.tree[rows, node] <= 0)
        if bad.any():
            b_row = np.broadcast_to(rows, mass.shape)[bad]
            b_leaf = np.minimum(leaf[bad], self.capacity - 1)
            vals = self.tree[b_row, self.pow2 : self.pow2 + self.capacity]  # [n_bad, capacity]
            positive = vals > 0
            cand = positive & (np.arange(self.capacity)[None, :] <= b_leaf[:, None])
            last = self.capacity - 1 - np.argmax(cand[:, ::-1], axis=1)
            # A walk back always finds one: the descent only overshoots after a right turn past
            # a positive left sibling. The first positive leaf is a fallback for safety.
            first = np.argmax(positive, axis=1)
            leaf[bad] = np.where(cand.any(axis=1), last, first)
        return leaf

    def _rebuild(self) -> None:
        """Recompute every internal node from the leaves, level by level."""
        lo = self.pow2
        while lo > 1:
            hi, lo = lo, lo // 2
            left = self.tree[:, 2 * lo : 2 * hi : 2]
            self.tree[:, lo:hi] = left + self.tree[:, 2 * lo + 1 : 2 * hi : 2]

    def state_dict(self) -> dict[str, Any]:
        return {"leaves": self.leaves(self.capacity)}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        leaves = _as_values("leaves", d["leaves"], (self.n_seeds, self.capacity))
        self.tree[...] = 0.0
        self.tree[:, self.pow2 : self.pow2 + self.capacity] = leaves
        self._rebuild()


def beta_schedule(step: int, total_steps: int, beta0: float = 0.4) -> float:
    """Importance-sampling exponent: linear from ``beta0`` at step 0 to 1 at ``total_steps``.

    Clamped to ``[beta0, 1]`` outside ``[0, total_steps]``.
    """
    total_steps = _check_int("total_steps", total_steps, 1)
    beta0 = _check_float("beta0", beta0, 0.0, 1.0)
    frac = min(max(step / total_steps, 0.0), 1.0)
    return beta0 + frac * (1.0 - beta0)


class PrioritizedSampler:
    """The proportional PER rules for ``S`` seeds on top of a :class:`SumTree`.

    Args:
        n_seeds: ``S``.
        capacity: replay slots per seed.
        alpha: priority exponent (0: uniform, 1: fully proportional; paper: 0.6).
        eps: added to ``|TD error|`` so that no transition has priority 0.
    """

    def __init__(self, n_seeds: int, capacity: int, alpha: float = 0.6, eps: float = 1e-6) -> None:
        self.alpha = _check_float("alpha", alpha, 0.0, 1.0)
        self.eps = _check_float("eps", eps, 0.0, math.inf, lo_open=True)
        self.tree = SumTree(n_seeds, capacity)
        self.n_seeds = self.tree.n_seeds
        self.capacity = self.tree.capacity
        self.max_priority = np.ones(self.n_seeds, dtype=np.float64)

    def add(self, idx: np.ndarray) -> None:
        """New transitions at slots ``idx [S]`` or ``[S, B]`` get the seed's ``max_priority``."""
        arr = np.asarray(idx)
        if arr.ndim == 1:
            arr = arr[:, None]
        arr = _as_index("idx", arr, self.n_seeds, self.capacity)
        pri = np.broadcast_to((self.max_priority**self.alpha)[:, None], arr.shape)
        self.tree.update(arr, pri)

    def sample(
        self, rngs: list[np.random.Generator], batch: int, size: int, beta: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Stratified proportional draw of ``batch`` slots per seed.

        Args:
            rngs: ``S`` generators; seed ``s`` calls ``rngs[s].random(batch)`` once.
            batch: draws per seed ``B``.
            size: filled slots ``N`` (the same for all seeds), ``1 <= N <= capacity``.
            beta: importance-sampling exponent in ``[0, 1]``.

        Returns:
            ``idx`` int64 ``[S, B]`` and importance weights float64 ``[S, B]``,
            ``(N P(i))^(-beta)`` divided by each seed's largest weight in the batch.
        """
        if len(rngs) != self.n_seeds:
            raise ValueError(f"rngs: got {len(rngs)} generators, accepted: S={self.n_seeds}")
        batch = _check_int("batch", batch, 1)
        if (
            isinstance(size, bool)
            or not isinstance(size, (int, np.integer))
            or not (1 <= size <= self.capacity)
        ):
            raise invalid("size", size, f"an int in [1, {self.capacity}]")
        beta = _check_float("beta", beta, 0.0, 1.0)
        total = self.tree.total()
        if not (total > 0).all():
            empty = np.flatnonzero(total <= 0).tolist()
            raise ValueError(
                f"size: got {size} but seeds {empty} have no added transition, accepted: "
                "sampling after add()"
            )
        u = np.stack([rng.random(batch) for rng in rngs])  # [S, B]
        seg = total / batch
        mass = (np.arange(batch)[None, :] + u) * seg[:, None]
        mass = np.minimum(mass, np.nextafter(total, 0.0)[:, None])  # stay below the total
        idx = self.tree.find(mass)
        prob = self.tree.tree[np.arange(self.n_seeds)[:, None], self.tree.pow2 + idx]
        prob = prob / total[:, None]
        w = (size * prob) ** (-beta)
        w = w / w.max(axis=1, keepdims=True)
        return idx, w

    def update(self, idx: np.ndarray, td_abs: np.ndarray) -> None:
        """Set slots ``idx [S, B]`` to ``p = td_abs + eps`` (``td_abs [S, B]``, finite, >= 0).

        The tree stores ``p^alpha``; ``max_priority`` rises to the largest ``p`` of each row.
        """
        idx = _as_index("idx", idx, self.n_seeds, self.capacity)
        td_abs = _as_values("td_abs", td_abs, idx.shape)
        p = td_abs + self.eps
        self.tree.update(idx, p**self.alpha)
        if p.shape[1]:
            self.max_priority = np.maximum(self.max_priority, p.max(axis=1))

    def state_dict(self) -> dict[str, Any]:
        return {
            "leaves": self.tree.leaves(self.capacity),
            "max_priority": self.max_priority.copy(),
            "alpha": self.alpha,
            "eps": self.eps,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        alpha = _check_float("alpha", d["alpha"], 0.0, 1.0)
        eps = _check_float("eps", d["eps"], 0.0, math.inf, lo_open=True)
        max_priority = _as_values("max_priority", d["max_priority"], (self.n_seeds,))
        self.tree.load_state_dict({"leaves": d["leaves"]})
        self.alpha, self.eps = alpha, eps
        self.max_priority = max_priority.copy()
