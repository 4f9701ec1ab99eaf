"""Where a run computed: the CPU and the versions of the libraries that decide its numbers.

A run is reproducible bit for bit only on one CPU and software stack (the same seed gives
the same result on the same machine). Every process that trains a run directory, from its
start or from ``--resume``, appends one entry to the directory's ``system.json`` (a JSON
list; :func:`record_system`), so a run that resumed under other library versions says so,
and a resume that changes them warns (:func:`train <kspin.deep.run.train>`).
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from kspin import __version__
from kspin.deep.checkpoint import atomic_write_text

SYSTEM = "system.json"
FINGERPRINT_KEYS = ("machine", "cpu_flags_sha256", "torch", "numpy", "mujoco")
"""The fields that decide floating-point results (``tests/deep/data/fingerprint.json``)."""


def _cpu() -> tuple[str, str]:
    """The CPU's model name and the SHA-256 of its sorted feature flags (``/proc/cpuinfo``;
    empty strings where there is none)."""
    model, flags = "", ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key = line.split(":", 1)[0].strip()
                if key == "model name" and not model:
                    model = line.split(":", 1)[1].strip()
                elif key == "flags" and not flags:
                    flags = " ".join(sorted(line.split(":", 1)[1].split()))
    except OSError:
        pass
    return model or platform.processor(), hashlib.sha256(flags.encode()).hexdigest()


def fingerprint(cpu_flags_sha256: str | None = None) -> dict[str, str]:
    """:data:`FINGERPRINT_KEYS`: the machine, its CPU flags, torch, numpy and MuJoCo
    (``cpu_flags_sha256``: the flags' hash when the caller has read it already)."""
    import mujoco
    import numpy
    import torch

    return {"machine": platform.machine(),
            "cpu_flags_sha256": cpu_flags_sha256 if cpu_flags_sha256 is not None else _cpu()[1],
            "torch": torch.__version__, "numpy": numpy.__version__,
            "mujoco": mujoco.__version__}


def system_info() -> dict[str, Any]:
    """:func:`fingerprint` plus the CPU model, Python, Gymnasium, the OS, the UTC time and
    kspin's version and code commit (``kspin``: :func:`code_version`)."""
    import gymnasium

    model, flags = _cpu()
    return {**fingerprint(flags), "cpu": model, "python": sys.version.split()[0],
            "gymnasium": gymnasium.__version__, "platform": platform.platform(),
            "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "kspin": code_version()}


def code_version() -> dict[str, Any]:
    """kspin's version and, where it runs from a git checkout, the commit and whether
    ``kspin/`` has changes not committed (``None`` where that cannot be told)."""
    root = Path(__file__).resolve().parents[2]
    out: dict[str, Any] = {"version": __version__, "commit": None, "modified": None}

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], check=True, text=True,
                              capture_output=True, timeout=30).stdout.strip()
    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return out  # an installed copy inside some other repository
        out["commit"] = git("rev-parse", "HEAD")
        out["modified"] = bool(git("status", "--porcelain", "--", "kspin"))
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def read_system(run_dir: str | Path) -> list[dict[str, Any]]:
    """The entries of ``run_dir/system.json``, oldest first (``[]`` when there is none, as
    in runs made before it was written)."""
    path = Path(run_dir) / SYSTEM
    if not path.is_file():
        return []
    try:
        entries = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"run_dir: {path} is not JSON ({type(exc).__name__}: {exc}); "
                         "accepted: the system.json a run writes") from None
    if not isinstance(entries, list):
        raise ValueError(f"run_dir: {path} is not a JSON list; accepted: the system.json a "
                         "run writes")
    return entries


def record_system(run_dir: str | Path, global_step: int | None, new: bool = False) -> list[str]:
    """Append this process's :func:`system_info` to ``run_dir/system.json`` (atomically),
    with the ``global_step`` (env steps per seed) it starts from (``None`` for the parent
    directory of a seed-grouped run, whose groups record their own); ``new``: a new run,
    whose file starts with this entry (whatever an earlier failed start left).

    Returns:
        The :data:`FINGERPRINT_KEYS` whose value differs from the previous entry's, as
        ``"key: old -> new"`` (empty for a new run or an unchanged stack).
    """
    entries = [] if new else read_system(run_dir)
    info = {"global_step": None if global_step is None else int(global_step), **system_info()}
    changed = []
    if entries:
        last = entries[-1]
        changed = [f"{k}: {last.get(k)} -> {info[k]}" for k in FINGERPRINT_KEYS
                   if last.get(k) != info[k]]
    atomic_write_text(Path(run_dir) / SYSTEM, json.dumps([*entries, info], indent=1) + "\n")
    return changed
