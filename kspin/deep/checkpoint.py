"""Atomic file writes and checkpoint load/save.

A file is written to ``<name>.tmp`` in the same directory, flushed, ``fsync``-ed and moved
over the target with ``os.replace`` (atomic on POSIX), so a SIGKILL at any moment leaves
either the previous or the new complete file, never a torn one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"
CONFIG = "config.json"
METRICS = "metrics.csv"
EVAL = "eval.json"
GROUPS_DIR = "groups"
"""Where a run trained in seed groups keeps one run directory per group (kspin.deep.seed_groups)."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_torch_save(path: Path, obj: Any) -> None:
    """``torch.save`` through a temporary file and ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """The latest checkpoint of ``run_dir`` (a dict; see ``kspin.deep.run.Run.state_dict``).

    A checkpoint pickles env state (``mujoco.MjData``, numpy generator states), so it is
    read with ``weights_only=False``: trusted files only. Only ``--resume`` reads it.
    """
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        raise ValueError(f"resume: {run_dir} has no {CHECKPOINT}; accepted: a run directory "
                         "with at least one checkpoint")
    return torch.load(path, map_location="cpu", weights_only=False)


def load_policy_file(path: Path) -> dict[str, Any]:
    """A ``policy.pt`` read with ``torch.load(weights_only=True)``.

    A policy file is what users share: it may hold tensors, numbers, strings and plain
    containers only, so a crafted file cannot run code on the reader's machine; anything
    else is refused with a ``ValueError`` naming the file.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle.UnpicklingError for forbidden globals, EOFError, ...
        raise ValueError(
            f"policy: {path} is not a plain policy file ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); accepted: a policy.pt holding "
            "tensors, numbers and plain containers only (loaded with weights_only=True)"
        ) from None
