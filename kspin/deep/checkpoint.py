"""Atomic file writes and checkpoint load/save.

A file is written to a temporary file of its own in the same directory
(``<name>.<pid>.<random>.tmp``, so two processes writing one file never share it), flushed,
``fsync``-ed and moved over the target with ``os.replace`` (atomic on POSIX), then the
directory is ``fsync``-ed so that the rename survives a power loss: a SIGKILL at any moment
leaves either the previous or the new complete file, never a torn one.
"""

from __future__ import annotations

import errno
import io
import json
import os
import pickle
import secrets
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kspin.deep.envs import env_attrs_state, mjdata_state

try:  # numpy >= 2
    from numpy._core import multiarray as np_multiarray
except ImportError:  # numpy 1.x
    from numpy.core import multiarray as np_multiarray  # type: ignore[no-redef]

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"
CONFIG = "config.json"
METRICS = "metrics.csv"
EVAL = "eval.json"
CHECKPOINT_FORMAT = 3
"""3: env states as arrays and plain values (2, before 2026-12-21: pickles; :func:`upgrade`
converts)."""
GROUPS_DIR = "groups"
"""Where a run trained in seed groups keeps one run directory per group (kspin.deep.seed_groups)."""


class DiskFullError(OSError):
    """No space left on the device (``errno.ENOSPC``) or the disk quota used up
    (``errno.EDQUOT``) while writing a file; the file's previous version, if any, is
    intact."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically. A full disk is a :class:`DiskFullError` naming
    the path and the bytes needed and free; the temporary file is removed and the previous
    ``path`` (a checkpoint, say) left as it was."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            free = shutil.disk_usage(path.parent).free
            raise DiskFullError(exc.errno, f"no space left on the device of {path} while "
                                f"writing it ({len(data)} bytes, {free} free); its previous "
                                "version is intact: free space, then resume") from None
        raise
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    """``fsync`` a directory (its entries: a rename into it), where the OS allows it."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_torch_save(path: Path, obj: Any) -> None:
    """``torch.save`` into memory, then :func:`atomic_write_bytes` (so that a full disk is
    reported as such, not as torch's "unexpected pos" from a half-written zip)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


_DATA_DTYPES = sorted({type(np.dtype(c)) for c in "?bhilqBHILQefdgFDGSUV"}, key=str)
"""The classes of numpy's non-object dtypes (bools, ints, floats, complex, bytes, str,
void): the items of an array of these are data."""

DATA_GLOBALS: list[Any] = [np.ndarray, np.dtype, np_multiarray._reconstruct,
                           np_multiarray.scalar, bytes, *_DATA_DTYPES]
"""What ``torch.load(weights_only=True)`` may build besides tensors and plain values: numpy
arrays, dtypes and scalars (an array's items are built by the same restricted unpickler;
``bytes`` carries the data of some arrays).
No other class or function, so a planted pickle (``__reduce__``) is refused, not run."""


def load_data_file(path: Path, what: str, accepted: str) -> Any:
    """``torch.load(path, weights_only=True)`` allowing numpy arrays (:data:`DATA_GLOBALS`)
    and nothing else that runs code; anything else (a planted pickle, a damaged or
    truncated file) is a ``ValueError`` ``"<what>: <path> ...; accepted: <accepted>"``."""
    try:
        with torch.serialization.safe_globals(DATA_GLOBALS):
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError for a forbidden global, zip errors, EOFError
        lines = str(exc).splitlines()
        first = lines[0] if lines else ""
        if isinstance(exc, pickle.UnpicklingError):
            first = next((ln.strip() for ln in lines if "Unsupported global" in ln
                          or "but got" in ln or "Unsupported operand" in ln),
                         "a forbidden object")
            why = "it holds objects other than tensors, arrays and plain values"
        else:
            why = "it is not a complete torch file"
        raise ValueError(f"{what}: {path} was refused: {why} ({type(exc).__name__}: "
                         f"{first[:300]}); accepted: {accepted}") from None


LEGACY_ENV_STATE = ("mjdata", "dict")
"""Keys of a format-2 checkpoint's env state: pickles of ``MjData`` / an env's ``__dict__``."""


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """The latest checkpoint of ``run_dir`` (a dict; see ``kspin.deep.run.Run.state_dict``),
    read as data (:func:`load_data_file`: tensors, arrays, plain values; never unpickling
    code). A checkpoint written before the env state was stored as arrays (format 2) is
    refused with the command that converts it (``python -m kspin.deep.checkpoint upgrade``).
    """
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        raise ValueError(f"resume: {run_dir} has no {CHECKPOINT}; accepted: a run directory "
                         "with at least one checkpoint")
    state = load_data_file(path, "checkpoint", "a checkpoint.pt that kspin wrote (tensors, "
                           "arrays and plain values only, read with weights_only=True)")
    if not isinstance(state, dict):
        raise ValueError(f"checkpoint: {path} holds a {type(state).__name__}; accepted: the "
                         "dict of a kspin checkpoint")
    envs = state.get("envs", {}).get("envs", []) if isinstance(state.get("envs"), dict) else []
    if any(isinstance(e, dict) and any(k in e for k in LEGACY_ENV_STATE) for e in envs):
        raise ValueError(
            f"checkpoint: {path} stores the simulator state as a pickle (written by kspin "
            "before checkpoint format 3), which kspin no longer unpickles; accepted: a format-3 "
            "checkpoint. If you wrote it yourself, convert it (this unpickles it once) and "
            f"resume: python -m kspin.deep.checkpoint upgrade {run_dir} --trust-pickles")
    return state


def load_policy_file(path: Path) -> dict[str, Any]:
    """A ``policy.pt`` read as data (:func:`load_data_file`).

    A policy file is what users share: it may hold tensors, numbers, strings and plain
    containers only, so a crafted file cannot run code on the reader's machine; anything
    else is refused with a ``ValueError`` naming the file.
    """
    return load_data_file(path, "policy", "a policy.pt holding tensors, numbers and plain "
                          "containers only (loaded with weights_only=True)")


def upgrade(run_dir: Path) -> list[Path]:
    """Convert the format-2 checkpoints of ``run_dir`` (and of its seed groups) to format 3:
    each env's pickled state becomes arrays and data (:func:`kspin.deep.envs.mjdata_state`,
    :func:`kspin.deep.envs.env_attrs_state`). **Unpickles the files**: only for checkpoints
    you wrote. Written atomically; returns the files converted."""
    done = []
    for path in [Path(run_dir) / CHECKPOINT, *sorted(Path(run_dir).glob(f"{GROUPS_DIR}/*/{CHECKPOINT}"))]:
        if not path.is_file():
            continue
        state = torch.load(path, map_location="cpu", weights_only=False)  # trusted by the caller
        changed = False
        for st in state["envs"]["envs"]:
            if "mjdata" in st:
                st["mujoco"] = mjdata_state(pickle.loads(st.pop("mjdata")))
                changed = True
            elif "dict" in st:
                st["attrs"] = env_attrs_state(pickle.loads(st.pop("dict")), "the env")
                changed = True
        if changed:
            state["format"] = CHECKPOINT_FORMAT
            atomic_torch_save(path, state)
            done.append(path)
    return done


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m kspin.deep.checkpoint",
                                description="Convert checkpoints written before format 3.")
    sub = p.add_subparsers(dest="cmd", required=True)
    u = sub.add_parser("upgrade", help="format-2 checkpoints of a run (and its seed groups) "
                       "to format 3; unpickles them: only for files you wrote")
    u.add_argument("run_dir", type=Path)
    u.add_argument("--trust-pickles", action="store_true",
                   help="required: you wrote these checkpoints (unpickling one can run code)")
    a = p.parse_args(argv)
    if not a.trust_pickles:
        p.error("--trust-pickles: not given, accepted: the flag, saying that you wrote these "
                "checkpoints (unpickling a file can run code)")
    for path in upgrade(a.run_dir):
        print(f"upgraded {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
