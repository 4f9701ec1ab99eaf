"""Sweeps: a grid of runs from one spec, on one machine or a Ray cluster, that survives
interruptions. ``python -m kspin.deep.sweep SPEC.toml [--jobs N] [--backend local|ray]``.

A spec (TOML) is a base config plus a grid::

    out = "runs/tiny"          # where the sweep lives (required)
    archive = "docs/results/tiny"  # optional: finished points kept in the repository
    seeds = [0, 1]             # the seeds of every point (else base.seeds, else the default)
    num_cpus = 1               # Ray: CPUs per task (default: the point's torch_threads)
    [base]                     # train flags' field names (plus "algo" and "preset")
    preset = "cleanrl"
    env = "Hopper-v5"          # "env" is the flag's name of the field env_id; both work
    total_steps = 4096
    [grid]                     # field -> list of values; every combination is one point
    lam = [0.0, 0.015625]

Configurations that are not a product of values are listed as arms, each crossed with the
grid (``[[arms]]``: an optional ``name`` and field overrides)::

    [[arms]]
    name = "ppo"
    lam = 0.0
    [[arms]]
    name = "pph-authors"
    lam = 0.015625
    h_reward_norm = "minmax"
    h_gamma = 0.8

Every point is one run directory ``<out>/<name>`` (``name`` from the arm's name and the
grid values, e.g. ``lam=0.015625`` or ``pph-authors,k=8``) whose seeds train batched in one process (``kspin.deep.train``).
Unknown keys and bad values are refused before anything starts, naming the key: every
point's config is built and validated first.

**Safety.** A point is run by a worker that holds an exclusive ``fcntl`` lock on
``<point>/sweep.lock`` for as long as it runs (released by the OS when the worker dies),
so two sweeps started on the same ``out`` never run one point twice; the second skips it.
A finished point (``eval.json`` present) is never recomputed; an interrupted one (started,
not finished, not running) resumes from its checkpoint (``train(resume=...)``); a failed
one (its worker raised; the error is kept in ``<point>/sweep_failed.json``) is retried only
with ``--retry-failed``. ``<out>/index.json`` (written atomically whenever a point changes
state) lists every point with its directory (relative to ``out``), config, status and
result summary. ``--status`` prints
each point's state (done, archived, running, interrupted, failed with its last error line,
pending) and starts nothing.

**Archive** (``archive = "DIR"`` at the top of the spec): ``--archive`` copies the finished
points' summaries there (``kspin.deep.results.archive_run``), small enough to commit, and a
point whose copy is there counts as finished (``archived``) where its run directory is gone
(a fresh clone, a new machine): it is not run again. An archived copy whose setup or seeds
differ from the point's (a spec edited afterwards) is refused before anything runs. With
``archive_policies = true`` the copy keeps the final policies too (``policy.pt``: tensors,
read with ``weights_only=True``), so that ``load_policy``, rendering and the cross-seed
agreement (``kspin.deep.agreement``) work on the archive.

**Several specs** (``python -m kspin.deep.sweep A.toml B.toml ...``): all are validated
first, then their points run as one queue in the order given, so that the cores stay busy
from the last points of one spec into the first of the next; ``--status`` lists each
spec's points under its path. ``--max-points N`` runs only the queue's first N points still
to run (an interrupted one counts; finished and archived ones do not), for a machine that
has time for so many.

**Moving a sweep to another machine** (``--pack FILE`` on the first, ``--unpack FILE`` on
the second, then the sweep as usual): every started point, under its lock, in one checked
archive (:mod:`kspin.deep.sweep_move`).

**Local backend** (default): up to ``--jobs`` points at once (default: the CPU count), each
a worker process; a point whose config does not set ``torch_threads`` gets
``max(1, cpus // jobs)`` so that the cores are not oversubscribed.

**Serial backend** (``--backend serial``): the points one after another in this process,
for debugging a point and for sweeps of points shorter than a process start.

**Ray backend** (``--backend ray [--address ADDR]``, the ``kspin[ray]`` extra): one Ray task
per point with ``num_cpus`` CPUs, on a local Ray (started here) or an existing cluster. The
tasks write their run directories where the spec says, so on a cluster ``out`` must be on a
filesystem every node mounts at the same path (NFS or similar, with working ``flock``; on
a filesystem without it the lock does not protect against two sweeps).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import CONFIG, EVAL, atomic_write_json
from kspin.deep.config import available_cpus
from kspin.deep.processes import die_with_parent
from kspin.deep.registry import config_from_dict
from kspin.deep.run import train
from kspin.deep.sweep_move import pack, unpack
from kspin.deep.sweep_spec import (
    FAILED,
    INDEX,
    LOCK,
    POINT,
    STATUSES,
    Point,
    Spec,
    archive_points,
    held_lock,
    parse_spec,
    point_status,
    setup_differences,
    spec_point_status,
    status_lines,
    write_index,
)
from kspin.validation import invalid

__all__ = ["FAILED", "INDEX", "LOCK", "POINT", "STATUSES", "Point", "Spec", "archive_points",
           "main", "parse_spec", "point_status", "run_local", "run_point", "run_ray", "run_serial",
           "setup_differences", "spec_point_status", "status_lines", "write_index"]

LOCK_WAIT_S = 2.0
"""How long a worker keeps trying to take its point's lock before it leaves the point to the
process that holds it (a status probe, index write or pack check holds it for a moment)."""
PARENT_ENV = "KSPIN_SWEEP_PARENT"
"""Environment variable with the local backend driver's pid, for its workers."""


# ------------------------------------------------------------------------------ one point
def run_point(point_dir: str | Path) -> str:
    """Run (or resume) the point in ``point_dir`` under its lock; returns its final status
    (``done``, ``failed``, or ``running`` if another process holds the lock)."""
    point_dir = Path(point_dir)
    point_dir.mkdir(parents=True, exist_ok=True)
    with held_lock(point_dir, wait_s=LOCK_WAIT_S) as mine:
        if not mine:
            return "running"
        if (point_dir / EVAL).exists():
            return "done"
        try:
            if (point_dir / CONFIG).exists():
                train(resume=point_dir)
            else:
                cfg = config_from_dict(json.loads((point_dir / POINT).read_text()))
                train(cfg)
        except (KeyboardInterrupt, SystemExit):
            raise  # stopped, not failed: the point stays interrupted, resumable
        except BaseException as exc:  # noqa: BLE001 - recorded in the point
            last = f"{type(exc).__name__}: {exc}".strip().splitlines()[-1]
            atomic_write_json(point_dir / FAILED, {"error": last,
                                                   "traceback": traceback.format_exc()})
            return "failed"
        (point_dir / FAILED).unlink(missing_ok=True)
        return "done"


def _prepare(spec: Spec, point: Point, retry_failed: bool) -> bool:
    """Write the point's config for its worker; True if the point should run now."""
    status, _ = spec_point_status(spec, point)
    if status in ("done", "archived", "running") or (status == "failed" and not retry_failed):
        return False
    point.dir.mkdir(parents=True, exist_ok=True)
    if status == "failed":
        (point.dir / FAILED).unlink(missing_ok=True)
    if not (point.dir / CONFIG).exists():
        atomic_write_json(point.dir / POINT, point.config.to_dict())
    return True


# ------------------------------------------------------------------------------ backends
def _specs(spec: Spec | Sequence[Spec]) -> list[Spec]:
    return [spec] if isinstance(spec, Spec) else list(spec)


def _todo(specs: list[Spec], retry_failed: bool,
          max_points: int | None = None) -> list[tuple[Spec, Point]]:
    """The points to run, in spec order, then point order (the first ``max_points`` of
    them; None: all); a point directory that two specs share is taken once."""
    if max_points is not None and (isinstance(max_points, bool)
                                   or not isinstance(max_points, int) or max_points < 1):
        raise invalid("max_points", max_points, "an int >= 1, or None for every point")
    seen: set[Path] = set()
    out = []
    for spec in specs:
        for p in spec.points:
            if max_points is not None and len(out) == max_points:
                return out
            key = p.dir.resolve()
            if key not in seen and _prepare(spec, p, retry_failed):
                out.append((spec, p))
            seen.add(key)
    return out


def run_local(spec: Spec | Sequence[Spec], jobs: int, retry_failed: bool = False,
              quiet: bool = False, max_points: int | None = None) -> None:
    """Run the points as worker processes, ``jobs`` at once. With several specs their
    points form one queue (the first spec's first), so the cores stay busy from one spec's
    last points into the next spec's first. ``max_points``: run only the queue's first
    ``max_points`` points still to run (finished and archived ones do not count)."""
    specs = _specs(spec)
    todo = _todo(specs, retry_failed, max_points)
    running: dict[Path, tuple[subprocess.Popen, Point, Spec]] = {}
    for s in specs:
        write_index(s)
    env = {**os.environ, PARENT_ENV: str(os.getpid())}  # workers die with this driver
    while todo or running:
        while todo and len(running) < jobs:
            sp, p = todo.pop(0)
            threads = p.config.resolved_torch_threads
            proc = subprocess.Popen(
                [sys.executable, "-m", "kspin.deep.sweep", "--run-point", str(p.dir)],
                env={**env, "OMP_NUM_THREADS": str(threads)},
                stdout=subprocess.DEVNULL if quiet else None, stderr=None)
            running[p.dir] = (proc, p, sp)
            if not quiet:
                print(f"started {p.dir} (pid {proc.pid}, {threads} torch threads)", flush=True)
            write_index(sp)
        time.sleep(0.2)
        for key, (proc, p, sp) in list(running.items()):
            if proc.poll() is not None:
                del running[key]
                status, err = point_status(p.dir)
                if not quiet:
                    print(f"{p.dir}: {status}" + (f" ({err})" if err else ""), flush=True)
                write_index(sp)
    for s in specs:
        write_index(s)


def run_serial(spec: Spec | Sequence[Spec], retry_failed: bool = False, quiet: bool = False,
               max_points: int | None = None) -> None:
    """Run the points one after another in this process (no worker processes): for
    debugging a point (a breakpoint or a traceback in its own code reaches the terminal) and
    for small sweeps where starting a process per point would take longer than the point.
    The queue, locks and statuses are :func:`run_local`'s; Ctrl-C stops the sweep and leaves
    the current point interrupted (resumable)."""
    specs = _specs(spec)
    todo = _todo(specs, retry_failed, max_points)
    for s in specs:
        write_index(s)
    for sp, p in todo:
        if not quiet:
            print(f"started {p.dir} (in this process)", flush=True)
        status = run_point(p.dir)
        if not quiet:
            print(f"{p.dir}: {status}", flush=True)
        write_index(sp)


def run_ray(spec: Spec | Sequence[Spec], address: str | None, retry_failed: bool = False,
            quiet: bool = False, init_kwargs: dict[str, Any] | None = None,
            max_points: int | None = None) -> None:
    """Run the points as Ray tasks (one per point, ``num_cpus`` each; several specs'
    points submitted together, in spec order; ``max_points`` as for :func:`run_local`)."""
    try:
        import ray
    except ImportError:
        raise invalid("backend", "ray", "'local', or install the extra: pip install "
                      "'kspin[ray]'") from None
    specs = _specs(spec)
    todo = _todo(specs, retry_failed, max_points)
    for s in specs:
        write_index(s)
    if not todo:
        return
    started_here = not ray.is_initialized()
    if started_here:
        # no address: a new local Ray ('local'), never a cluster that a
        # ray_current_cluster file left on this machine points at
        ray.init(address=address if address is not None else "local", **(init_kwargs or {}))
    try:
        remote = ray.remote(_ray_point)
        refs = {}
        for sp, p in todo:
            cpus = sp.num_cpus or p.config.resolved_torch_threads
            refs[remote.options(num_cpus=cpus).remote(str(p.dir.resolve()), cpus)] = (sp, p)
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                status = ray.get(ref)
                sp, p = refs[ref]
                if not quiet:
                    print(f"{p.dir}: {status}", flush=True)
                write_index(sp)
    finally:
        if started_here:
            ray.shutdown()
    for s in specs:
        write_index(s)


def _ray_point(point_dir: str, threads: int) -> str:
    import torch

    torch.set_num_threads(threads)
    return run_point(point_dir)



def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m kspin.deep.sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", nargs="*", help="the sweep spec (TOML); several specs run as one "
                   "queue of points, in the order given")
    p.add_argument("--status", action="store_true", help="print every point's state, run nothing")
    p.add_argument("--jobs", type=int, default=None,
                   help="local backend: points at once (default: the CPU count)")
    p.add_argument("--backend", choices=["local", "serial", "ray"], default="local",
                   help="local: points as worker processes, --jobs at once; serial: one after "
                        "another in this process (debugging, tiny sweeps); ray: Ray tasks")
    p.add_argument("--address", default=None, help="Ray: address of an existing cluster")
    p.add_argument("--retry-failed", action="store_true", help="run failed points again")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="run only the first N points of the queue still to run, then stop "
                        "(default: all; the exit status is 1 while points remain)")
    p.add_argument("--archive", metavar="DEST", nargs="?", const="", default=None,
                   help="copy every finished point's config.json, eval.json and a compact "
                        "metrics.csv to DEST/<point> (kspin.deep.results.archive_run; no DEST: "
                        "the spec's 'archive'), run nothing")
    p.add_argument("--pack", metavar="FILE", default=None,
                   help="write every started point (finished, interrupted, failed) into the "
                        "archive FILE (.tar.xz, .tar.gz or .tar), holding their locks, to move "
                        "the sweep to another machine (kspin.deep.sweep_move); run nothing")
    p.add_argument("--unpack", metavar="FILE", default=None,
                   help="put the points of a --pack archive into this spec's out, checked "
                        "first; the sweep, started next, resumes them; run nothing")
    p.add_argument("--max-mb", type=float, default=None,
                   help="--pack: refuse an archive larger than this (default: no limit)")
    p.add_argument("--replace", action="store_true",
                   help="--unpack: discard a point's own progress here in favour of the pack's")
    p.add_argument("--accept-stack-change", action="store_true",
                   help="--unpack: even where torch, numpy, MuJoCo, Gymnasium or the machine "
                        "type differ from the pack's")
    p.add_argument("--run-point", metavar="POINT_DIR", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.run_point:
        die_with_parent(PARENT_ENV, "sweep worker")  # the driver's death ends its workers
        return 0 if run_point(a.run_point) in ("done", "running") else 1
    try:
        if a.archive and a.archive.endswith(".toml"):
            raise invalid("archive", a.archive, "a directory, not a spec (write the spec "
                          "first: SPEC.toml --archive [DEST])")
        if not a.spec:
            raise invalid("spec", None, "the path of a sweep spec (TOML), or several")
        modes = [f for f, v in (("--archive", a.archive), ("--pack", a.pack),
                                ("--unpack", a.unpack), ("--status", a.status or None))
                 if v is not None]
        if len(modes) > 1:
            raise invalid("mode", modes, "at most one of --status, --archive, --pack, --unpack")
        if modes and modes[0] != "--status" and len(a.spec) > 1:
            raise invalid("spec", a.spec, f"one spec with {modes[0]} (each spec has its own "
                          "points)")
        for flag, value, needs in (("max-mb", a.max_mb is not None, a.pack),
                                   ("replace", a.replace, a.unpack),
                                   ("accept-stack-change", a.accept_stack_change, a.unpack)):
            if value and needs is None:
                raise invalid(flag, True, f"--{flag} only with --{'pack' if flag == 'max-mb' else 'unpack'}")
        jobs = a.jobs if a.jobs is not None else available_cpus()
        if jobs < 1:
            raise invalid("jobs", jobs, "an int >= 1")
        if a.max_points is not None and a.max_points < 1:
            raise invalid("max-points", a.max_points, "an int >= 1")
        specs = [parse_spec(path, jobs=jobs if a.backend == "local" else None)
                 for path in a.spec]  # every spec validated before anything runs
        if a.status:
            print("\n".join(_status_text(specs)))
            return 0
        if a.archive is not None:
            for line in archive_points(specs[0], Path(a.archive) if a.archive else None):
                print(line)
            return 0
        if a.pack is not None:
            print("\n".join(pack(specs[0], a.pack, max_mb=a.max_mb)))
            return 0
        if a.unpack is not None:
            print("\n".join(unpack(specs[0], a.unpack, replace=a.replace,
                                   accept_stack_change=a.accept_stack_change)))
            return 0
        if a.backend == "ray":
            run_ray(specs, a.address, a.retry_failed, a.quiet, max_points=a.max_points)
        elif a.backend == "serial":
            run_serial(specs, a.retry_failed, a.quiet, max_points=a.max_points)
        else:
            run_local(specs, jobs, a.retry_failed, a.quiet, max_points=a.max_points)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    lines = _status_text(specs)
    print("\n".join(lines))
    return 0 if all(line.startswith(("done", "archived", "# ")) for line in lines) else 1


def _status_text(specs: list[Spec]) -> list[str]:
    """:func:`status_lines` of each spec, under a ``# <spec path>`` header when several."""
    if len(specs) == 1:
        return status_lines(specs[0])
    out = []
    for s in specs:
        out += [f"# {s.path}", *status_lines(s)]
    return out


if __name__ == "__main__":
    raise SystemExit(main())
