"""Runs held at a known iteration, for the tests that kill a run part-way and resume it (a
module with a unique name on the tests' import path, shared by tests/deep and tests/).

:func:`stop_at_env` makes every training process of a run stop itself (SIGSTOP) right
after its N-th iteration (``tests/stop_at/sitecustomize.py``); :func:`wait_stopped` and
:func:`wait_groups_stopped` wait for that. Polling a run's files and killing it "once it is
under way" races it instead: on a loaded machine a run, or one of its seed groups, can
finish before the poller looks (one seed group finished before the other began, once).
Linux: it reads /proc."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

STOP_DIR = Path(__file__).resolve().parent / "stop_at"


def stop_at_env(env: dict[str, str], n: int) -> dict[str, str]:
    """``env`` with the self-stop after iteration ``n`` switched on."""
    path = env.get("PYTHONPATH")
    return {**env, "KSPIN_TEST_STOP_AT": str(n),
            "PYTHONPATH": str(STOP_DIR) + (os.pathsep + path if path else "")}


def wait_stopped(proc: subprocess.Popen) -> None:
    """Block until the single training process ``proc`` has stopped itself."""
    _, status = os.waitpid(proc.pid, os.WUNTRACED)
    assert os.WIFSTOPPED(status), f"the run ended (status {status}) before it stopped itself"


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (state, ppid, ...), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None  # no such process (any more)


def process_state(pid: int) -> str | None:
    """The process's state letter (R, S, T, Z, ...), or None when there is no such process."""
    fields = _stat(pid)
    return fields[0] if fields else None


def niceness(pid: int) -> int | None:
    """The process's nice value, or None when there is no such process."""
    fields = _stat(pid)
    return int(fields[16]) if fields else None


def argv(pid: int) -> list[str] | None:
    """The process's arguments, or None when there is no such process (any more)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")[:-1]
    except OSError:
        return None


def pids() -> list[int]:
    """The pids of every process there is."""
    return [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()]


def alive(pid: int) -> bool:
    """Whether the process runs; a zombie (ended, not yet reaped: no reaper in some
    containers) counts as ended."""
    return process_state(pid) not in (None, "Z")


def children(pid: int) -> list[int]:
    """The pids of the processes whose parent is ``pid``."""
    return [child for child in pids()
            if (fields := _stat(child)) and int(fields[1]) == pid]


def seed_group_pid(gdir: Path) -> int | None:
    """The pid of the running ``python -m kspin.deep.group_worker GDIR`` process, or None."""
    want = ["-m", "kspin.deep.group_worker", str(gdir)]
    return next((pid for pid in pids() if (argv(pid) or [])[-len(want):] == want), None)


def _wait_stopped(proc: subprocess.Popen, what: str, timeout: float,
                  stopped: Callable[[], list[int] | None]) -> list[int]:
    """Poll ``stopped`` (the pids once every awaited process has stopped itself, else None)
    until it answers; fails if ``proc`` ends or ``timeout`` passes."""
    t0 = time.time()
    while True:
        assert proc.poll() is None, f"the run ended before its {what} stopped themselves"
        assert time.time() - t0 < timeout, f"timeout waiting for the {what} to stop themselves"
        if (found := stopped()) is not None:
            return found
        time.sleep(0.05)


def wait_children_stopped(proc: subprocess.Popen, n: int, timeout: float = 240.0) -> list[int]:
    """Wait until ``n`` child processes of ``proc`` (a sweep's point workers) have stopped
    themselves; their pids. Fails if ``proc`` ends or ``timeout`` passes."""
    def stopped() -> list[int] | None:
        held = [c for c in children(proc.pid) if process_state(c) == "T"]
        return held if len(held) == n else None
    return _wait_stopped(proc, "workers", timeout, stopped)


def wait_groups_stopped(proc: subprocess.Popen, gdirs: list[Path],
                        timeout: float = 240.0) -> list[int]:
    """Wait until every group process of ``gdirs`` has stopped itself; their pids, in
    ``gdirs``' order. Fails if ``proc`` (the run's parent) ends or ``timeout`` passes."""
    def stopped() -> list[int] | None:
        held = [seed_group_pid(g) for g in gdirs]
        ok = all(p is not None and process_state(p) == "T" for p in held)
        return [p for p in held if p is not None] if ok else None
    return _wait_stopped(proc, "groups", timeout, stopped)
