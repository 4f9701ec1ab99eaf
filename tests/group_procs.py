"""Holding a grouped run's seed-group processes part-way, for the tests that kill a run and
resume it (a module with a unique name on the tests' import path, shared by
tests/deep/test_seed_groups.py and tests/test_campaign.py). Linux: it reads /proc."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path


def seed_group_pid(gdir: Path) -> int | None:
    """The pid of the running ``python -m kspin.deep.seed_groups GDIR`` process, or None."""
    want = [b"-m", b"kspin.deep.seed_groups", str(gdir).encode()]
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            args = cmdline.read_bytes().split(b"\0")[:-1]  # NUL-terminated arguments
        except OSError:
            continue  # a process that ended while it was read
        if args[-len(want):] == want:
            return int(cmdline.parent.name)
    return None


def hold_groups_when(proc: subprocess.Popen, gdirs: list[Path], ready: Callable[[Path], bool],
                     timeout: float = 120.0) -> list[int]:
    """SIGSTOP each group's process as soon as ``ready(gdir)`` holds for it, each on its own;
    return their pids in ``gdirs``' order. The groups start and run at their own pace: on a
    busy machine one may be nearly done before the other has begun, so waiting until all are
    ready before holding any can be too late. Fails if ``proc`` (the run's parent) ends, a
    group ends unheld (its ``policy.pt`` written) or ``timeout`` seconds pass."""
    t0 = time.time()
    held: dict[Path, int] = {}
    while len(held) < len(gdirs):
        assert proc.poll() is None, "the run finished before it could be killed"
        assert time.time() - t0 < timeout, "timeout waiting for the groups to be under way"
        for gdir in gdirs:
            if gdir in held:
                continue
            assert not (gdir / "policy.pt").exists(), f"{gdir} ended before it was held"
            pid = seed_group_pid(gdir) if ready(gdir) else None
            if pid is not None:
                os.kill(pid, signal.SIGSTOP)
                held[gdir] = pid
        time.sleep(0.02)
    return [held[g] for g in gdirs]
