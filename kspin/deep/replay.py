"""Replay buffer D1 (Alg. 2 line 8) of ``S`` seeds: one preallocated array per field, seed on
axis 0, kept on disk in the run directory and checkpointed without rewriting it.

All seeds step in lockstep, so they write their transitions to the same slot ``ptr`` of
their own row (a ring of ``capacity`` slots: the oldest transition is overwritten first).
Fields (float32): ``obs [S, C, obs_dim]``, ``act [S, C, act_dim]`` (the action the env
executed, clipped to its bounds), ``rew [S, C]``, ``next_obs [S, C, obs_dim]`` (the real next
observation, also at an episode's end), ``term [S, C]`` (1.0 where the episode terminated;
a time-limit truncation is not a termination: its target bootstraps).

**Storage.** With a ``directory`` the arrays are ``numpy`` memory maps
(``<directory>/<field>.npy``): the OS page cache holds them, nothing is rewritten at a
checkpoint. A checkpoint (:meth:`state_dict`) records ``ptr`` and ``size`` and a *pre-image*:
a copy of the filled slots that the next ``upcoming_writes`` steps will overwrite (at most
one checkpoint interval of transitions per seed, not the buffer). A run killed after the
checkpoint may have overwritten those slots on disk; :meth:`load_state_dict` puts the
pre-image back, so the buffer is exactly as it was at the checkpoint. Slots written after
the checkpoint that were empty then are beyond ``size`` and are never read before the
resumed run writes them again. :meth:`flush` (called before every checkpoint) makes the
arrays durable up to the checkpoint.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Any

import numpy as np

FIELDS = ("obs", "act", "rew", "next_obs", "term")


def replay_nbytes(n_seeds: int, capacity: int, obs_dim: int, act_dim: int) -> int:
    """Bytes of the arrays of :class:`ReplayBuffer` (float32)."""
    return 4 * n_seeds * capacity * (2 * obs_dim + act_dim + 2)


class ReplayBuffer:
    """``S`` transition buffers of ``capacity`` slots each, written in lockstep.

    Args:
        n_seeds: ``S``.
        capacity: slots per seed.
        obs_dim: observation size.
        act_dim: action size.
        directory: where the arrays live as memory maps (created if missing; existing files
            of the right shape are opened, not cleared: :meth:`load_state_dict` or ``size =
            0`` decides what is valid); ``None`` keeps them in memory.
    """

    def __init__(self, n_seeds: int, capacity: int, obs_dim: int, act_dim: int,
                 directory: Path | None = None) -> None:
        self.n_seeds = n_seeds
        self.capacity = capacity
        shapes = {"obs": (obs_dim,), "act": (act_dim,), "rew": (), "next_obs": (obs_dim,),
                  "term": ()}
        self.arrays: dict[str, np.ndarray] = {}
        self.created: list[str] = []  # files made new here (missing, unreadable, other shape)
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)
        for name in FIELDS:
            shape = (n_seeds, capacity, *shapes[name])
            if directory is None:
                self.arrays[name] = np.zeros(shape, dtype=np.float32)
                continue
            path = directory / f"{name}.npy"
            arr = None
            if path.exists():
                _refuse_truncated(path)
                try:
                    arr = np.lib.format.open_memmap(path, mode="r+")
                except ValueError:
                    arr = None
                if arr is not None and (arr.shape != shape or arr.dtype != np.float32):
                    arr = None
            if arr is None:
                arr = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=shape)
                _reserve(path)
                self.created.append(str(path))
            self.arrays[name] = arr
        self.ptr = 0
        self.size = 0

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray,
            term: np.ndarray) -> int:
        """Store one transition per seed (``obs [S, d]``, ``act [S, a]``, ``rew [S]``,
        ``next_obs [S, d]``, ``term [S]``); returns the slot written."""
        slot = self.ptr
        a = self.arrays
        a["obs"][:, slot] = obs
        a["act"][:, slot] = act
        a["rew"][:, slot] = rew
        a["next_obs"][:, slot] = next_obs
        a["term"][:, slot] = term
        self.ptr = (slot + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return slot

    def sample_indices(self, rngs: list[np.random.Generator], batch: int) -> np.ndarray:
        """``[S, batch]`` uniform slots (with replacement) of the filled part, each seed from
        its own generator."""
        return np.stack([rng.integers(0, self.size, size=batch) for rng in rngs])

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The transitions at ``idx [S, B]``: each field ``[S, B, ...]``."""
        s_idx = np.arange(self.n_seeds)[:, None]
        return {name: np.asarray(arr[s_idx, idx]) for name, arr in self.arrays.items()}

    def flush(self) -> None:
        """Write memory-mapped arrays to disk (a no-op in memory)."""
        for arr in self.arrays.values():
            if isinstance(arr, np.memmap):
                arr.flush()

    def state_dict(self, upcoming_writes: int) -> dict[str, Any]:
        """``ptr``, ``size`` and the pre-image of the filled slots that the next
        ``upcoming_writes`` additions will overwrite (see the module docstring)."""
        n = min(max(upcoming_writes, 0), self.capacity)
        slots = (self.ptr + np.arange(n)) % self.capacity
        slots = slots[slots < self.size]
        return {
            "ptr": self.ptr,
            "size": self.size,
            "capacity": self.capacity,
            "slots": slots,
            "preimage": {name: np.array(arr[:, slots]) for name, arr in self.arrays.items()},
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        if int(d["capacity"]) != self.capacity:
            raise ValueError(f"replay: got a checkpoint of capacity {d['capacity']}, accepted: "
                             f"{self.capacity} (the run's buffer)")
        if int(d["size"]) > 0 and self.created:
            raise ValueError(f"replay: got a checkpoint of {int(d['size'])} stored transitions "
                             f"per seed, but {', '.join(self.created)} was missing or not a "
                             f"float32 array of the run's shape; accepted: the replay files "
                             "the run wrote (the run cannot resume without them: start it "
                             "again)")
        slots = np.asarray(d["slots"], dtype=np.int64)
        for name, arr in self.arrays.items():
            arr[:, slots] = d["preimage"][name]
        self.ptr = int(d["ptr"])
        self.size = int(d["size"])


def _refuse_truncated(path: Path) -> None:
    """A ``ValueError`` naming ``path`` when the ``.npy`` file is shorter than its own header
    says (a copy or a disk that stopped part-way): ``numpy.memmap`` would otherwise extend it
    with zeros without a word, and a resumed run would train on them. A file that is not a
    ``.npy`` at all is left to the caller (made anew, and refused by
    :meth:`ReplayBuffer.load_state_dict` when the checkpoint holds transitions)."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read = {(1, 0): np.lib.format.read_array_header_1_0,
                    (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read is None:
                raise ValueError(f"format version {version}")
            shape, _, dtype = read(f)
            need = f.tell() + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    except (ValueError, OSError, EOFError):
        return  # not a .npy at all: counted as missing (refused if the checkpoint needs it)
    have = path.stat().st_size
    if have < need:
        raise ValueError(f"replay: {path} is truncated ({have} bytes, its header needs "
                         f"{need}); accepted: the replay file the run wrote, whole (the run "
                         "cannot resume without it: start it again)")


def _reserve(path: Path) -> None:
    """Allocate the blocks of a new (sparse) memory-mapped file now: another writer filling
    the disk later would otherwise kill the run with SIGBUS when a page is first written.
    A full disk is a ``ValueError`` naming the file; a file system without ``fallocate``
    keeps the sparse file."""
    if not hasattr(os, "posix_fallocate"):
        return
    size = path.stat().st_size
    with open(path, "r+b") as f:
        try:
            os.posix_fallocate(f.fileno(), 0, size)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise ValueError(f"replay: no space left on the device of {path} for its "
                                 f"{size} bytes; accepted: a disk with room for the replay "
                                 "buffers (reduce --buffer-size or --seeds)") from None
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
