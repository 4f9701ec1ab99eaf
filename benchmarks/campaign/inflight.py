"""Carry a campaign point's unfinished progress to a new machine through the repository.

A session's machine is lent for a few hours and the next session may start on another one
with an empty ``runs/``: a point still training when a session ends loses everything since
its start, and a point that needs more than one session's time (Ant's 20 seeds, say) never
finishes. The repository is the only thing that survives, so this puts the point's resume
state there (paths relative to the repository root, wherever it is run from):

    python benchmarks/campaign/inflight.py save      # end of a session: snapshot, then commit
    python benchmarks/campaign/inflight.py restore   # new machine (start.sh runs it first)
    python benchmarks/campaign/inflight.py list

``save`` packs every started, unfinished point of the given specs (default: the campaign's)
(its run directory: config.json, each checkpoint, metrics and ``system.json``, without
TensorBoard files, logs, locks or a failure record) into
``benchmarks/campaign/inflight/<out>/<point>.tar.xz`` with a manifest ``<point>.json`` (the
files' sizes and SHA-256, how far each metrics file got, the commit of the code that trains
the point: start.sh's work tree's HEAD, ``--tree`` to name another; the CPU, the time). It may run while the point trains: each file is read
through one open descriptor (a checkpoint replaced meanwhile is read whole, old or new)
and every checkpoint is checked as a complete zip archive (its CRCs; nothing is
unpickled). A group checkpointed at an earlier update than its metrics show is fine: a
resume drops the rows after its checkpoint. A snapshot that would hold less progress than
the one already there (a session that forgot to restore and started the point again) is
refused without ``--force``. A snapshot larger than ``--max-mb`` compressed (or whose files
exceed 8 times that before compression) is not written: a DDPG point's replay buffers and
checkpoints (~200 MB for 5 Hopper seeds at 300k steps) do not belong in git, so its points
must finish within a session. Snapshots of points that have since finished or been
archived are deleted.

``restore`` unpacks each snapshot into ``runs/`` where the point has no progress of its own
(no checkpoint, not finished, not archived), after checking every file's SHA-256, that the
snapshot is this point's (its directory, and its config.json against the point's resolved
config in its spec: the same setup and seeds; bookkeeping may differ, as for the archive),
and that the training code (``kspin/``) at this checkout's HEAD, which start.sh resumes it
with, is the code at the commit that saved it; a change stops the restore with the files changed, and ``--accept-code-change`` (after
checking that they leave the arithmetic alone, e.g. with the golden runs) lets it through.
It appends where the point came from to the run's ``provenance.json`` (which the archive
keeps). The sweep then resumes the point from its checkpoint (``train(resume=...)``). A
resume on another CPU does not continue the run bit for bit (float32 round-off differs)
and warns; ``system.json`` records each segment's CPU.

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
import subprocess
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
    FAILED,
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
PROVENANCE = "provenance.json"
SKIP_DIRS = {"tb"}
SKIP_FILES = {"sweep.lock", FAILED}
SKIP_SUFFIXES = (".log", ".tmp")
RAW_FACTOR = 8  # files this many times --max-mb are not even compressed
CODE = "kspin"  # the code whose change between save and restore stops a restore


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


def _progress(updates: dict[str, int | None]) -> int:
    """A snapshot's progress: the updates its metrics files reached, summed."""
    return sum(v for v in updates.values() if v is not None)


def _commit(tree: Path = ROOT) -> str | None:
    """HEAD of the git work tree ``tree`` (None outside one)."""
    try:
        return subprocess.run(["git", "-C", str(tree), "rev-parse", "HEAD"], check=True,
                              capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def default_tree() -> Path:
    """Where the campaign's code runs from: start.sh's work tree (``CAMPAIGN_TREE``, default
    ``../campaign``) if there is one, else this checkout."""
    tree = Path(os.environ.get("CAMPAIGN_TREE", ROOT.parent / "campaign"))
    return tree if _commit(tree) else ROOT


def _code_changes(saved: str | None) -> list[str] | None:
    """The files of ``kspin/`` that differ between commit ``saved`` and this checkout's HEAD,
    the code start.sh resumes the point with (None when that cannot be told: no commit
    recorded, or one this history lacks)."""
    if not saved:
        return None
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "diff", "--name-only", saved, "HEAD",
                              "--", CODE], check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return [ln for ln in out.splitlines() if ln.strip()]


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


def _read_manifest(path: Path) -> dict[str, Any]:
    try:
        m = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise invalid("manifest", str(path), f"a readable snapshot manifest ({exc})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise invalid("manifest", str(path), f"a snapshot manifest of format {FORMAT}")
    return m


def save_point(point: Point, store: Path, max_mb: float, force: bool = False,
               tree: Path = ROOT) -> str:
    """Snapshot one started, unfinished point (trained by the code in git work tree
    ``tree``); returns a line saying what was done."""
    files = _point_files(point.dir)
    raw = sum((point.dir / f).stat().st_size for f in files)
    if raw > RAW_FACTOR * max_mb * 2**20:  # a replay buffer: not worth compressing
        return (f"too large {point.name}: {raw / 2**20:.0f} MB of files > {RAW_FACTOR} x --max-mb "
                f"{max_mb:g}; not saved (its progress stays in runs/ only)")
    data = {str(f): _read_whole(point.dir / f) for f in files}
    for name, blob in data.items():
        if Path(name).name == CHECKPOINT:
            _check_checkpoint(name, blob)
    updates = {name: _last_update(blob) for name, blob in data.items()
               if Path(name).name == "metrics.csv"}
    tar_path, man_path = snapshot_paths(store, point)
    if man_path.exists() and not force:
        old = _read_manifest(man_path)
        if _progress(updates) < _progress(old["metrics_last_update"]):
            return (f"kept     {point.name}: the snapshot there is further on "
                    f"({old['metrics_last_update']} against {updates}); --force replaces it")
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
    manifest = {
        "format": FORMAT, "point": point.name, "dir": str(point.dir),
        "saved_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": _commit(tree), "cpu": _cpu(),
        "metrics_last_update": updates, "bytes_packed": len(packed),
        "files": {name: {"bytes": len(blob), "sha256": hashlib.sha256(blob).hexdigest()}
                  for name, blob in data.items()},
    }
    tar_path.parent.mkdir(parents=True, exist_ok=True)
    man_path.unlink(missing_ok=True)  # a tar without its manifest is an orphan, never used
    tmp = tar_path.with_name(tar_path.name + ".tmp")
    tmp.write_bytes(packed)
    os.replace(tmp, tar_path)
    atomic_write_json(man_path, manifest)
    return (f"saved    {point.name}: {mb:.1f} MB ({_shown(updates)}) -> "
            f"{tar_path.relative_to(store)}")


def _shown(updates: dict[str, int | None]) -> str:
    return ", ".join(f"{k} to update {v}" for k, v in sorted(updates.items()) if v is not None)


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


def save(specs: Iterable[Path], store: Path, max_mb: float, force: bool = False,
         tree: Path = ROOT) -> list[str]:
    """Snapshot every started, unfinished point; drop the snapshots of finished ones."""
    lines, points = [], _points(specs)
    for spec, point in points:
        status, _ = spec_point_status(spec, point)
        if status in ("done", "archived"):
            if _drop(store, point):
                lines.append(f"dropped  {point.name}: {status}, its snapshot is no longer needed")
            continue
        if status in ("interrupted", "running", "failed") and _has_progress(point.dir):
            lines.append(save_point(point, store, max_mb, force, tree))
    return lines + _orphans(points, store)


def _orphans(points: list[tuple[Spec, Point]], store: Path) -> list[str]:
    """Lines for the files in ``store`` that are not one whole snapshot of these points."""
    known = {p for _, point in points for p in snapshot_paths(store, point)}
    lines = []
    for f in sorted(store.rglob("*")) if store.is_dir() else []:
        if not f.is_file():
            continue
        if f not in known:
            lines.append(f"orphan   {f.relative_to(store)}: no point of these specs")
        elif f.suffix == ".json" and not f.with_suffix(".tar.xz").exists():
            lines.append(f"orphan   {f.relative_to(store)}: its .tar.xz is missing")
        elif f.name.endswith(".tar.xz") and not f.with_name(
                f.name[: -len(".tar.xz")] + ".json").exists():
            lines.append(f"orphan   {f.relative_to(store)}: its manifest is missing (a save "
                         "cut short); not used")
    return lines


def _unpack(tar_path: Path, manifest: dict[str, Any]) -> dict[str, bytes]:
    """The snapshot's files, each checked against its manifest entry."""
    try:
        with tarfile.open(tar_path, mode="r:xz") as tar:
            members = {m.name: m for m in tar.getmembers()}
            if set(members) != set(manifest["files"]):
                raise invalid(f"snapshot {tar_path.name}", sorted(members),
                              "the files its manifest lists")
            blobs = {}
            for name, m in members.items():
                if Path(name).is_absolute() or ".." in Path(name).parts:
                    raise invalid(f"snapshot {tar_path.name}", name, "paths inside the point")
                fh = tar.extractfile(m) if m.isfile() else None
                if fh is None:
                    raise invalid(f"snapshot {tar_path.name}", name, "regular files only")
                blobs[name] = fh.read()
    except (OSError, tarfile.TarError, EOFError) as exc:
        raise invalid(f"snapshot {tar_path.name}", str(tar_path),
                      f"a readable .tar.xz ({type(exc).__name__}: {exc})") from None
    for name, blob in blobs.items():
        if hashlib.sha256(blob).hexdigest() != manifest["files"][name]["sha256"]:
            raise invalid(f"snapshot {tar_path.name}", name, "a file matching its SHA-256")
    if CONFIG not in blobs:
        raise invalid(f"snapshot {tar_path.name}", sorted(blobs), f"a {CONFIG} among its files")
    return blobs


def restore_point(spec: Spec, point: Point, store: Path,
                  accept_code_change: bool = False) -> str:
    tar_path, man_path = snapshot_paths(store, point)
    manifest = _read_manifest(man_path)
    status, _ = spec_point_status(spec, point)
    if status in ("done", "archived"):
        return f"stale    {point.name}: {status}; snapshot not needed (save drops it)"
    if status == "running":
        return f"kept     {point.name}: running here"
    if _has_progress(point.dir):
        return f"kept     {point.name}: runs/ has its own checkpoint"
    if manifest.get("dir") != str(point.dir):
        raise invalid(f"snapshot {tar_path.name}", manifest.get("dir"),
                      f"the point's own directory {point.dir}")
    if not tar_path.is_file():
        raise invalid(f"snapshot of {point.name}", str(tar_path),
                      "the .tar.xz beside its manifest (commit both, or delete the manifest)")
    changed = _code_changes(manifest.get("commit"))
    if changed is None and not accept_code_change:
        raise invalid(f"snapshot of {point.name}", manifest.get("commit"),
                      f"a commit of this repository to compare {CODE}/ with "
                      "(or --accept-code-change)")
    if changed and not accept_code_change:
        raise invalid(f"snapshot of {point.name}", ", ".join(changed[:6]),
                      f"no change to {CODE}/ since {str(manifest['commit'])[:10]}, which saved "
                      "it: the point would continue on other code; check that the change "
                      "leaves its arithmetic alone (the golden runs), then --accept-code-change")
    blobs = _unpack(tar_path, manifest)
    try:
        got = json.loads(blobs[CONFIG])
    except json.JSONDecodeError as exc:
        raise invalid(f"snapshot {tar_path.name}", CONFIG, f"readable JSON ({exc})") from None
    diff = setup_differences(got, point)
    if diff:
        raise invalid(f"snapshot of {point.name}", spec.path,
                      f"a snapshot with the spec's setup and seeds; it differs in "
                      f"{', '.join(k for k, _, _ in diff[:4])} (delete the snapshot or "
                      "rename the point)")
    point.dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{point.dir.name}.", dir=point.dir.parent))
    try:
        for name, blob in blobs.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_bytes(blob)
        prov = json.loads(blobs[PROVENANCE]) if PROVENANCE in blobs else {}
        prov.setdefault("carried_across_machines", []).append({
            "saved_utc": manifest["saved_utc"], "saved_commit": manifest.get("commit"),
            "saved_cpu": manifest.get("cpu"), "metrics_last_update":
                manifest["metrics_last_update"],
            "restored_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "restored_commit": _commit(), "restored_cpu": _cpu(),
            "code_changed": changed})
        atomic_write_json(tmp / PROVENANCE, prov)
        if point_status(tmp)[0] != "interrupted":
            raise invalid(f"snapshot of {point.name}", point_status(tmp)[0],
                          "an unfinished run the sweep resumes (status 'interrupted')")
        if point.dir.exists():  # pending (only its sweep_point.json): replaced
            shutil.rmtree(point.dir)
        os.replace(tmp, point.dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return (f"restored {point.name}: saved {manifest['saved_utc']} on {manifest['cpu']} "
            f"({_shown(manifest['metrics_last_update'])}); the sweep resumes it from its "
            "checkpoints")


def restore(specs: Iterable[Path], store: Path, accept_code_change: bool = False) -> list[str]:
    lines, points = [], _points(specs)
    for spec, point in points:
        if snapshot_paths(store, point)[1].exists():
            lines.append(restore_point(spec, point, store, accept_code_change))
    return lines + _orphans(points, store)


def listing(specs: Iterable[Path], store: Path) -> list[str]:
    lines, points = [], _points(specs)
    for spec, point in points:
        man_path = snapshot_paths(store, point)[1]
        if man_path.exists():
            m = _read_manifest(man_path)
            status, _ = spec_point_status(spec, point)
            lines.append(f"{point.name}: saved {m['saved_utc']} at {str(m.get('commit'))[:10]}, "
                         f"{m['bytes_packed'] / 2**20:.1f} MB, {_shown(m['metrics_last_update'])}"
                         f"; here: {status}")
    return lines + _orphans(points, store)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("save", "restore", "list"))
    ap.add_argument("specs", nargs="*", type=Path,
                    help="sweep specs (default: every benchmarks/campaign/*.toml)")
    ap.add_argument("--store", type=Path, default=CAMPAIGN / "inflight",
                    help="where snapshots live (default: benchmarks/campaign/inflight)")
    ap.add_argument("--max-mb", type=float, default=25.0,
                    help="largest compressed snapshot saved, in MB (default 25; > 0)")
    ap.add_argument("--force", action="store_true",
                    help="save: replace a snapshot that is further on than the point here")
    ap.add_argument("--accept-code-change", action="store_true",
                    help="restore: even though kspin/ changed since the snapshot was saved")
    ap.add_argument("--tree", type=Path, default=None,
                    help="save: the git work tree whose code trains the points (default: "
                         "start.sh's, $CAMPAIGN_TREE or ../campaign, if it exists; else this "
                         "checkout)")
    args = ap.parse_args(argv)
    specs = [p.resolve() for p in (args.specs or default_specs())]
    store = args.store.resolve()
    tree = args.tree.resolve() if args.tree else default_tree()
    cwd = os.getcwd()
    os.chdir(ROOT)  # the specs' run directories are relative to the repository root
    try:
        if not args.max_mb > 0:
            raise invalid("--max-mb", args.max_mb, "> 0")
        if args.action == "save":
            lines = save(specs, store, args.max_mb, args.force, tree)
        elif args.action == "restore":
            lines = restore(specs, store, args.accept_code_change)
        else:
            lines = listing(specs, store)
        for line in lines:
            print(line)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        os.chdir(cwd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
