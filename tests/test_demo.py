"""The demo: ``python examples/blackmailer.py`` runs fast, prints the report, writes a PNG."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_in_seconds_and_writes_a_figure(tmp_path):
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "blackmailer.py"), "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )
    elapsed = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr
    # ~2-5 s, nearly all of it imports and the figure: 30 s leaves room for a loaded or cold
    # machine (first matplotlib font cache) and still catches a demo that has become slow
    assert elapsed < 30.0, f"demo took {elapsed:.1f} s"
    text = out.stdout
    assert "gamma = 1 (Fig. 1(b))" in text and "gamma = 0.9 (Fig. 5(b))" in text
    assert "distinct limit(s) of V(1): 1" in text
    assert "H_inf" in text
    png = tmp_path / "blackmailer.png"
    assert f"figure written to {png}" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_help_and_bad_input():
    ok = subprocess.run([sys.executable, str(ROOT / "examples" / "blackmailer.py"), "--help"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "--gamma" in ok.stdout
    bad = subprocess.run([sys.executable, str(ROOT / "examples" / "blackmailer.py"),
                          "--gamma", "1.5"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--gamma: got 1.5, accepted: a number in (0, 1)" in bad.stderr
