"""Labelling a run's seeds: the test episodes of a seed, a finished run's eval.json.

:func:`label_seed` records and classifies the test episodes of one seed's policy and takes
the majority; :func:`label_eval` does it for every seed of a finished run directory,
adding each seed's record to ``eval["seeds"][str(seed)]["gait"]`` of an evaluation in
memory, and :func:`label_run` does that to the run's eval.json; :func:`relabel_record`
recomputes a stored record's labels from its stored features by today's rules.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kspin.deep.checkpoint import EVAL, POLICY, atomic_write_json
from kspin.deep.envs import STREAM_EVAL, derive_seed
from kspin.deep.gaits.rules import GaitLabel, classify, label_features, majority, task_of
from kspin.deep.gaits.trace import FORMAT, record_trace
from kspin.deep.policy import load_policy
from kspin.deep.registry import read_config
from kspin.validation import invalid

__all__ = ["label_eval", "label_run", "label_seed", "relabel_record"]


def label_seed(
    env_id: str,
    act: Callable[[np.ndarray], np.ndarray],
    reset_seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Record and classify the test episodes ``reset_seeds`` of one seed's policy ``act``.

    Returns:
        ``{"label": majority label (:func:`majority`), "episodes": [label per episode],
        "margins": [...], "rules": [deciding condition per episode], "features": [dict per
        episode], "counts": {label: episodes}, "reset_seeds": [...], "returns": [...],
        "lengths": [...], "format": FORMAT}``: JSON-ready, the value of
        ``eval["seeds"][str(seed)]["gait"]``.
    """
    task_of(env_id)
    if len(reset_seeds) < 1:
        raise invalid("reset_seeds", list(reset_seeds), "at least one reset seed")
    labels, returns, lengths = [], [], []
    for s in reset_seeds:
        trace = record_trace(env_id, act, int(s), env_kwargs, max_steps)
        labels.append(classify(env_id, trace))
        returns.append(trace.episode_return)
        lengths.append(trace.steps)
    out = _label_fields(labels)
    out.update(features=[{k: float(v) for k, v in g.features.items()} for g in labels],
               reset_seeds=[int(s) for s in reset_seeds], returns=returns, lengths=lengths)
    return out


def _label_fields(labels: Sequence[GaitLabel]) -> dict[str, Any]:
    """The parts of a seed's gait record that its episodes' labels decide."""
    episodes = [g.label for g in labels]
    return {"episodes": episodes, "margins": [float(g.margin) for g in labels],
            "rules": [g.rule for g in labels], "label": majority(episodes),
            "counts": dict(Counter(episodes)), "format": FORMAT}


def relabel_record(env_id: str, record: dict[str, Any]) -> dict[str, Any]:
    """A seed's gait record (:func:`label_seed`'s result, as eval.json stores it) with its
    labels recomputed from its stored episode ``features`` by today's rules
    (:func:`label_features`): how a revised rule set relabels a finished run without its
    policy."""
    labels = [label_features(env_id, f) for f in record["features"]]
    return {**record, **_label_fields(labels)}



def _labelling(run_dir: Path, episodes: int, seeds: Sequence[int] | None
               ) -> tuple[Any, list[int]]:
    """The run's config and the seeds to label, once ``run_dir`` is a finished run of a task
    with gait rules and ``episodes`` and ``seeds`` fit it; else ``ValueError`` naming what."""
    if not run_dir.is_dir():
        raise invalid("run_dir", str(run_dir), "an existing kspin.deep run directory")
    cfg = read_config(run_dir)
    task_of(cfg.env_id)
    if not (run_dir / POLICY).exists():
        raise invalid("run_dir", str(run_dir), f"a finished run directory with {POLICY} "
                      "(this one has none: the run has not finished)")
    if int(episodes) < 1:
        raise invalid("episodes", episodes, "a positive int")
    chosen = list(cfg.seeds) if seeds is None else [int(s) for s in seeds]
    for s in chosen:
        if s not in cfg.seeds:
            raise invalid("seeds", s, f"seeds of the run {list(cfg.seeds)}")
    return cfg, chosen


def label_eval(run_dir: str | Path, ev: dict[str, Any], episodes: int = 10,
               seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """The gait labels of a finished run's seeds, added to its evaluation ``ev`` (the dict
    eval.json holds) in memory: each seed's :func:`label_seed` result goes to
    ``ev["seeds"][str(s)]["gait"]``, from the policy in ``run_dir``'s policy.pt.

    Episode ``j`` of seed ``s`` starts from ``derive_seed(s, 4, j)`` (the run's test
    episodes). A seed whose training diverged (``ev``'s ``diverged``) gets no label. The
    final evaluation writes eval.json once, labels included (a run stopped while labelling
    has no eval.json yet, so it labels again when it resumes).

    Returns:
        ``ev``, updated.
    """
    run_dir = Path(run_dir)
    return _add_labels(run_dir, ev, episodes, seeds, *_labelling(run_dir, episodes, seeds))


def _add_labels(run_dir: Path, ev: dict[str, Any], episodes: int,
                seeds: Sequence[int] | None, cfg: Any, chosen: list[int]) -> dict[str, Any]:
    """:func:`label_eval`'s work once :func:`_labelling` has checked its input."""
    torch.set_num_threads(1)
    max_steps = cfg.resolved_max_episode_steps()
    for s in chosen:
        if "diverged" in ev.get("seeds", {}).get(str(s), {}):
            if seeds is not None:  # asked for by name: say why there is no label
                raise invalid("seeds", s, "seeds that finished (this one diverged: "
                              "eval.json records it)")
            continue  # no gait for a seed whose training diverged
        policy = load_policy(run_dir, s)
        resets = [derive_seed(s, STREAM_EVAL, j) for j in range(int(episodes))]
        gait = label_seed(cfg.env_id, policy, resets, cfg.env_kwargs, max_steps)
        ev.setdefault("seeds", {}).setdefault(str(s), {})["gait"] = gait
    return ev


def label_run(run_dir: str | Path, episodes: int = 10,
              seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Label the seeds of a finished run and write them into its ``eval.json``
    (:func:`label_eval` on the file's contents; the file is replaced atomically).

    Returns:
        The updated eval dict.
    """
    run_dir = Path(run_dir)
    checked = _labelling(run_dir, episodes, seeds)  # a missing run, policy.pt or bad seed
    if not (run_dir / EVAL).is_file():               # named first
        raise invalid("run_dir", str(run_dir), f"a finished run directory with {EVAL}")
    ev = _add_labels(run_dir, json.loads((run_dir / EVAL).read_text()), episodes, seeds,
                     *checked)
    atomic_write_json(run_dir / EVAL, ev)
    return ev
