"""Child processes that do not outlive the process that started them.

A sweep's workers and a run's seed groups are separate processes. Killed alone (SIGKILL,
an out-of-memory kill, a closed terminal), a parent would leave them training on as
orphans that hold their points' locks and the cores; :func:`die_with_parent` makes a child
die with its parent instead.
"""

from __future__ import annotations

import os
import signal
import sys

PR_SET_PDEATHSIG = 1
"""Linux ``prctl`` option: the signal a process gets when its parent thread dies."""


def die_with_parent(parent_env: str, what: str) -> None:
    """In a child process: be killed (SIGKILL) when the parent dies (Linux
    ``PR_SET_PDEATHSIG``), and exit at once if the parent whose pid the environment
    variable ``parent_env`` holds died before that was set. Elsewhere than Linux the
    parent's own clean-up is what stops its children.

    Args:
        parent_env: name of the environment variable the parent set to its pid.
        what: the child, for the exit message (e.g. ``"seed group"``).
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass  # the parent's finally-clause still stops its children on an error
    parent = os.environ.get(parent_env)
    if parent is not None and os.getppid() != int(parent):
        raise SystemExit(f"{what}: the parent process is gone")
