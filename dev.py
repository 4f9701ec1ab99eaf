#!/usr/bin/env python3
"""Set up the project's virtual environment and run a task; needs only python3.

    python3 dev.py demo    # python examples/blackmailer.py
    python3 dev.py test    # ruff, import-linter, the default (fast) pytest suite on every core
    python3 dev.py slow    # the slow tests (benchmarks-sized, not run in CI)
    python3 dev.py docs    # the documentation site, mkdocs build --strict into site/
    python3 dev.py shell   # print the path of the environment's python

The environment lives in ``.venv`` and is re-installed when ``pyproject.toml`` changes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
STAMP = VENV / ".kspin-installed"


def ensure_env() -> Path:
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if not PY.exists():
        print(f"creating virtual environment in {VENV}", flush=True)
        venv.create(VENV, with_pip=True)
    if not STAMP.exists() or STAMP.read_text().strip() != want:
        print("installing kspin and its dependencies (first run takes a few minutes)", flush=True)
        subprocess.check_call(
            [str(PY), "-m", "pip", "install", "-q", "-e", f"{ROOT}[test]"], cwd=ROOT
        )
        STAMP.write_text(want)
    return PY


def run(*cmd: str) -> int:
    return subprocess.call([str(PY), *cmd], cwd=ROOT)


def main(argv: list[str]) -> int:
    task = argv[0] if argv else "test"
    rest = argv[1:]
    if task not in {"demo", "test", "slow", "shell", "docs"}:
        print(__doc__)
        return 2
    ensure_env()
    if task == "shell":
        print(PY)
        return 0
    if task == "demo":
        return run("examples/blackmailer.py", *rest)
    if task == "docs":
        # broken links, missing anchors and docstring warnings fail the build (mkdocs.yml)
        os.environ.setdefault("NO_MKDOCS_2_WARNING", "1")
        return run("-m", "mkdocs", "build", "--strict", *rest)
    if task == "test":
        rc = run("-m", "ruff", "check", ".")
        if rc != 0:
            return rc
        # the layers of kspin.deep import one way (import-linter contracts in pyproject.toml)
        rc = subprocess.call([str(PY.with_name("lint-imports")), "--no-cache"], cwd=ROOT)
        if rc != 0:
            return rc
        # every core (pytest-xdist), and the 10 slowest tests named at the end
        return run("-m", "pytest", "-q", "-n", "auto", "--durations=10", *rest)
    return run("-m", "pytest", "-q", "-m", "slow", *rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
