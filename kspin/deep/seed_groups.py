"""A run's seeds trained in groups, each group a process of its own (``seed_groups > 1``).

One process alternates a rollout, which steps the environments on one thread, with an
update, which is all the CPU has. With ``seed_groups = G`` the seeds are split into ``G``
contiguous groups of sizes differing by at most one (``numpy.array_split``), and each group
trains as an ordinary run of its own in ``RUN_DIR/groups/<g>/``, in a process of its own
with ``max(1, torch_threads // G)`` update threads. The groups are not synchronised, so
while one rolls out another updates, and on ``G`` cores every core is busy all the time.

The parent process (:func:`train_grouped`) starts the groups, shows their progress, and
writes the run's own files from theirs:

* ``metrics.csv``: rows merged as the groups finish iterations (a row appears once every
  group has reached it): the per-seed columns are the groups' own, each mean-over-seeds
  column is recomputed over all seeds (as one process computes it), ``env_steps_total``
  counts all seeds, ``time/elapsed_s`` is the slowest group's, ``charts/SPS`` the sum of
  the groups' (the aggregate rate) and any other scalar column the groups' common value
  (their seed-weighted mean where they differ);
* ``policy.pt``: ``{"config": ..., "groups": [policy state of group 0, ...]}``, tensors and
  plain containers only, read by :func:`kspin.deep.policy.load_policy` like any policy file;
* ``eval.json``: the final evaluation over all seeds once every group has trained (the
  groups themselves evaluate nothing), then the gait labels, written by the run driver.

Each group process is ``python -m kspin.deep.group_worker GROUP_DIR``.

Randomness and results: each seed keeps its own streams (``kspin/deep/run.py``), so seed
``s`` trains as it does in one process, up to float32 round-off of batched matmuls of
another batch size. Resume (``--resume RUN_DIR``) resumes every unfinished group from its
own checkpoint; a finished group is not started again. A group process is killed with its
parent (Linux ``PR_SET_PDEATHSIG``), so a killed run leaves no orphan to race a resumed one.
TensorBoard logs, when asked, are the groups' own (``RUN_DIR/groups/<g>/tb``;
``tensorboard --logdir RUN_DIR`` shows them side by side).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.algorithm import TIME_COLUMNS, metric_columns
from kspin.deep.checkpoint import (
    CONFIG,
    GROUPS_DIR,
    METRICS,
    POLICY,
    atomic_torch_save,
    atomic_write_json,
    load_policy_file,
)
from kspin.deep.config import RunConfig
from kspin.deep.metrics import format_value, nanmean, write_metrics
from kspin.deep.registry import algorithm_for, read_config

GROUP_CONFIG = "group_config.json"
"""The group's config, written by the parent before the group's first start."""
GROUP_LOG = "group.log"
"""The group process's stderr."""


def split_seeds(seeds: tuple[int, ...], n_groups: int) -> list[tuple[int, ...]]:
    """``seeds`` cut into ``n_groups`` contiguous groups whose sizes differ by at most one."""
    if not 1 <= n_groups <= len(seeds):
        raise ValueError(f"seed_groups: got {n_groups}, accepted: an int in [1, number of "
                         f"seeds = {len(seeds)}]")
    return [tuple(int(s) for s in g) for g in np.array_split(np.array(seeds), n_groups)]


def group_dir(run_dir: Path, g: int) -> Path:
    return Path(run_dir) / GROUPS_DIR / str(g)


def group_config(cfg: RunConfig, run_dir: Path, g: int) -> RunConfig:
    """Group ``g``'s config: the run's with the group's seeds, ``seed_groups = 1``, its share
    of the threads, its own directory, and no final evaluation (the parent runs it)."""
    seeds = split_seeds(cfg.seeds, cfg.seed_groups)[g]
    return dataclasses.replace(
        cfg, seeds=seeds, seed_groups=1,
        torch_threads=max(1, cfg.resolved_torch_threads // cfg.seed_groups),
        out=str(group_dir(run_dir, g)), eval_episodes=0, gait_episodes=0, quiet=True)


def locate(cfg: RunConfig, seed: int) -> tuple[int, int]:
    """``(group, index within the group)`` of run seed ``seed``."""
    for g, seeds in enumerate(split_seeds(cfg.seeds, cfg.seed_groups)):
        if seed in seeds:
            return g, seeds.index(seed)
    raise ValueError(f"seed: got {seed}, accepted: one of the run's seeds {list(cfg.seeds)}")


# ---------------------------------------------------------------------------------- metrics
def _read_rows(path: Path) -> list[dict[str, str]]:
    """The complete rows of a group's ``metrics.csv`` (which its process may be appending
    to: a last line without its newline is not read)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return []
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return [row for row in csv.DictReader(io.StringIO(text))
            if row.get("update") and None not in row.values()]


def merge_metrics(cfg: RunConfig, groups: list[list[dict[str, str]]],
                  start: int = 0) -> list[dict[str, str]]:
    """The run's metrics rows from its groups': rows ``start`` to ``min`` of the groups' row
    counts (a merged row depends only on the groups' rows of the same index)."""
    algo = algorithm_for(cfg.algo)
    cols = metric_columns(algo, cfg.seeds)
    splits = split_seeds(cfg.seeds, cfg.seed_groups)
    sizes = [len(split) for split in splits]
    n_rows = min(len(rows) for rows in groups)
    out = []
    for i in range(start, n_rows):
        rs = [rows[i] for rows in groups]
        row: dict[str, Any] = {
            "update": rs[0]["update"],
            "global_step": rs[0]["global_step"],
            "env_steps_total": int(rs[0]["global_step"]) * len(cfg.seeds),
            TIME_COLUMNS[0]: max(float(r[TIME_COLUMNS[0]]) for r in rs),
            TIME_COLUMNS[1]: sum(float(r[TIME_COLUMNS[1]]) for r in rs),
        }
        for name in algo.scalar_metrics:
            vals = [r[name] for r in rs]
            row[name] = vals[0] if len(set(vals)) == 1 else float(
                np.average([float(v) for v in vals], weights=sizes))
        for name in algo.per_seed_metrics:
            vals = []
            for r, split in zip(rs, splits, strict=True):  # each group holds its own seeds
                for seed in split:
                    key = f"{name}/seed_{seed}"
                    row[key] = r[key]
                    vals.append(float(r[key]))
            row[name] = nanmean(np.array(vals))
        out.append({c: row[c] if isinstance(row[c], str) else format_value(row[c])
                    for c in cols})
    return out


def _metrics_stamp(run_dir: Path, n_groups: int) -> tuple[tuple[int, int], ...]:
    """(mtime in ns, size) of each group's metrics.csv ((0, 0) while it has none)."""
    out = []
    for g in range(n_groups):
        try:
            st = (group_dir(run_dir, g) / METRICS).stat()
            out.append((st.st_mtime_ns, st.st_size))
        except OSError:
            out.append((0, 0))
    return tuple(out)


def _write_metrics(cfg: RunConfig, run_dir: Path, written: int = -1,
                   merged: list[dict[str, str]] | None = None) -> int:
    """Merge the groups' rows into the run's ``metrics.csv`` unless it holds ``written`` rows
    already; returns the number of merged rows. ``merged``, when given, holds the rows merged
    so far in this process (groups only append rows while it runs): only new rows are merged,
    and it is extended in place."""
    groups = [_read_rows(group_dir(run_dir, g) / METRICS) for g in range(cfg.seed_groups)]
    if merged is None:
        merged = []
    merged.extend(merge_metrics(cfg, groups, start=len(merged)))
    if len(merged) != written:
        write_metrics(run_dir / METRICS, merged,
                      metric_columns(algorithm_for(cfg.algo), cfg.seeds))
    return len(merged)


# ---------------------------------------------------------------------------------- processes
PARENT_ENV = "KSPIN_SEED_GROUPS_PARENT"
"""Environment variable holding the parent's pid, for the group to check it is alive."""


def _start(gdir: Path, threads: int) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), PARENT_ENV: str(os.getpid())}
    with open(gdir / GROUP_LOG, "ab") as log:
        return subprocess.Popen([sys.executable, "-m", "kspin.deep.group_worker", str(gdir)],
                                env=env, stdout=subprocess.DEVNULL, stderr=log)


def _tail(path: Path, n: int = 12) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def train_grouped(cfg: RunConfig, run_dir: Path, quiet: bool) -> Path:
    """Train (or resume) the groups of a validated, resolved config with ``seed_groups > 1``
    whose ``config.json`` is written; then merge their metrics and policies (module docstring;
the run driver evaluates and labels the merged policy, ``kspin/deep/run.py``)."""
    from tqdm import tqdm

    n_g = cfg.seed_groups
    gcfgs = [group_config(cfg, run_dir, g) for g in range(n_g)]
    for g, gc in enumerate(gcfgs):
        _check_group(gc, group_dir(run_dir, g))
    procs: dict[int, subprocess.Popen] = {}
    done = -1  # merged rows in the run's metrics.csv so far (-1: not written yet)
    seen: tuple[tuple[int, int], ...] | None = None  # the groups' metrics files at the last merge
    merged: list[dict[str, str]] = []  # the merged rows so far (the groups only append)
    bar = tqdm(total=cfg.run_steps, unit="step", disable=quiet, dynamic_ncols=True,
               desc=f"{cfg.env_id} {cfg.algo} x{len(cfg.seeds)} seeds in {n_g} groups")
    try:
        for g, gc in enumerate(gcfgs):
            gdir = group_dir(run_dir, g)
            gdir.mkdir(parents=True, exist_ok=True)
            if not (gdir / CONFIG).exists():
                atomic_write_json(gdir / GROUP_CONFIG, gc.to_dict())
            if not (gdir / POLICY).exists():
                procs[g] = _start(gdir, gc.torch_threads)
        while procs:
            time.sleep(0.5)
            for g, proc in list(procs.items()):
                rc = proc.poll()
                if rc is None:
                    continue
                del procs[g]
                if rc != 0:
                    gdir = group_dir(run_dir, g)
                    log = gdir / GROUP_LOG
                    how = f"was killed by signal {-rc}" if rc < 0 else f"exited with status {rc}"
                    if not (gdir / CONFIG).exists():  # it failed setting up: bad input
                        raise ValueError(f"seed_groups: group {g} (seeds "
                                         f"{list(gcfgs[g].seeds)}) {how} before training: "
                                         f"{_tail(log, 1)} (log: {log})")
                    raise RuntimeError(
                        f"seed group {g} (seeds {list(gcfgs[g].seeds)}) {how}; its log {log} "
                        f"ends:\n{_tail(log)}\nresume the run with --resume {run_dir}")
            seen_now = _metrics_stamp(run_dir, n_g)
            # merge only when a group has written a row: a merge reads every row of every
            # group, too much for twice a second
            if seen_now != seen:
                if seen is not None and any(
                        now[1] < then[1] for now, then in zip(seen_now, seen, strict=True)):
                    merged.clear()  # a resumed group cut its file back to its checkpoint
                seen = seen_now
                done = _write_metrics(cfg, run_dir, done, merged)
                bar.n = done * cfg.iteration_steps
                bar.refresh()
    finally:
        for proc in procs.values():  # an error or an interrupt: stop the other groups
            proc.send_signal(signal.SIGTERM)
        for proc in procs.values():
            proc.wait()
        bar.close()
    _write_metrics(cfg, run_dir, -1)  # every group's rows read again: the run's final file
    # is the groups' files merged, not rows read while a resumed group rewrote its own
    if not (run_dir / POLICY).exists():
        states = [load_policy_file(group_dir(run_dir, g) / POLICY) for g in range(n_g)]
        for st in states:
            st.pop("config", None)
        atomic_torch_save(run_dir / POLICY, {"config": cfg.to_dict(), "groups": states})
    return run_dir


def _check_group(gc: RunConfig, gdir: Path) -> None:
    """Refuse a group directory that holds another run than group config ``gc``'s."""
    for name, read in ((CONFIG, lambda: read_config(gdir, "resume").to_dict()),
                       (GROUP_CONFIG, lambda: json.loads((gdir / GROUP_CONFIG).read_text()))):
        if not (gdir / name).exists():
            continue
        held = read()
        want = gc.to_dict()
        if name == CONFIG:  # the group's resolved config.json
            want = dataclasses.replace(gc, **gc._resolved_fields()).to_dict()
        if {**held, "out": None} != {**want, "out": None}:
            raise ValueError(f"resume: {gdir / name} is not group {gdir.name} of this run's "
                             f"config.json; accepted: an unmodified run directory")
        return


def policy_act(cfg: RunConfig, state: dict[str, Any], seed: int, obs_dim: int,
               act_dim: int) -> Any:
    """The deterministic policy of run seed ``seed`` from a grouped run's ``policy.pt``."""
    g, i = locate(cfg, seed)
    groups = state.get("groups")
    if not isinstance(groups, list) or len(groups) != cfg.seed_groups:
        got = len(groups) if isinstance(groups, list) else "none"
        raise ValueError(f"policy: got {got} group states under 'groups', accepted: "
                         f"{cfg.seed_groups} (one per seed group: the policy.pt the run "
                         "wrote)")
    gcfg = dataclasses.replace(cfg, seeds=split_seeds(cfg.seeds, cfg.seed_groups)[g],
                               seed_groups=1)
    return algorithm_for(cfg.algo).policy_act(gcfg, groups[g], i, obs_dim, act_dim)
