"""Carry a campaign point's unfinished progress to a new machine through the repository.

A session's machine is lent for a few hours and the next session may start on another one
with an empty ``runs/``: a point still training when a session ends loses everything since
its start, and a point that needs more than one session's time (Ant's 20 seeds, say) never
finishes. The repository is the only thing that survives, so this puts the point's resume
state there:

    python benchmarks/campaign/inflight.py save      # end of a session: snapshot, then commit
    python benchmarks/campaign/inflight.py restore   # new machine (start.sh runs it first)
    python benchmarks/campaign/inflight.py list

``save`` packs every started, unfinished point of the campaign's specs (its run directory:
config.json, each checkpoint, metrics and ``system.json``, without TensorBoard files, logs
or locks) into ``benchmarks/campaign/inflight/<out>/<point>.tar.xz`` with a manifest
``<point>.json`` (the files' sizes and SHA-256, the metrics' last update, the CPU, the
time). It may run while the point trains: each file is read through one open descriptor
(a checkpoint replaced meanwhile is read whole, old or new) and every checkpoint is checked
as a complete zip archive (its CRCs; nothing is unpickled). A group checkpointed at an
earlier update than its metrics show is fine: a resume drops the rows after its checkpoint.
A snapshot larger than ``--max-mb`` compressed (or whose files exceed 8 times that before
compression) is not written: a DDPG point's replay buffers and checkpoints (~200 MB for 5
Hopper seeds at 300k steps) do not belong in git, so its points must finish within a session. Snapshots of points that have since finished or been
archived are deleted.

``restore`` unpacks each snapshot into ``runs/`` where the point has no progress of its own
(no checkpoint, not finished, not archived), after checking every file's SHA-256 and the
snapshot's config.json against the point's resolved config in its spec (the same setup and
seeds; bookkeeping may differ, as for the archive). The sweep then resumes the point from
its checkpoint (``train(resume=...)``). A resume on another CPU does not continue the run bit
for bit (float32 round-off differs) and warns; ``system.json`` records each segment's CPU.

Checkpoints pickle environment state, so they are trusted input: ``restore`` takes only the
snapshots committed to this repository, and only ``--resume`` (through the sweep) reads them.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import platform
import shutil
import sys
import tarfile
import tempfile
import time
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import CHECKPOINT, CONFIG, atomic_write_json
from kspin.deep.sweep import (
    Point,
    Spec,
    parse_spec,
    point_status,
    setup_differences,
    spec_point_status,
)
from kspin.validation import invalid

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = ROOT / "benchmarks" / "campaign"
FORMAT = 1
SKIP_DIRS = {"tb"}
SKIP_FILES = {"sweep.lock"}
SKIP_SUFFIXES = (".log", ".tmp")
RAW_FACTOR = 8  # files this many times --max-mb are not even compressed


def _point_files(point_dir: Path) -> list[Path]:
    """The files of a run directory that a resume needs (relative paths, sorted)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(point_dir):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
        for f in filenames:
            if f in SKIP_FILES or f.endswith(SKIP_SUFFIXES) or f.startswith("."):
                continue
            out.append((Path(dirpath) / f).relative_to(point_dir))
    return sorted(out)


def _read_whole(path: Path) -> bytes:
    """A file's bytes through one descriptor: an ``os.replace`` of the path meanwhile does
    not mix two versions."""
    with open(path, "rb") as fh:
        return fh.read()


def _check_checkpoint(name: str, data: bytes) -> None:
    """A torch checkpoint is a zip archive; a torn one fails its CRC check."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            bad = z.testzip()
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{name}: not a complete checkpoint ({exc})") from None
    if bad is not None:
        raise ValueError(f"{name}: member {bad} fails its CRC check")


def _last_update(metrics: bytes) -> int | None:
    lines = [ln for ln in metrics.decode(errors="replace").splitlines() if ln.strip()]
    if len(lines) < 2:
        return None
    head, last = lines[0].split(","), lines[-1].split(",")
    try:
        return int(last[head.index("update")])
    except (ValueError, IndexError):
        return None


def default_specs() -> list[Path]:
    return sorted(CAMPAIGN.glob("*.toml"))


def _points(specs: Iterable[Path]) -> list[tuple[Spec, Point]]:
    """Every point of the specs, once per run directory."""
    seen: set[Path] = set()
    out = []
    for path in specs:
        spec = parse_spec(path)
        for p in spec.points:
            key = p.dir.resolve()
            if key not in seen:
                seen.add(key)
                out.append((spec, p))
    return out


def snapshot_paths(store: Path, point: Point) -> tuple[Path, Path]:
    """(``<store>/<out>/<point>.tar.xz``, its manifest ``.json``)."""
    base = store / point.dir.parent.name / point.dir.name
    return base.with_name(base.name + ".tar.xz"), base.with_name(base.name + ".json")


def _has_progress(point_dir: Path) -> bool:
    return point_dir.is_dir() and any(point_dir.rglob(CHECKPOINT))


def save_point(point: Point, store: Path, max_mb: float) -> str:
    """Snapshot one started, unfinished point; returns a line saying what was done."""
    files = _point_files(point.dir)
    raw = sum((point.dir / f).stat().st_size for f in files)
    if raw > RAW_FACTOR * max_mb * 2**20:  # a replay buffer: not worth compressing
        return (f"too large {point.name}: {raw / 2**20:.0f} MB of files > {RAW_FACTOR} x --max-mb "
                f"{max_mb:g}; not saved (its progress stays in runs/ only)")
    data = {str(f): _read_whole(point.dir / f) for f in files}
    for name, blob in data.items():
        if Path(name).name == CHECKPOINT:
            _check_checkpoint(name, blob)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz", preset=6) as tar:
        for name, blob in data.items():
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode = len(blob), int(time.time()), 0o644
            tar.addfile(info, io.BytesIO(blob))
    packed = buf.getvalue()
    mb = len(packed) / 2**20
    if mb > max_mb:
        return (f"too large {point.name}: {mb:.1f} MB compressed > --max-mb {max_mb:g}; "
                "not saved (its progress stays in runs/ only)")
    updates = {name: _last_update(blob) for name, blob in data.items()
               if Path(name).name == "metrics.csv"}
    manifest = {
        "format": FORMAT, "point": point.name, "dir": str(point.dir),
        "saved_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cpu": _cpu(), "host_python": platform.python_version(),
        "metrics_last_update": updates, "bytes_packed": len(packed),
        "files": {name: {"bytes": len(blob), "sha256": hashlib.sha256(blob).hexdigest()}
                  for name, blob in data.items()},
    }
    tar_path, man_path = snapshot_paths(store, point)
    tar_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tar_path.with_name(tar_path.name + ".tmp")
    tmp.write_bytes(packed)
    os.replace(tmp, tar_path)
    atomic_write_json(man_path, manifest)
    shown = ", ".join(f"{k}: update {v}" for k, v in sorted(updates.items()) if v is not None)
    return f"saved    {point.name}: {mb:.1f} MB ({shown}) -> {tar_path.relative_to(store)}"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _drop(store: Path, point: Point) -> bool:
    gone = False
    for p in snapshot_paths(store, point):
        if p.exists():
            p.unlink()
            gone = True
    return gone


def save(specs: Iterable[Path], store: Path, max_mb: float) -> list[str]:
    """Snapshot every started, unfinished point; drop the snapshots of finished ones."""
    lines = []
    for spec, point in _points(specs):
        status, _ = spec_point_status(spec, point)
        if status in ("done", "archived"):
            if _drop(store, point):
                lines.append(f"dropped  {point.name}: {status}, its snapshot is no longer needed")
            continue
        if status in ("interrupted", "running", "failed") and _has_progress(point.dir):
            lines.append(save_point(point, store, max_mb))
    return lines


def _check_config(spec: Spec, point: Point, got: dict[str, Any]) -> None:
    diff = setup_differences(got, point)
    if diff:
        raise invalid(f"snapshot of {point.name}", spec.path,
                      f"a snapshot with the spec's setup and seeds; it differs in "
                      f"{', '.join(diff[:4])} (delete the snapshot or rename the point)")


def restore_point(spec: Spec, point: Point, store: Path) -> str:
    tar_path, man_path = snapshot_paths(store, point)
    manifest = json.loads(man_path.read_text())
    if manifest.get("format") != FORMAT:
        raise invalid("snapshot format", manifest.get("format"), str(FORMAT))
    status, _ = spec_point_status(spec, point)
    if status in ("done", "archived"):
        return f"stale    {point.name}: {status}; snapshot not needed (save drops it)"
    if status == "running":
        return f"kept     {point.name}: running here"
    if _has_progress(point.dir):
        return f"kept     {point.name}: runs/ has its own checkpoint"
    with tarfile.open(tar_path, mode="r:xz") as tar:
        members = {m.name: m for m in tar.getmembers()}
        if set(members) != set(manifest["files"]):
            raise invalid(f"snapshot {tar_path.name}", sorted(members),
                          "the files its manifest lists")
        blobs = {}
        for name, m in members.items():
            fh = tar.extractfile(m) if m.isfile() else None
            if fh is None:
                raise invalid(f"snapshot {tar_path.name}", name, "regular files only")
            blobs[name] = fh.read()
    for name, blob in blobs.items():
        want = manifest["files"][name]["sha256"]
        if hashlib.sha256(blob).hexdigest() != want:
            raise invalid(f"snapshot {tar_path.name}", name, "a file matching its SHA-256")
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise invalid(f"snapshot {tar_path.name}", name, "paths inside the point")
    _check_config(spec, point, json.loads(blobs[CONFIG]))
    point.dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{point.dir.name}.", dir=point.dir.parent))
    for name, blob in blobs.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_bytes(blob)
    if point.dir.exists():  # pending (only its sweep_point.json): replaced
        shutil.rmtree(point.dir)
    os.replace(tmp, point.dir)
    assert point_status(point.dir)[0] == "interrupted"
    ups = ", ".join(f"{k}: update {v}" for k, v in sorted(manifest["metrics_last_update"].items())
                    if v is not None)
    return (f"restored {point.name}: saved {manifest['saved_utc']} on {manifest['cpu']} "
            f"({ups}); the sweep resumes it")


def restore(specs: Iterable[Path], store: Path) -> list[str]:
    lines = []
    for spec, point in _points(specs):
        if snapshot_paths(store, point)[1].exists():
            lines.append(restore_point(spec, point, store))
    return lines


def listing(specs: Iterable[Path], store: Path) -> list[str]:
    lines = []
    for spec, point in _points(specs):
        tar_path, man_path = snapshot_paths(store, point)
        if man_path.exists():
            m = json.loads(man_path.read_text())
            status, _ = spec_point_status(spec, point)
            lines.append(f"{point.name}: saved {m['saved_utc']}, {m['bytes_packed'] / 2**20:.1f} MB,"
                         f" {m['metrics_last_update']}; here: {status}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("save", "restore", "list"))
    ap.add_argument("specs", nargs="*", type=Path,
                    help="sweep specs (default: every benchmarks/campaign/*.toml)")
    ap.add_argument("--store", type=Path, default=CAMPAIGN / "inflight",
                    help="where snapshots live (default: benchmarks/campaign/inflight)")
    ap.add_argument("--max-mb", type=float, default=25.0,
                    help="largest compressed snapshot saved, in MB (default 25; > 0)")
    args = ap.parse_args(argv)
    try:
        if not args.max_mb > 0:
            raise invalid("--max-mb", args.max_mb, "> 0")
        specs = args.specs or default_specs()
        fn = {"save": lambda: save(specs, args.store, args.max_mb),
              "restore": lambda: restore(specs, args.store),
              "list": lambda: listing(specs, args.store)}[args.action]
        for line in fn():
            print(line)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
