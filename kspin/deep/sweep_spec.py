"""Sweep specs and the state of their points: :func:`parse_spec` expands a spec (TOML) into
validated :class:`Point` s; :func:`point_status` tells a point's state from its directory
alone (its ``sweep.lock`` held by a live process: running); :func:`write_index` writes
``<out>/index.json``. The spec format, the statuses and the lock are described in
:mod:`kspin.deep.sweep`, which runs the points; :mod:`kspin.deep.sweep_move` moves an
unfinished sweep to another machine.
"""

from __future__ import annotations

import dataclasses
import fcntl
import itertools
import json
import os
import stat
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import CONFIG, EVAL, atomic_write_json
from kspin.deep.config import ADDED_FIELDS, RunConfig, available_cpus
from kspin.deep.divergence import describe
from kspin.deep.registry import algo_names, resolve_algo
from kspin.deep.results import archive_run, comparison_key
from kspin.deep.stats import iqm, seed_means
from kspin.validation import invalid

LOCK = "sweep.lock"
FAILED = "sweep_failed.json"
POINT = "sweep_point.json"
INDEX = "index.json"
STATUSES = ("done", "archived", "running", "interrupted", "failed", "pending")
_TOP_KEYS = {"out", "archive", "archive_policies", "seeds", "num_cpus", "base", "grid", "arms"}
_ALIASES = {"env": "env_id"}  # flag name -> field name



def _load_toml(path: Path) -> dict[str, Any]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise invalid("spec", str(path), "a TOML file that exists") from None
    except tomllib.TOMLDecodeError as exc:
        raise invalid("spec", str(path), f"valid TOML ({exc})") from None


def _value_name(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "-".join(_value_name(x) for x in v)
    if isinstance(v, dict):
        return "-".join(f"{k}{_value_name(x)}" for k, x in sorted(v.items()))
    if isinstance(v, float):
        return repr(v)
    return str(v).replace("/", "_").replace(" ", "")


@dataclass(frozen=True)
class Point:
    """One grid point: its name, directory and validated, unresolved config."""

    name: str
    dir: Path
    config: RunConfig
    grid_values: dict[str, Any]


@dataclass(frozen=True)
class Spec:
    """A parsed, validated sweep spec."""

    path: Path
    out: Path
    points: tuple[Point, ...]
    num_cpus: int | None
    raw: dict[str, Any]
    archive: Path | None = None
    """Where the finished points' summaries are kept (the spec's ``archive``), or None."""
    archive_policies: bool = False
    """Whether the archive keeps each point's ``policy.pt`` (the spec's ``archive_policies``)."""


def _fields(cfg_cls: type[RunConfig]) -> set[str]:
    return {f.name for f in dataclasses.fields(cfg_cls)}


def _coerce(cfg_cls: type[RunConfig], key: str, value: Any) -> Any:
    """TOML arrays -> tuples for tuple fields; tables -> dicts; else unchanged."""
    field = next(f for f in dataclasses.fields(cfg_cls) if f.name == key)
    if "tuple" in str(field.type) and isinstance(value, list):
        return tuple(value)
    return value


def parse_spec(path: str | Path, jobs: int | None = None) -> Spec:
    """Read, expand and validate a spec; every error names its key, before anything runs.

    ``jobs`` (the local backend's ``--jobs``) sets ``torch_threads = max(1, cpus // jobs)``
    for points whose config does not set it.
    """
    path = Path(path)
    raw = _load_toml(path)
    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise invalid("spec", unknown[0], f"top-level keys {sorted(_TOP_KEYS)} (in {path})")
    if not isinstance(raw.get("out"), str) or not raw["out"]:
        raise invalid("out", raw.get("out"), "a non-empty directory path (required)")
    out = Path(raw["out"])
    if out.exists() and not out.is_dir():
        raise invalid("out", raw["out"], "a directory, or a path that does not exist yet")
    archive = raw.get("archive")
    if archive is not None and (not isinstance(archive, str) or not archive):
        raise invalid("archive", archive, "a non-empty directory path")
    archive_policies = raw.get("archive_policies", False)
    if not isinstance(archive_policies, bool):
        raise invalid("archive_policies", archive_policies, "true or false")
    for name in ("base", "grid"):
        if not isinstance(raw.get(name, {}), dict):
            raise invalid(name, raw[name], "a TOML table")
    base = dict(raw.get("base", {}))
    grid = dict(raw.get("grid", {}))
    arms = raw.get("arms", [{}])
    if not isinstance(arms, list) or not arms or not all(isinstance(x, dict) for x in arms):
        raise invalid("arms", arms, "a non-empty array of tables ([[arms]])")
    arms = [{_ALIASES.get(k, k): v for k, v in arm.items()} for arm in arms]
    arm_names = [arm.get("name") for arm in arms]
    if len(arms) > 1 and not all(isinstance(n, str) and n for n in arm_names):
        raise invalid("arms.name", arm_names, "a non-empty name for every arm (when there are "
                      "several)")
    base = {_ALIASES.get(k, k): v for k, v in base.items()}
    grid = {_ALIASES.get(k, k): v for k, v in grid.items()}
    if "seeds" in raw:
        if "seeds" in grid:
            raise invalid("seeds", raw["seeds"], "seeds at the top level or in [grid], not both")
        base["seeds"] = raw["seeds"]
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise invalid(f"grid.{key}", values, "a non-empty list of values")
    num_cpus = raw.get("num_cpus")
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                 or num_cpus < 1):
        raise invalid("num_cpus", num_cpus, "an int >= 1")
    if "out" in base or "out" in grid:
        raise invalid("base.out", base.get("out", grid.get("out")),
                      "no per-point out: each point's directory is <out>/<name>")

    keys = list(grid)
    points = []
    for arm, combo in itertools.product(arms, itertools.product(*(grid[k] for k in keys))):
        values = dict(zip(keys, combo, strict=True))
        arm_fields = {k: v for k, v in arm.items() if k != "name"}
        clash = sorted(set(arm_fields) & set(grid))
        if clash:
            raise invalid(f"arms.{clash[0]}", arm_fields[clash[0]],
                          "a field that is not also in [grid]")
        merged = {**base, **arm_fields, **values}
        algo = merged.pop("algo", "ppo")
        preset = merged.pop("preset", None)
        try:
            cfg_cls, overrides = resolve_algo(algo)
        except ValueError:
            raise invalid("algo", algo, f"one of the --algo names {algo_names()}") from None
        names = _fields(cfg_cls)
        for key in merged:
            if key not in names:
                where = "grid" if key in grid else "arms" if key in arm_fields else "base"
                raise invalid(f"{where}.{key}", merged[key],
                              f"a field of {cfg_cls.__name__} (--algo {algo}): "
                              f"{sorted(names)}")
        if preset is not None and preset not in cfg_cls.PRESETS:
            raise invalid("preset", preset, f"one of {sorted(cfg_cls.PRESETS)}")
        parts = ([arm["name"]] if arm.get("name") else []) + [
            f"{k}={_value_name(v)}" for k, v in values.items()]
        name = ",".join(parts) or "base"
        if "/" in name or "\\" in name or name in (".", ".."):
            raise invalid("arms.name" if arm.get("name") else "grid", name, "point names "
                          "that are one directory of out (no '/' or '\\', not '.' or '..')")
        point_dir = out / name
        kwargs = {k: _coerce(cfg_cls, k, v) for k, v in merged.items()}
        if "torch_threads" not in kwargs and jobs is not None:
            kwargs["torch_threads"] = max(1, available_cpus() // jobs)
        kwargs.setdefault("quiet", True)
        try:
            cfg = cfg_cls.preset(preset, **{**overrides, **kwargs, "out": str(point_dir)})
            cfg.validate()
        except ValueError as exc:
            raise ValueError(f"point {name}: {exc}") from None
        except TypeError as exc:
            raise invalid(f"point {name}", merged, f"values of the right type ({exc})") from None
        points.append(Point(name, point_dir, cfg, {**arm_fields, **values}))
    names_seen = [p.name for p in points]
    if len(set(names_seen)) != len(names_seen):
        dups = sorted({n for n in names_seen if names_seen.count(n) > 1})
        raise invalid("arms.name", dups, "distinct point names (arms' names and grid values "
                      "that give every point a directory of its own)")
    spec = Spec(path, out, tuple(points), num_cpus, raw,
                Path(archive) if archive is not None else None, archive_policies)
    for p in points:
        _check_archived(spec, p)
        _check_started(p)
    return spec


def archived_dir(spec: Spec, point: Point) -> Path | None:
    """The point's finished copy in the spec's archive (``<archive>/<name>`` with eval.json
    and config.json), or None."""
    if spec.archive is None:
        return None
    d = spec.archive / point.name
    return d if (d / EVAL).is_file() and (d / CONFIG).is_file() else None


def setup_differences(got: dict[str, Any], point: Point) -> list[tuple[str, Any, Any]]:
    """Where the run config ``got`` (a config.json) is not the point's setup, as (key, its
    value in ``got``, the point's value) with ``"<absent>"`` for a missing key: ``"seeds"``
    first if the seeds differ, then every key of :func:`kspin.deep.results.comparison_key`
    (every key but bookkeeping) that differs."""
    if not isinstance(got, dict):  # a config.json holding a list or a number: no setup
        return [("config.json", type(got).__name__, "a JSON object")]
    want = point.config.resolved(str(point.dir)).to_dict()
    a, b = dict(comparison_key(got)), dict(comparison_key(want))
    raw_a, raw_b = {**ADDED_FIELDS, **got}, want  # shown as the files write them

    def shown(key: str, keyed: dict[str, str], raw: dict[str, Any]) -> str:
        return json.dumps(raw[key], sort_keys=True) if key in keyed else "<absent>"
    diff = [(k, shown(k, a, raw_a), shown(k, b, raw_b))
            for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]
    if list(got.get("seeds", [])) != list(want["seeds"]):
        diff.insert(0, ("seeds", got.get("seeds"), want["seeds"]))
    return diff


def differences_text(diff: list[tuple[str, Any, Any]]) -> str:
    """:func:`setup_differences`' first four, as ``key=value (spec: value)``."""
    return ", ".join(f"{k}={v} (spec: {w})" for k, v, w in diff[:4])


def _refuse_other_setup(point: Point, run_dir: Path, read_as: str, what: str,
                        hint: str) -> None:
    """Refuse ``run_dir`` (a copy of ``point``) when its config.json is not the point's
    setup and seeds, naming the point and the keys; an unreadable file is named as
    ``read_as``."""
    f = run_dir / CONFIG
    try:
        got = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise invalid(read_as, str(f), f"a readable config.json ({exc})") from None
    diff = setup_differences(got, point)
    if diff:
        raise invalid(f"point {point.name}", str(run_dir), f"{what} with the spec's setup and "
                      f"seeds; it differs in {differences_text(diff)} ({hint})")


def _check_archived(spec: Spec, point: Point) -> None:
    """Refuse a spec whose archive holds the point with another setup or other seeds: the
    spec was edited after the point finished, and the archived result is not this point's."""
    d = archived_dir(spec, point)
    if d is not None:
        _refuse_other_setup(point, d, "archive", "an archived copy",
                            "rename the point or move the archived copy away")


def _check_started(point: Point) -> None:
    """Refuse a spec whose ``out`` holds the point started (or finished) with another setup
    or other seeds: the spec was edited after the point began, and resuming it (or taking its
    result) would give the old setup's run under the new spec's name."""
    if (point.dir / CONFIG).is_file():
        _refuse_other_setup(point, point.dir, f"point {point.name}", "a run directory",
                            "the spec was edited after the point started: rename the point, "
                            "or move its directory away")


# ------------------------------------------------------------------------------ point state
def lock_file(point_dir: Path) -> Path:
    """The point's lock file, which must be a regular file if it exists (a FIFO would hang
    the open, a symlink would lock another file, a directory cannot be locked): anything
    else is a ``ValueError`` naming it."""
    lock = point_dir / LOCK
    try:
        mode = os.lstat(lock).st_mode
    except FileNotFoundError:
        return lock
    if not stat.S_ISREG(mode):
        kind = ("a symlink" if stat.S_ISLNK(mode) else "a directory" if stat.S_ISDIR(mode)
                else "a FIFO" if stat.S_ISFIFO(mode) else "not a regular file")
        raise invalid(LOCK, str(lock), f"a regular file or none (it is {kind}; remove it once "
                      "no sweep runs this point)")
    return lock


@contextmanager
def held_lock(point_dir: Path, wait_s: float = 0.0) -> Iterator[bool]:
    """Hold the point's ``sweep.lock`` for a ``with`` block: yields True where this process
    took it (no other sweep runs, packs or unpacks the point until the block ends), False
    where a live process holds it (the block must then leave the point alone). ``wait_s``:
    how long to keep trying (a status probe holds the lock for a moment)."""
    deadline = time.monotonic() + wait_s
    with open(lock_file(point_dir), "a") as fh:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    yield False
                    return
                time.sleep(0.05)
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def locked_by_other(point_dir: Path) -> bool:
    """True if a live process holds the point's lock. The probe takes a shared lock for a
    moment, so probes do not block one another; a worker taking the point waits that moment
    out (:func:`held_lock`'s ``wait_s``)."""
    lock = lock_file(point_dir)
    if not lock.exists():
        return False
    with open(lock, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
        return False


def point_status(point_dir: Path, lock: bool = True) -> tuple[str, str | None]:
    """(status, last error line or None) of a point, from its directory alone. A point whose
    ``eval.json`` cannot be read as an evaluation is ``failed``, naming the file (it would
    otherwise count as done with no result); a finished point with seeds that diverged is
    ``done`` with a note naming them (its other seeds' results stand; it is not rerun).
    ``lock=False``: the status as if no process held the lock (for the lock's holder)."""
    if (point_dir / EVAL).exists():
        ev, damage = _read_eval(point_dir / EVAL)
        return ("failed", damage) if ev is None else ("done", _diverged_note(ev))
    if lock and locked_by_other(point_dir):
        return "running", None
    if (point_dir / FAILED).exists():
        try:
            err = json.loads((point_dir / FAILED).read_text()).get("error")
        except (OSError, json.JSONDecodeError):
            err = "unreadable failure record"
        return "failed", err
    if (point_dir / CONFIG).exists():
        return "interrupted", None
    return "pending", None


def _read_eval(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(eval dict, None)`` if ``path`` reads as an evaluation, else ``(None, what is
    wrong)``."""
    try:
        ev = json.loads(path.read_text())
        if _no_test_episodes(ev):  # a run without test episodes (eval_episodes = 0)
            return ev, None
        seed_means(ev, skip_diverged=True)
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError, AttributeError) as exc:
        return None, (f"{EVAL}: {path} is damaged ({type(exc).__name__}: {str(exc)[:200]}); "
                      "accepted: the eval.json a finished run writes")
    return ev, None


def _no_test_episodes(ev: Any) -> bool:
    """Whether ``ev`` is the evaluation of a run with ``eval_episodes = 0``: its seeds listed,
    none with a return."""
    return (isinstance(ev, dict) and ev.get("episodes_per_seed") == 0
            and isinstance(ev.get("seeds"), dict) and bool(ev["seeds"])
            and all(isinstance(r, dict) and not r.get("returns") for r in ev["seeds"].values()))


def _diverged_note(ev: dict[str, Any]) -> str | None:
    """``"diverged: ..."`` naming each seed of a readable eval dict that diverged."""
    per_seed = ev["seeds"]
    recs = [r["diverged"] for r in per_seed.values()
            if isinstance(r, dict) and isinstance(r.get("diverged"), dict)]
    if not recs:
        return None
    return f"diverged: {len(recs)} of {len(per_seed)} seeds; " + "; ".join(
        describe(r) if {"seed", "iteration", "global_step", "quantity", "what"} <= set(r)
        else "a seed diverged" for r in recs)


def point_summary(point_dir: Path) -> dict[str, Any] | None:
    """Per-seed mean test returns of a finished point, with mean, std (ddof 1) and IQM."""

    try:
        ev = json.loads((point_dir / EVAL).read_text())
        if _no_test_episodes(ev):
            return {"n_seeds": 0, "per_seed_means": {}, "mean": None, "std": None,
                    "iqm": None, "test_episodes": 0}
        seeds, means = seed_means(ev, skip_diverged=True)
    except (OSError, ValueError, json.JSONDecodeError):
        return None
    diverged = sorted(int(s) for s, r in ev["seeds"].items() if "diverged" in r)
    if not seeds:  # every seed diverged
        return {"n_seeds": 0, "per_seed_means": {}, "mean": None, "std": None, "iqm": None,
                "diverged_seeds": diverged}
    return {"n_seeds": len(seeds), "per_seed_means": dict(zip(map(str, seeds), means.tolist(),
                                                               strict=True)),
            **({"diverged_seeds": diverged} if diverged else {}),
            "mean": float(means.mean()),
            "std": float(means.std(ddof=1)) if len(means) > 1 else None,
            "iqm": iqm(means)}


def write_index(spec: Spec) -> dict[str, Any]:
    """Write ``<out>/index.json`` from the points' directories (atomically); returns it."""
    points = []
    for p in spec.points:
        status, err = spec_point_status(spec, p)
        where = archived_dir(spec, p) if status == "archived" else p.dir
        points.append({"name": p.name, "dir": p.dir.name, "grid": p.grid_values,
                       "config": p.config.to_dict(), "status": status, "error": err,
                       "archived_dir": str(where.resolve()) if status == "archived" else None,
                       "summary": point_summary(where) if status in ("done", "archived") else None})
    index = {"spec": spec.raw, "spec_path": str(spec.path), "points": points,
             "updated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    spec.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(spec.out / INDEX, index)
    return index


def spec_point_status(spec: Spec, point: Point, lock: bool = True) -> tuple[str, str | None]:
    """:func:`point_status` of the point's directory, except that a point not finished
    there but finished in the spec's archive is ``archived`` (done: not run again)."""
    status, err = point_status(point.dir, lock)
    if status != "done" and archived_dir(spec, point) is not None:
        return "archived", None
    return status, err



def status_lines(spec: Spec) -> list[str]:
    """One line per point: ``<status>  <name>  [error]``."""
    lines = []
    for p in spec.points:
        status, err = spec_point_status(spec, p)
        lines.append(f"{status:<11s} {p.name}" + (f"  ({err})" if err else ""))
    return lines


def archive_points(spec: Spec, dest: Path | None = None) -> list[str]:
    """Archive every point of ``spec`` finished in its directory to ``dest/<name>``
    (:func:`kspin.deep.results.archive_run`; ``dest`` defaults to the spec's ``archive``);
    one line per point: archived, kept (archived before, its run directory gone) or its
    status."""
    if dest is None:
        if spec.archive is None:
            raise invalid("archive", None, f"a destination: --archive DEST, or an 'archive' "
                          f"key in {spec.path}")
        dest = spec.archive
    lines = []
    for p in spec.points:
        status, _ = spec_point_status(spec, p)
        if status == "done":
            archive_run(p.dir, dest / p.name, policies=spec.archive_policies)
            lines.append(f"archived    {p.name} -> {dest / p.name}")
        elif status == "archived" and dest.resolve() == spec.archive.resolve():
            lines.append(f"archived    {p.name} (kept: {dest / p.name})")
        elif status == "archived":
            lines.append(f"archived    {p.name} (only in {archived_dir(spec, p)}; not copied)")
        else:
            lines.append(f"{status:<11s} {p.name} (not archived)")
    return lines


