"""Move an unfinished sweep to another machine: ``--pack`` writes every started point of a
spec into one archive, ``--unpack`` puts it into the same spec's ``out`` elsewhere, and the
sweep, started there, resumes each interrupted point from its checkpoint::

    python -m kspin.deep.sweep SPEC.toml --pack sweep.tar.xz       # machine A, sweep stopped
    python -m kspin.deep.sweep SPEC.toml --unpack sweep.tar.xz     # machine B
    python -m kspin.deep.sweep SPEC.toml                           # B resumes the points

**What is packed.** Every point of the spec that has a run directory with progress: finished
(``done``, unless the spec's archive holds its copy), interrupted and failed points, each with every file of its directory (config,
checkpoints, metrics, ``system.json``, TensorBoard files, seed groups, a DDPG point's replay
files, the final policy and ``eval.json`` of a finished one), except its ``sweep.lock`` and
temporary files. Pending points have nothing to move and archived ones are in the repository
already. The archive's first member, ``sweep_pack.json``, lists each point's status and each
file's size and SHA-256, with the machine, software stack and kspin commit that packed it
(``system``: :func:`kspin.deep.system.system_info`).

**Locks.** ``--pack`` takes the ``sweep.lock`` of every point it packs before reading any
file and holds them until the archive is written: a point that a sweep is running (its lock
held by a live process) is refused by name, so stop that sweep first (a point killed while
it trains resumes from its last checkpoint), and no sweep can start a point while it is
being packed. ``--unpack`` holds the locks of the points it writes in the same way.

**Unpacking is checked before anything is written.** The archive must be a pack of this
spec's points (each name a point of the spec, each config the point's setup and seeds, as
for the archive); every member a regular file listed in the manifest, with its size and
SHA-256 (a link, a device, a path leaving the point's directory or an unlisted file is
refused); the stack (machine type, torch, numpy, MuJoCo, Gymnasium) the one that packed it,
since a resume under other versions does not continue the same computation
(``accept_stack_change`` / ``--accept-stack-change`` unpacks it anyway; each resumed segment
is recorded in the run's ``system.json``). Another CPU model only gets a note: the resume
warns that it does not continue bit for bit. A point with progress of its own at the
destination is refused unless ``replace`` / ``--replace``, which discards it. Files are staged
under ``<out>/.unpack/`` and moved into place with ``config.json`` and ``eval.json`` last,
so that a point whose unpack was cut short is not taken for a started or finished one; run
the unpack again with ``--replace`` after such a crash. Nothing in the archive is executed or
unpickled here; the sweep then reads checkpoints with ``weights_only=True``.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import lzma
import os
import shutil
import stat
import tarfile
import time
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import IO, Any

from kspin.deep.checkpoint import CHECKPOINT, CONFIG, EVAL
from kspin.deep.sweep_spec import (
    LOCK,
    POINT,
    Point,
    Spec,
    archived_dir,
    differences_text,
    held_lock,
    setup_differences,
    spec_point_status,
    write_index,
)
from kspin.deep.system import system_info
from kspin.validation import invalid

PACK_FORMAT = 1
MANIFEST = "sweep_pack.json"
STACK_KEYS = ("machine", "torch", "numpy", "mujoco", "gymnasium")
"""The software a resume must share with the run it continues (the CPU model aside)."""
_MODES = {".tar.xz": "xz", ".txz": "xz", ".tar.gz": "gz", ".tgz": "gz", ".tar": ""}
_CHUNK = 1 << 20


def _mode(path: Path) -> str:
    for suffix, mode in _MODES.items():
        if path.name.endswith(suffix):
            return mode
    raise invalid("pack", str(path), f"a file name ending in one of {sorted(_MODES)}")


def _point_files(point_dir: Path) -> list[str]:
    """The files of a point's directory that move with it (``/``-separated, sorted): every
    regular file but its lock and temporary files; a link or special file is refused."""
    out = []
    for dirpath, dirnames, filenames in os.walk(point_dir):
        dirnames.sort()
        for name in [*dirnames, *filenames]:
            path = Path(dirpath) / name
            mode = os.lstat(path).st_mode
            if stat.S_ISDIR(mode):
                continue
            if not stat.S_ISREG(mode):
                raise invalid("pack", str(path), "a point directory of regular files and "
                              "folders (a link or special file is not moved; remove it)")
            rel = path.relative_to(point_dir).as_posix()
            if rel != LOCK and not name.endswith(".tmp"):
                out.append(rel)
    return sorted(out)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _check_zip(path: Path) -> None:
    """A torch checkpoint is a zip archive; a torn one (its writer killed part-way, on a
    filesystem without atomic rename) fails its CRC check."""
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except zipfile.BadZipFile as exc:
        raise invalid("pack", str(path), f"a complete checkpoint ({exc})") from None
    if bad is not None:
        raise invalid("pack", str(path), f"a complete checkpoint (member {bad} fails its CRC)")


def _to_move(spec: Spec) -> list[tuple[Point, str]]:
    """The spec's points that have progress in their directories, with their status; a
    finished point whose copy is in the spec's archive is left out (the archive carries it,
    and counts as finished on the other machine)."""
    out = []
    for p in spec.points:
        status, _ = spec_point_status(spec, p)
        if status in ("pending", "archived") or not p.dir.is_dir():
            continue
        if status == "done" and archived_dir(spec, p) is not None:
            continue
        out.append((p, status))
    return out


def pack(spec: Spec, dest: str | os.PathLike[str], max_mb: float | None = None) -> list[str]:
    """Write every started point of ``spec`` into the archive ``dest`` (``.tar.xz``,
    ``.tar.gz`` or ``.tar``), holding each point's lock; returns one line per point.

    ``max_mb``: refuse (and write nothing) when the archive would be larger, e.g. to keep
    replay files out of a repository. The archive is written atomically.
    """
    dest = Path(dest)
    mode = _mode(dest)
    if max_mb is not None and (isinstance(max_mb, bool) or not max_mb > 0):
        raise invalid("max-mb", max_mb, "a size in MB > 0, or None")
    points = _to_move(spec)
    if not points:
        raise invalid("pack", str(spec.path), "a spec with a started point to move (every "
                      "point is pending or archived: there is nothing to pack)")
    lines = []
    with ExitStack() as locks:
        for p, _ in points:
            if not locks.enter_context(held_lock(p.dir)):
                raise invalid(f"point {p.name}", str(p.dir), "a point no sweep is running: "
                              "stop its sweep first (a point killed while it trains resumes "
                              "from its last checkpoint)")
        manifest: dict[str, Any] = {
            "format": PACK_FORMAT, "spec": str(spec.path), "out": str(spec.out),
            "packed_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "system": system_info(), "points": {}}
        for p, status in points:
            status, _ = spec_point_status(spec, p, lock=False)  # under the lock: final
            files = _point_files(p.dir)
            for rel in files:
                if Path(rel).name == CHECKPOINT:
                    _check_zip(p.dir / rel)
            manifest["points"][p.name] = {
                "status": status,
                "files": {rel: {"bytes": (p.dir / rel).stat().st_size,
                                "sha256": _sha256(p.dir / rel)} for rel in files}}
            size = sum(f["bytes"] for f in manifest["points"][p.name]["files"].values())
            lines.append(f"packed   {p.name} ({status}, {len(files)} files, "
                         f"{size / 2**20:.1f} MB)")
        tmp = dest.with_name(dest.name + ".tmp")
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            _write_tar(tmp, mode, manifest, {p.name: p.dir for p, _ in points})
            mb = tmp.stat().st_size / 2**20
            if max_mb is not None and mb > max_mb:
                raise invalid("max-mb", max_mb, f"at least {mb:.1f} (the archive's size); "
                              "nothing written")
            os.replace(tmp, dest)
        finally:
            tmp.unlink(missing_ok=True)
    return [*lines, f"wrote    {dest} ({mb:.1f} MB, {len(points)} points)"]


def _write_tar(path: Path, mode: str, manifest: dict[str, Any], dirs: dict[str, Path]) -> None:
    blob = json.dumps(manifest, indent=1, sort_keys=True).encode()
    now = int(time.time())
    kwargs: dict[str, Any] = {"preset": 6} if mode == "xz" else {}
    with tarfile.open(path, f"w:{mode}" if mode else "w", **kwargs) as tar:
        info = tarfile.TarInfo(MANIFEST)
        info.size, info.mtime, info.mode = len(blob), now, 0o644
        tar.addfile(info, io.BytesIO(blob))
        for name, entry in manifest["points"].items():
            for rel, meta in entry["files"].items():
                info = tarfile.TarInfo(f"{name}/{rel}")
                info.size, info.mtime, info.mode = meta["bytes"], now, 0o644
                with open(dirs[name] / rel, "rb") as fh:
                    tar.addfile(info, fh)
    with open(path, "rb+") as fh:  # on the disk before it replaces an older pack
        os.fsync(fh.fileno())


# ------------------------------------------------------------------------------ unpack
def _read_manifest(tar: tarfile.TarFile, source: Path) -> dict[str, Any]:
    first = tar.next()
    if first is None or first.name != MANIFEST or not first.isreg():
        raise invalid("unpack", str(source), f"a sweep pack whose first member is {MANIFEST} "
                      "(written by --pack)")
    try:
        m = json.loads(_extract(tar, first).read())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise invalid("unpack", str(source), f"a readable {MANIFEST} ({exc})") from None
    if not isinstance(m, dict) or m.get("format") != PACK_FORMAT or not isinstance(
            m.get("points"), dict) or not isinstance(m.get("system"), dict):
        raise invalid("unpack", str(source), f"a sweep pack of format {PACK_FORMAT}")
    for name, entry in m["points"].items():
        files = entry.get("files") if isinstance(entry, dict) else None
        if not isinstance(files, dict) or not all(
                isinstance(f, dict) and isinstance(f.get("bytes"), int)
                and isinstance(f.get("sha256"), str) for f in files.values()):
            raise invalid("unpack", str(source), f"a {MANIFEST} listing each file of point "
                          f"{name!r} with its bytes and sha256")
    return m


def _extract(tar: tarfile.TarFile, member: tarfile.TarInfo) -> IO[bytes]:
    fh = tar.extractfile(member)
    assert fh is not None  # a regular member always has a file object
    return fh


def stack_differences(packed: dict[str, Any], here: dict[str, Any]) -> list[str]:
    """``"key: packed -> here"`` for each :data:`STACK_KEYS` entry that differs."""
    return [f"{k}: {packed.get(k)} -> {here.get(k)}" for k in STACK_KEYS
            if packed.get(k) != here.get(k)]


def _safe_rel(name: str) -> tuple[str, str] | None:
    """(point, path inside it) of a member name that stays inside one point's directory and
    is not the point's lock (held by this unpack; a pack never carries it)."""
    parts = name.split("/")
    if name.startswith("/") or len(parts) < 2 or any(x in ("", ".", "..") for x in parts):
        return None
    if parts[1:] == [LOCK]:
        return None
    return parts[0], "/".join(parts[1:])


def _has_own_progress(point_dir: Path) -> bool:
    return point_dir.is_dir() and any(e.name not in (LOCK, POINT) for e in point_dir.iterdir())


def unpack(spec: Spec, source: str | os.PathLike[str], replace: bool = False,
           accept_stack_change: bool = False) -> list[str]:
    """Put the points packed in ``source`` (by :func:`pack`) into ``spec``'s ``out``, checked
    first as the module docstring says; returns one line per point (and notes)."""
    source = Path(source)
    if not source.is_file():
        raise invalid("unpack", str(source), "a sweep pack file that exists")
    by_name = {p.name: p for p in spec.points}
    lines: list[str] = []
    try:
        tar = tarfile.open(source, "r:*")
    except (tarfile.TarError, OSError) as exc:
        raise invalid("unpack", str(source), f"a sweep pack written by --pack ({exc})") from None
    staging = spec.out / ".unpack"
    with tar, ExitStack() as locks:
        with _read_errors(source):
            m = _read_manifest(tar, source)
        foreign = sorted(set(m["points"]) - set(by_name))
        if foreign:
            raise invalid("unpack", str(source), f"a pack of {spec.path}'s points; "
                          f"{foreign[0]!r} is not one of them ({sorted(by_name)})")
        here = system_info()
        diff = stack_differences(m["system"], here)
        if diff and not accept_stack_change:
            raise invalid("unpack", str(source), "a pack made under this machine's software "
                          f"stack; it differs in {'; '.join(diff)} (a resume would not "
                          "continue the same computation; --accept-stack-change unpacks it "
                          "anyway)")
        lines += [f"note     the stack differs: {d}" for d in diff]
        if m["system"].get("cpu") != here.get("cpu"):
            lines.append(f"note     packed on {m['system'].get('cpu')!r}, here "
                         f"{here.get('cpu')!r}: a resumed run warns that it does not "
                         "continue bit for bit")
        # the packing code: system.json's "kspin" entry (packs written before it: "code")
        theirs = (m["system"].get("kspin") or m.get("code") or {}).get("commit")
        ours = here["kspin"]["commit"]
        if theirs and ours and theirs != ours:
            lines.append(f"note     packed by kspin at commit {theirs[:12]}, resumed by "
                         f"{ours[:12]}")
        for name in m["points"]:
            p = by_name[name]
            p.dir.mkdir(parents=True, exist_ok=True)
            if not locks.enter_context(held_lock(p.dir)):
                raise invalid(f"point {name}", str(p.dir), "a point no sweep is running here "
                              "(stop that sweep first)")
            if _has_own_progress(p.dir) and not replace:
                raise invalid(f"point {name}", str(p.dir), "a point with no progress of its "
                              "own here (--replace discards it in favour of the pack's)")
        shutil.rmtree(staging, ignore_errors=True)  # what a crashed unpack left
        try:
            with _read_errors(source):
                _stage(tar, m, staging, source)
            for name in m["points"]:
                _check_config(staging / name, by_name[name], source)
            for name, entry in m["points"].items():
                _install(staging / name, by_name[name].dir)
                lines.append(f"unpacked {name} ({entry.get('status')}, "
                             f"{len(entry['files'])} files)")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    write_index(spec)
    return lines


@contextmanager
def _read_errors(source: Path) -> Iterator[None]:
    """A pack cut off or damaged inside its compression (an ``EOFError``, a tar, xz, gzip or
    zlib error while reading it) as a ``ValueError`` naming the file."""
    try:
        yield
    except (EOFError, tarfile.TarError, lzma.LZMAError, zlib.error, gzip.BadGzipFile) as exc:
        raise invalid("unpack", str(source), "a complete sweep pack written by --pack (this "
                      f"one is cut off or damaged: {type(exc).__name__}: {exc})") from None


def _stage(tar: tarfile.TarFile, m: dict[str, Any], staging: Path, source: Path) -> None:
    """Every member into ``staging/<point>/<path>``, each checked against the manifest."""
    seen: set[tuple[str, str]] = set()
    for member in _members(tar):
        where = _safe_rel(member.name)
        listed = where is not None and where[1] in m["points"].get(where[0], {}).get("files", {})
        if not member.isreg() or not listed or where in seen:
            kind = "a regular file" if member.isreg() else "not a regular file"
            raise invalid("unpack", str(source), "members that are the manifest's files, each "
                          f"once; {member.name!r} ({kind}) is not")
        assert where is not None
        seen.add(where)
        meta = m["points"][where[0]]["files"][where[1]]
        target = staging / where[0] / where[1]
        target.parent.mkdir(parents=True, exist_ok=True)
        h, size = hashlib.sha256(), 0
        with _extract(tar, member) as src, open(target, "wb") as out:
            while chunk := src.read(_CHUNK):
                h.update(chunk)
                size += len(chunk)
                out.write(chunk)
            out.flush()
            os.fsync(out.fileno())
        if size != meta["bytes"] or h.hexdigest() != meta["sha256"]:
            raise invalid("unpack", str(source), f"files matching the manifest; {member.name} "
                          f"has {size} bytes and another SHA-256 than listed (a damaged pack)")
    missing = [f"{n}/{r}" for n, e in m["points"].items() for r in e["files"]
               if (n, r) not in seen]
    if missing:
        raise invalid("unpack", str(source), f"every file the manifest lists; missing "
                      f"{missing[0]} (and {len(missing) - 1} more)")


def _members(tar: tarfile.TarFile) -> Iterator[tarfile.TarInfo]:
    while (member := tar.next()) is not None:
        yield member


def _check_config(staged: Path, point: Point, source: Path) -> None:
    """The staged point's config.json (where it has one) has the point's setup and seeds."""
    if not (staged / CONFIG).is_file():
        return
    try:
        got = json.loads((staged / CONFIG).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise invalid("unpack", str(source), f"a readable {point.name}/{CONFIG} ({exc})") from None
    diff = setup_differences(got, point)
    if diff:
        raise invalid("unpack", str(source), f"point {point.name} with the spec's setup and "
                      f"seeds; it differs in {differences_text(diff)}")


def _install(staged: Path, point_dir: Path) -> None:
    """Move a staged point into its directory (emptied but for its lock), ``config.json``
    and ``eval.json`` last."""
    for entry in point_dir.iterdir():
        if entry.name != LOCK:
            shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()
    last = [n for n in (CONFIG, EVAL) if (staged / n).exists()]
    for entry in sorted(staged.iterdir()):
        if entry.name not in last:
            os.replace(entry, point_dir / entry.name)
    for name in last:
        os.replace(staged / name, point_dir / name)
