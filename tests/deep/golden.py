"""The machine fingerprint under which the golden runs of ``tests/deep/data`` were made."""

from __future__ import annotations

import hashlib
import platform


def fingerprint() -> dict[str, str]:
    """CPU (its feature flags) and the versions of the libraries that compute the numbers."""
    import mujoco
    import numpy
    import torch

    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = " ".join(sorted(line.split(":", 1)[1].split()))
                    break
    except OSError:
        pass
    return {
        "machine": platform.machine(),
        "cpu_flags_sha256": hashlib.sha256(flags.encode()).hexdigest(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "mujoco": mujoco.__version__,
    }
