"""Divergence of one seed: a non-finite loss, gradient or parameter, found per seed.

All seeds of a run train as one batched computation whose seeds never mix (every network is
stacked on axis 0, each seed has its own optimiser statistics, gradient clipping and data).
A seed whose loss, gradient or parameters stop being finite is therefore a dead slot that
cannot harm the others; what it must not do is pass silently. After each iteration the run
machinery (``kspin/deep/run.py``) asks, per seed, in this order:

1. ``loss``: is every loss the algorithm reports for the iteration finite
   (:attr:`kspin.deep.algorithm.Algorithm.loss_metrics`)?
2. ``gradient``: is every gradient statistic finite (``gradient_metrics``: PPO's
   pre-clipping gradient norm; algorithms that do not compute one have none)?
3. ``parameter``: is every parameter of the seed's networks finite (:func:`finite_per_seed`)?

The first quantity found non-finite names the cause. The seed then stops: its environments
are no longer stepped, its later metrics are NaN, its policy file keeps the parameters of the
last iteration that ended finite, and eval.json records the divergence instead of a return
(:func:`diverged_record`). The other seeds go on bit for bit as they would have without it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

QUANTITIES = ("loss", "gradient", "parameter")
"""What is checked for each seed after each iteration, in the order a cause is named."""


class DivergedWarning(RuntimeWarning):
    """A seed of a run diverged (its training stopped; the others go on)."""


@torch.no_grad()
def finite_per_seed(tensors: Iterable[torch.Tensor], n_seeds: int) -> np.ndarray:
    """Whether each seed's slice of every tensor is finite.

    Args:
        tensors: tensors with the seed on axis 0 (``[S, ...]``), e.g. a stacked network's
            parameters.
        n_seeds: ``S``.

    Returns:
        bool ``[S]``: ``True`` where every element of the seed's slices is finite.
    """
    ok = torch.ones(n_seeds, dtype=torch.bool)
    for t in tensors:
        if t.shape[0] != n_seeds:
            raise ValueError(f"tensors: got a tensor of shape {tuple(t.shape)}, accepted: the "
                             f"seed on axis 0 (size {n_seeds})")
        ok &= torch.isfinite(t.reshape(n_seeds, -1)).all(dim=1).cpu()
    return ok.numpy()


def metric_finite(values: np.ndarray, counts: np.ndarray | None) -> np.ndarray:
    """bool ``[S]``: where an iteration's per-seed metric is finite. ``counts``: how many
    updates each seed's value averages (``None``: at least one for every seed); a seed with
    none has NaN for "no value", which is not a divergence."""
    ok = np.isfinite(np.asarray(values, dtype=np.float64))
    if counts is not None:
        ok |= np.asarray(counts) == 0
    return ok


def first_nonfinite(checks: Mapping[str, Sequence[tuple[str, np.ndarray, np.ndarray]]],
                    seed_index: int) -> tuple[str, str, float] | None:
    """The first of :data:`QUANTITIES` non-finite for one seed, as ``(quantity, what,
    value)``, or ``None``.

    Args:
        checks: quantity -> ``(what, ok [S], values [S])`` entries: ``what``
            names the metric (or ``"parameters"``), ``ok`` says where it is finite.
        seed_index: the seed's index in the run.
    """
    for q in QUANTITIES:
        for what, ok, values in checks.get(q, ()):
            if not ok[seed_index]:
                return q, what, float(values[seed_index])
    return None


def diverged_record(seed: int, iteration: int, global_step: int, quantity: str, what: str,
                    value: float | None) -> dict[str, Any]:
    """The JSON record of a divergence (eval.json's ``seeds[<seed>]["diverged"]``): the
    iteration whose end found it, the env steps per seed by then, the quantity and what
    was non-finite (a metric's name and value, ``"nan"``/``"inf"`` as strings; ``None`` for
    parameters)."""
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity: got {quantity!r}, accepted: one of {QUANTITIES}")
    if value is not None and not math.isfinite(value):
        value = repr(float(value))  # JSON has no NaN or infinity
    return {"seed": int(seed), "iteration": int(iteration), "global_step": int(global_step),
            "quantity": quantity, "what": what, "value": value}


def describe(record: Mapping[str, Any]) -> str:
    """One line for a divergence record: seed, iteration, quantity."""
    value = record.get("value")
    return (f"seed {record['seed']} diverged at iteration {record['iteration']} (global step "
            f"{record['global_step']}): non-finite {record['quantity']} ({record['what']}"
            f"{'' if value is None else f' = {value}'})")


def seed_slice(state: Any, seed_index: int) -> Any:
    """A policy state's slice for one seed: every tensor or array ``[S, ...]`` of the nested
    dict becomes ``[1, ...]`` (a copy)."""
    if isinstance(state, Mapping):
        return {k: seed_slice(v, seed_index) for k, v in state.items()}
    if isinstance(state, torch.Tensor):
        return state[seed_index : seed_index + 1].clone()
    if isinstance(state, np.ndarray):
        return state[seed_index : seed_index + 1].copy()
    raise ValueError(f"policy state: got a {type(state).__name__} leaf, accepted: tensors or "
                     "arrays with the seed on axis 0")


def put_seed_slice(state: Any, part: Any, seed_index: int) -> None:
    """Write :func:`seed_slice`'s ``part`` back into ``state`` at ``seed_index`` (in place)."""
    if isinstance(state, Mapping):
        if not isinstance(part, Mapping) or set(part) != set(state):
            raise ValueError(f"policy state: keys {sorted(state)} and a seed slice with keys "
                             f"{sorted(part) if isinstance(part, Mapping) else part!r}")
        for k in state:
            put_seed_slice(state[k], part[k], seed_index)
        return
    if isinstance(state, torch.Tensor):
        state[seed_index : seed_index + 1] = torch.as_tensor(part, dtype=state.dtype)
    elif isinstance(state, np.ndarray):
        state[seed_index : seed_index + 1] = np.asarray(part, dtype=state.dtype)
    else:
        raise ValueError(f"policy state: got a {type(state).__name__} leaf, accepted: tensors "
                         "or arrays with the seed on axis 0")
