"""Readers of kspin.deep run directories: runs, their configs' keys, curves over seeds.

Pure readers (no plotting; nothing written but :func:`archive_run`'s copy): the scripts of
``paper_figs/`` (Table 2 / Table 8, Figs. 4, 6, 7; the paper's names of the arms are
``paper_figs/arms.py``'s) and ``kspin/deep/sweep.py`` are built on them. A *run directory*
is what ``python -m kspin.deep.train`` writes (``docs/deep.md``, "Run directory"):
``config.json`` (the resolved config), ``metrics.csv`` (one row per iteration) and, once the
run has finished, ``eval.json``. Typical use::

    from kspin.deep.results import algo_of, curves, find_runs, lam_of
    for rec in find_runs(["runs/quality_ddpg"]):          # runs, sweeps, folders of runs
        steps, values = curves(rec, "charts/episodic_return")  # [T], [S, T]
        print(rec.env_id, algo_of(rec.config), lam_of(rec.config), values.shape,
              rec.finished)

* :func:`load_run` reads one run directory into a :class:`RunRecord`.
* :func:`find_runs` accepts run directories, sweep directories (``index.json`` written by
  ``kspin/deep/sweep.py``) and folders holding run directories one level down.
* :func:`algo_of` and :func:`lam_of` read a config's algorithm and H-term weight;
  :func:`comparison_key` is the part of a config that two runs must share to be pooled as
  one arm; :func:`group_arms` pools runs into arms per task, named by a given function.
* :func:`curves` gives a per-seed metrics.csv column family against ``global_step``;
  :func:`curve_band` its mean and std (ddof = 1, :data:`kspin.deep.stats.STD_DDOF`) over
  seeds at each step; :func:`pooled_curves` stacks the seeds of several runs of one arm.

Bad input raises ``ValueError("<param>: got <value>, accepted: <range>")``
(:func:`kspin.validation.invalid`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.checkpoint import POLICY, atomic_write_bytes, atomic_write_text, load_policy_file
from kspin.deep.config import ADDED_FIELDS
from kspin.deep.stats import STD_DDOF
from kspin.validation import invalid

__all__ = [
    "BOOKKEEPING_KEYS",
    "HTERM_KEYS",
    "RunRecord",
    "comparison_key",
    "differing_keys",
    "curve_band",
    "curves",
    "find_runs",
    "group_arms",
    "lam_of",
    "load_run",
    "pooled_curves",
    "algo_of",
]

_RUN_ACCEPTED = "a kspin.deep run directory (config.json)"
_PATHS_ACCEPTED = ("run directories (config.json), sweep directories (index.json) or "
                   "directories holding run directories one level down")

#: Config keys that do not change what a run computes (where it writes, how it reports, which
#: seeds it ran): ignored when runs are pooled into one arm.
BOOKKEEPING_KEYS: frozenset[str] = frozenset(
    {"out", "quiet", "seeds", "device", "torch_threads", "seed_groups", "tensorboard",
     "checkpoint_every"})

#: Config keys of the H-term and D2 (``HTermConfig``): irrelevant when ``lam == 0``.
HTERM_KEYS: frozenset[str] = frozenset(
    {"lam", "k", "d2_capacity", "keep_fraction", "windows_per_minibatch", "h_gamma",
     "h_reward_norm"})


# ---------------------------------------------------------------------------------------
# one run


@dataclass(frozen=True)
class RunRecord:
    """One run directory, read.

    Attributes:
        path: the run directory (as given, resolved to an absolute path).
        config: ``config.json`` as a dict (the resolved config of the run).
        metrics: ``metrics.csv`` column-wise: column name -> float64 array of shape
            ``[n_rows]`` (one entry per iteration, in file order; empty cells and ``nan`` are
            NaN). Arrays are read-only. Empty (``{}``) when the run has no metrics.csv yet.
        eval: ``eval.json`` as a dict, or ``None`` while the run is unfinished.
    """

    path: Path
    config: dict[str, Any]
    metrics: dict[str, np.ndarray]
    eval: dict[str, Any] | None

    @property
    def finished(self) -> bool:
        """Whether the run has its ``eval.json`` (the final evaluation is written last)."""
        return self.eval is not None

    @property
    def seeds(self) -> list[int]:
        """``config["seeds"]`` as ints, in the config's order."""
        return [int(s) for s in self.config.get("seeds", [])]

    @property
    def env_id(self) -> str:
        """``config["env_id"]``."""
        return str(self.config.get("env_id"))

    @property
    def last_step(self) -> int:
        """``global_step`` of the last metrics row (env steps per seed done; 0 if none)."""
        gs = self.metrics.get("global_step")
        return int(gs[-1]) if gs is not None and gs.size else 0


def _read_json(path: Path, name: str, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise invalid(name, str(path), what, got=f"{str(path)!r} ({type(e).__name__}: {e})") \
            from None


def _read_metrics(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        return {}
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    # a run appends one row per iteration; a row being written may be cut short: drop it
    if body and len(body[-1]) != len(header):
        body = body[:-1]
    values = np.full((len(body), len(header)), np.nan)
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise invalid("metrics", str(path), "a metrics.csv whose rows have the header's "
                          f"{len(header)} fields", got=f"{str(path)!r} row {i + 2} with "
                          f"{len(row)} fields")
        for j, cell in enumerate(row):
            if cell.strip():
                try:
                    values[i, j] = float(cell)
                except ValueError:
                    raise invalid("metrics", str(path), "numbers (or empty cells)",
                                  got=f"{str(path)!r} row {i + 2}, {header[j]}={cell!r}") \
                        from None
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        col = values[:, j].copy()
        col.setflags(write=False)
        out[name] = col
    return out


def load_run(run_dir: str | os.PathLike[str]) -> RunRecord:
    """Read a run directory: ``config.json``, ``metrics.csv`` (if any), ``eval.json`` (if any).

    Args:
        run_dir: a directory written by ``python -m kspin.deep.train`` / ``kspin.deep.train``.

    Returns:
        :class:`RunRecord` (``eval`` is ``None`` for an unfinished run).

    Raises:
        ValueError: ``"run_dir: got ..., accepted: a kspin.deep run directory (config.json)"``
            when it is not a directory with a ``config.json`` holding a JSON object with
            ``env_id`` and a list of ``seeds``; ``"metrics: ..."`` / ``"eval: ..."`` for a
            damaged ``metrics.csv`` / ``eval.json``.
    """
    if not isinstance(run_dir, str | os.PathLike):
        raise invalid("run_dir", run_dir, _RUN_ACCEPTED)
    path = Path(run_dir)
    if not path.is_dir() or not (path / "config.json").is_file():
        raise invalid("run_dir", str(path), _RUN_ACCEPTED)
    path = path.resolve()
    config = _read_json(path / "config.json", "run_dir", _RUN_ACCEPTED)
    if not isinstance(config, dict) or "env_id" not in config \
            or not isinstance(config.get("seeds"), list) or not config["seeds"]:
        raise invalid("run_dir", str(path), _RUN_ACCEPTED + " holding an object with "
                      "'env_id' and a non-empty list 'seeds'",
                      got=f"{str(path)!r} (config.json: {type(config).__name__} without "
                          "env_id/seeds)")
    ev = None
    if (path / "eval.json").is_file():
        ev = _read_json(path / "eval.json", "eval", "an eval.json holding a JSON object")
        if not isinstance(ev, dict):
            raise invalid("eval", str(path / "eval.json"), "an eval.json holding a JSON object")
    return RunRecord(path=path, config=config, metrics=_read_metrics(path / "metrics.csv"),
                     eval=ev)


ARCHIVE_COLUMNS = ("update", "global_step", "time/elapsed_s", "charts/episodic_return",
                   "charts/hvalue", "charts/transitions_learned", "eval/exact", "eval/mc",
                   "losses/hterm")


def archive_run(run_dir: str | os.PathLike[str], dest: str | os.PathLike[str],
                columns: Iterable[str] = ARCHIVE_COLUMNS, digits: int = 6,
                policies: bool = False) -> Path:
    """Copy a run's summary to ``dest``: ``config.json``, ``eval.json``, ``system.json``
    (where the run computed, :mod:`kspin.deep.system`) and ``provenance.json`` (where a
    tool that moved the run says so, if it did) as they are, and
    a compact ``metrics.csv`` with every row but only ``columns`` (each with its per-seed
    columns ``<name>/seed_<s>``), whole numbers (steps, updates) exactly, other numbers to
    ``digits`` significant digits, missing values as ``nan`` (as a run writes them). The copy is a
    run directory that :func:`load_run` / :func:`find_runs` (and ``paper_figs/``) read
    like the original: how finished results are kept in the repository without policies,
    checkpoints or replay buffers. With ``policies`` the final policies (``policy.pt``) are
    copied too, so that :func:`kspin.deep.load_policy` works on the copy. Files are written
    atomically, ``eval.json`` last (an earlier copy's removed first): a copy cut off mid-way
    is not taken for a finished run.

    Returns:
        ``dest`` as a ``Path``.
    """
    src = Path(run_dir)
    if not (src / "config.json").is_file():
        raise invalid("run_dir", str(src), _RUN_ACCEPTED)
    if not isinstance(digits, int) or not 1 <= digits <= 17:
        raise invalid("digits", digits, "an int in [1, 17]")
    if isinstance(columns, str):
        raise invalid("columns", columns, "an iterable of column names (strings)")
    columns = list(columns)  # a generator is read once
    if not all(isinstance(c, str) for c in columns):
        raise invalid("columns", columns, "an iterable of column names (strings)")
    keep = set(columns)
    out = Path(dest)
    if out.resolve() == src.resolve():
        raise invalid("dest", str(out), "a directory other than the run directory itself")
    out.mkdir(parents=True, exist_ok=True)
    if (out / "eval.json").is_file():  # an earlier archive's: it marks a complete copy, so
        (out / "eval.json").unlink()  # it goes first and comes back last
    for name in ("config.json", "system.json", "provenance.json"):
        if (src / name).is_file():
            atomic_write_text(out / name, (src / name).read_text())
        elif (out / name).is_file():  # a stale copy from an earlier archive
            (out / name).unlink()
    if policies:
        if not (src / POLICY).is_file():
            raise invalid("run_dir", str(src), f"a finished run with its {POLICY} (policies=True)")
        load_policy_file(src / POLICY)  # tensors only, or refused naming the file
        atomic_write_bytes(out / POLICY, (src / POLICY).read_bytes())
    elif (out / POLICY).is_file():  # an earlier archive's: another run's policy
        (out / POLICY).unlink()
    metrics = _read_metrics(src / "metrics.csv")
    cols = [c for c in metrics if c in keep or c.rsplit("/seed_", 1)[0] in keep]
    if cols:
        n = len(metrics[cols[0]])
        lines = [",".join(cols)]
        for i in range(n):
            cells = []
            for c in cols:
                v = float(metrics[c][i])
                if v == v and v.is_integer() and abs(v) < 2.0**53:
                    cells.append(str(int(v)))  # counters (steps, updates) exactly
                else:
                    cells.append(f"{v:.{digits}g}")  # NaN -> "nan", as the runs write it
            lines.append(",".join(cells))
        atomic_write_text(out / "metrics.csv", "\n".join(lines) + "\n")
    elif (out / "metrics.csv").is_file():  # nothing to keep: not an earlier archive's rows
        (out / "metrics.csv").unlink()
    if (src / "eval.json").is_file():  # last: a copy cut off before it is not a finished run
        atomic_write_text(out / "eval.json", (src / "eval.json").read_text())
    return out


# ---------------------------------------------------------------------------------------
# many runs


def _sweep_runs(sweep_dir: Path) -> list[Path]:
    index = _read_json(sweep_dir / "index.json", "paths",
                       'a sweep directory whose index.json is {"points": [...]}')
    points = index.get("points") if isinstance(index, dict) else None
    if not isinstance(points, list):
        raise invalid("paths", str(sweep_dir), 'a sweep directory whose index.json is '
                      '{"spec": ..., "points": [{"dir": ...}, ...]}',
                      got=f"{str(sweep_dir)!r} (index.json without a 'points' list)")
    dirs = []
    for p in points:
        d = p.get("dir") if isinstance(p, dict) else None
        if not isinstance(d, str) or not d:
            raise invalid("paths", str(sweep_dir), "index.json points each with a 'dir' string",
                          got=f"{str(sweep_dir)!r} (point {p!r})")
        found = _point_dir(sweep_dir, Path(d))[:1]
        kept = p.get("archived_dir")
        if isinstance(kept, str) and kept and not (found and (found[0] / "eval.json").is_file()):
            # finished and kept in the spec's archive: that copy, not a directory here that
            # is missing or did not finish (a leftover of an interrupted or failed attempt)
            found = _point_dir(sweep_dir, Path(kept))[:1] or found
        dirs.extend(found)
    return dirs


def _point_dir(sweep_dir: Path, d: Path) -> list[Path]:
    """A sweep point's run directory, ``[]`` while it has none (a pending point).

    ``d`` is absolute, or relative to the sweep directory (what ``kspin/deep/sweep.py``
    writes: the point's name).
    """
    t = d if d.is_absolute() else sweep_dir / d
    return [t] if (t / "config.json").is_file() else []


def find_runs(paths: Iterable[str | os.PathLike[str]]) -> list[RunRecord]:
    """Every run under ``paths``, read, sorted by path (duplicates read once).

    Each path is a run directory (has ``config.json``), a sweep directory (has
    ``index.json``: every point whose directory has a ``config.json`` is taken, whatever its
    status; a point's ``dir`` is absolute or relative to the sweep directory), or a directory whose subdirectories (one level down) include run or sweep
    directories.

    Raises:
        ValueError: ``"paths: got ..., accepted: ..."`` for a path that is none of these (or
            a plain string instead of a list of paths), or a directory without any run.
    """
    if isinstance(paths, str | os.PathLike) or not isinstance(paths, Iterable):
        raise invalid("paths", paths, "a list of " + _PATHS_ACCEPTED)
    found: set[Path] = set()
    for p in paths:
        if not isinstance(p, str | os.PathLike):
            raise invalid("paths", p, "a list of " + _PATHS_ACCEPTED)
        path = Path(p)
        if (path / "config.json").is_file():
            found.add(path.resolve())
        elif (path / "index.json").is_file():
            found.update(d.resolve() for d in _sweep_runs(path))
        elif path.is_dir():
            below: list[Path] = []
            for sub in sorted(path.iterdir()):
                if (sub / "config.json").is_file():
                    below.append(sub)
                elif (sub / "index.json").is_file():
                    below.extend(_sweep_runs(sub))
            if not below:
                raise invalid("paths", str(path), _PATHS_ACCEPTED,
                              got=f"{str(path)!r} (a directory with no run directory in it "
                                  "or one level down)")
            found.update(d.resolve() for d in below)
        else:
            raise invalid("paths", str(path), _PATHS_ACCEPTED,
                          got=f"{str(path)!r} (not a directory)")
    return [load_run(d) for d in sorted(found)]


# ---------------------------------------------------------------------------------------
# a config: its algorithm, its H-term weight, the setup runs share to be pooled


def algo_of(config: Mapping[str, Any]) -> str:
    """``config["algo"]`` (``ppo``, ``ddpg``, ...), lower case.

    Run directories written before ``algo`` was recorded (e.g. ``tests/deep/data/golden_*``)
    are recognised by their fields: ``gae_lambda`` -> ``ppo``, ``tau`` -> ``ddpg``.
    """
    if not isinstance(config, Mapping):
        raise invalid("config", config, "a kspin.deep config dict (config.json)")
    algo = config.get("algo")
    if algo is None:
        if "gae_lambda" in config:
            return "ppo"
        if "tau" in config:
            return "ddpg"
        raise invalid("config", sorted(config)[:8], "a kspin.deep config with 'algo'",
                      got="a config without 'algo' (keys " + repr(sorted(config)[:8]) + "...)")
    if not isinstance(algo, str) or not algo:
        raise invalid("config['algo']", algo, "an algorithm name such as 'ppo' or 'ddpg'")
    return algo.lower()


def lam_of(config: Mapping[str, Any]) -> float:
    """``config["lam"]``, the H-term weight (0 when absent: no H-term), as a float.

    Raises:
        ValueError: ``"config['lam']: got ..."`` for a bool, a non-number or a non-finite
            number.
    """
    lam = config.get("lam", 0.0)
    if isinstance(lam, bool) or not isinstance(lam, int | float) or not math.isfinite(lam):
        raise invalid("config['lam']", lam, "a finite number >= 0")
    return float(lam)


def comparison_key(config: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """The part of a config that runs pooled into one arm must share.

    Every key except :data:`BOOKKEEPING_KEYS` (and, for a config with an H-term at
    ``lam == 0``, the H-term's :data:`HTERM_KEYS`; DHN has no ``lam``: its window keys are
    its loss and stay), with values as JSON text, whole floats and ints written alike
    (``0`` and ``0.0``), sorted by key: two runs with equal keys are the same training setup
    on different seeds.
    """
    no_h = "lam" in config and lam_of(config) == 0.0
    skip = BOOKKEEPING_KEYS | (HTERM_KEYS if no_h else frozenset())
    config = {**ADDED_FIELDS, **config}  # an archived run without a later key has its default
    return tuple((k, json.dumps(_as_floats(v), sort_keys=True))
                 for k, v in sorted(config.items()) if k not in skip)


def differing_keys(a: Mapping[str, Any], b: Mapping[str, Any],
                   ignore: Iterable[str] = ()) -> list[str]:
    """The keys of :func:`comparison_key` (less ``ignore``) in which configs ``a`` and ``b``
    differ, sorted: empty where they are one training setup."""
    skip = set(ignore)
    mine = {k: v for k, v in comparison_key(a) if k not in skip}
    theirs = {k: v for k, v in comparison_key(b) if k not in skip}
    return sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))


def _as_floats(v: Any) -> Any:
    """``v`` with every int (not bool) as a float, in lists and dicts too: a setting written
    ``0`` in one file and ``0.0`` in another is one setting."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int):
        return float(v)
    if isinstance(v, list | tuple):
        return [_as_floats(x) for x in v]
    if isinstance(v, dict):
        return {k: _as_floats(x) for k, x in v.items()}
    return v


# ---------------------------------------------------------------------------------------
# curves


def curves(record: RunRecord, column: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-seed values of a metrics.csv column family against ``global_step``.

    Args:
        record: a :class:`RunRecord`.
        column: a per-seed metric name (``charts/episodic_return``, ``charts/hvalue``, ...):
            the columns ``<column>/seed_<s>`` for every ``s`` in ``config["seeds"]`` are read.

    Returns:
        ``(steps, values)``: ``steps`` float64 ``[T]`` (env steps per seed after each
        iteration), ``values`` float64 ``[S, T]`` in the order of ``config["seeds"]`` (NaN
        where an iteration had no value, e.g. no episode ended). ``T == 0`` for a run without
        metrics rows yet.

    Raises:
        ValueError: ``"column: got ..., accepted: ..."`` naming the per-seed columns the run
            has, when a seed's column is missing.
    """
    if not isinstance(record, RunRecord):
        raise invalid("record", type(record).__name__, "a RunRecord (load_run / find_runs)",
                      got=type(record).__name__)
    seeds = record.seeds
    if not record.metrics:
        return np.zeros(0), np.zeros((len(seeds), 0))
    missing = [s for s in seeds if f"{column}/seed_{s}" not in record.metrics]
    if missing or "global_step" not in record.metrics:
        fams = sorted({c.rsplit("/seed_", 1)[0] for c in record.metrics if "/seed_" in c})
        raise invalid("column", column, f"a per-seed metrics.csv column of {record.path}: "
                      + ", ".join(fams))
    steps = np.asarray(record.metrics["global_step"], dtype=np.float64)
    values = np.stack([np.asarray(record.metrics[f"{column}/seed_{s}"]) for s in seeds])
    return steps.copy(), values.astype(np.float64)


def curve_band(values: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over seeds at each step of ``values [S, T]``, ignoring NaN.

    Returns ``(mean [T], std [T], n [T])``: ``n`` the seeds with a value at that step,
    ``mean`` NaN where ``n == 0``, ``std`` (ddof = 1, :data:`kspin.deep.stats.STD_DDOF`, as
    every across-seed std of kspin) NaN where ``n < 2``. Units of ``values``.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise invalid("values", v.shape, "an array [seeds, steps]", got=f"shape {v.shape}")
    ok = np.isfinite(v)
    n = ok.sum(axis=0)
    filled = np.where(ok, v, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(n > 0, filled.sum(axis=0) / np.maximum(n, 1), np.nan)
        dev = np.where(ok, v - mean, 0.0)
        var = (dev ** 2).sum(axis=0) / np.maximum(n - STD_DDOF, 1)
    std = np.where(n > STD_DDOF, np.sqrt(var), np.nan)
    return mean, std, n


def group_arms(records: Iterable[RunRecord], label: Callable[[Mapping[str, Any]], str],
               sort_key: Callable[[Mapping[str, Any]], Any] | None = None
               ) -> dict[tuple[str, str], list[RunRecord]]:
    """Pool runs into arms: ``(env_id, name) -> [records]``, sorted by env id, then
    ``sort_key`` of the arm's config (when given), then the name; the records of an arm by
    path.

    Runs of one task whose :func:`comparison_key` is equal are one arm (the same setup on
    other seeds), named ``label(config)`` (e.g. ``paper_figs/arms.py``'s ``arm_label``).
    Where two different setups of a task get the same label (e.g. two ``total_steps``),
    each name is the label extended by the keys in which they differ: ``PPO
    [total_steps=200000]``.
    """
    by_setup: dict[tuple[str, tuple[tuple[str, str], ...]], list[RunRecord]] = {}
    for rec in records:
        if not isinstance(rec, RunRecord):
            raise invalid("records", type(rec).__name__, "RunRecords (load_run / find_runs)",
                          got=type(rec).__name__)
        by_setup.setdefault((rec.env_id, comparison_key(rec.config)), []).append(rec)
    Setup = tuple[tuple[str, str], ...]
    labelled: dict[tuple[str, str], list[tuple[Setup, list[RunRecord]]]] = {}
    for (env, key), recs in by_setup.items():
        labelled.setdefault((env, label(recs[0].config)), []).append((key, recs))
    out: list[tuple[tuple[Any, ...], tuple[str, str], list[RunRecord]]] = []
    for (env, lab), setups in labelled.items():
        if len(setups) == 1:
            names = [lab]
        else:
            dicts = [dict(key) for key, _ in setups]
            keys = sorted({k for d in dicts for k in d})
            differ = [k for k in keys if len({d.get(k, "<absent>") for d in dicts}) > 1]
            full = [{**ADDED_FIELDS, **recs[0].config} for _, recs in setups]
            shown = [{k: json.dumps(c[k], sort_keys=True) for k in d}
                     for d, c in zip(dicts, full, strict=True)]
            names = [lab + " [" + ", ".join(f"{k}={w.get(k, '<absent>')}" for k in differ)
                     + "]" for w in shown]  # the values as the runs wrote them
        for name, (_, recs) in zip(names, setups, strict=True):
            recs = sorted(recs, key=lambda r: str(r.path))
            order = () if sort_key is None else sort_key(recs[0].config)
            out.append(((env, order, name), (env, name), recs))
    out.sort(key=lambda t: t[0])
    return {key: recs for _, key, recs in out}


def pooled_curves(records: Iterable[RunRecord], column: str
                  ) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """:func:`curves` of several runs of one arm, their seeds stacked.

    Returns ``(steps [T], values [S, T], seeds [S])``: ``steps`` the sorted union of the
    runs' ``global_step`` values, each run's rows placed at their steps (NaN where a run has
    no row, e.g. an unfinished run); seeds in the runs' order (by path), each run's in its
    config's order.
    """
    records = list(records)
    parts = [(curves(r, column), r.seeds) for r in records]
    if not parts:
        return np.zeros(0), np.zeros((0, 0)), []
    twice = sorted(s for s, n in Counter(s for _, sds in parts for s in sds).items() if n > 1)
    if twice:  # the same run reached through two paths (a copy and its original), say
        raise invalid("records", [str(r.path) for r in records],
                      "runs of one arm on disjoint seeds", got=f"seeds {twice} in more than "
                      "one run")
    steps = np.unique(np.concatenate([st for (st, _), _ in parts]))
    rows: list[np.ndarray] = []
    seeds: list[int] = []
    for (st, vals), sds in parts:
        full = np.full((vals.shape[0], steps.size), np.nan)
        full[:, np.searchsorted(steps, st)] = vals
        rows.extend(full)
        seeds.extend(sds)
    return steps, np.array(rows).reshape(len(seeds), steps.size), seeds
