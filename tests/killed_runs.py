"""Runs killed part-way, for the resume tests, through kspin's public interface only (a
module with a unique name on the tests' import path, shared by tests/deep and tests/).

:func:`start_stopped` trains a config in a child process with ``train(config,
callback=...)``: the callback stops the child (SIGSTOP) right after iteration N, its
checkpoint (when one is due) written, so that the test SIGKILLs it at a known point
whatever the machine's load. Processes a callback cannot reach (a sweep's workers, a run's
seed groups) are killed once their files show progress (:func:`wait_until`). Linux: it
reads /proc."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from kspin.deep.config import RunConfig

ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import json, os, signal, sys
from kspin.deep.registry import config_from_dict
from kspin.deep.run import train

config, n = config_from_dict(json.loads(sys.argv[1])), int(sys.argv[2])

def stop_after_n(progress):
    if progress.update == n:
        os.kill(os.getpid(), signal.SIGSTOP)  # the test kills it here
    return True

train(config, callback=stop_after_n)
"""


def start_stopped(config: RunConfig, n: int) -> subprocess.Popen:
    """A child process training ``config``, stopped (not ended) right after iteration ``n``."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, json.dumps(config.to_dict()), str(n)],
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status = os.waitpid(proc.pid, os.WUNTRACED)
    assert os.WIFSTOPPED(status), f"the run ended (status {status}) before iteration {n}"
    return proc


def rows_logged(metrics: Path) -> int:
    """How many rows a metrics.csv holds (0 while it does not exist)."""
    try:
        with open(metrics) as f:
            return sum(1 for _ in csv.DictReader(f))
    except FileNotFoundError:
        return 0


def wait_until(done: Callable[[], bool], what: str, proc: subprocess.Popen | None = None,
               timeout: float = 240.0) -> None:
    """Poll ``done`` every 20 ms; fails if ``proc`` ends first or ``timeout`` passes."""
    t0 = time.time()
    while not done():
        assert proc is None or proc.poll() is None, f"the process ended before {what}"
        assert time.time() - t0 < timeout, f"timeout waiting for {what}"
        time.sleep(0.02)


def alive(pid: int) -> bool:
    """Whether the process runs; a zombie (ended, not yet reaped) counts as ended."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def children(pid: int) -> list[int]:
    """The pids of the processes whose parent is ``pid``."""
    out = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(p.name))
        except OSError:
            pass
    return out
