"""The command lines: console scripts (``kspin-train``, ...) and ``python -m`` both work, and
``kspin.deep.train`` is the training function."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points

import pytest

SCRIPTS = {"kspin-train": "kspin.deep.train", "kspin-sweep": "kspin.deep.sweep",
           "kspin-render": "kspin.deep.render", "kspin-gaits": "kspin.deep.gaits",
           "kspin-agreement": "kspin.deep.agreement", "kspin-checkpoint": "kspin.deep.checkpoint"}


def test_train_is_the_function() -> None:
    import kspin.deep
    from kspin.deep.run import train

    assert kspin.deep.train is train
    with pytest.raises(ValueError, match="lam"):
        kspin.deep.train(kspin.deep.PPOConfig(env_id="Hopper-v5", lam=-1.0))
    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        kspin.deep.nothing  # noqa: B018


def test_every_console_script_is_installed_and_loads() -> None:
    eps = {ep.name: ep for ep in entry_points(group="console_scripts")
           if ep.name.startswith("kspin-")}
    if not eps:
        pytest.skip("kspin is not installed with its console scripts (pip install -e .)")
    assert sorted(eps) == sorted(SCRIPTS)
    for ep in eps.values():
        assert callable(ep.load())


# the modules other kspin modules import (where runpy would find them imported twice) run in
# the default suite; the others, a few seconds each, in the slow tier
_IMPORTED_BY_OTHERS = ("kspin.deep.train", "kspin.deep.gaits", "kspin.deep.checkpoint")


@pytest.mark.parametrize("module", [
    m if m in _IMPORTED_BY_OTHERS else pytest.param(m, marks=pytest.mark.slow)
    for m in sorted(set(SCRIPTS.values()))])
def test_python_m_runs_each_command_without_warnings(module: str) -> None:
    """``--help`` exits 0 with no warning (no module found in sys.modules twice)."""
    res = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", module,
                          "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "usage" in res.stdout.lower() and "Warning" not in res.stderr
