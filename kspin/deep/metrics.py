"""metrics.csv: its values as text and its atomic rewrite (the run machinery and the seed
groups' merge write it the same way)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.checkpoint import atomic_write_text


def format_value(x: Any) -> str:
    """A metrics.csv value: a float as its ``repr`` (round-trips exactly), else ``str``."""
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return str(x)


def nanmean(x: np.ndarray) -> float:
    """The mean of the non-NaN entries (NaN if there are none): a metric's mean over seeds,
    where a seed with no value this iteration (no finished episode, a stopped seed) is NaN."""
    x = np.asarray(x, dtype=np.float64)
    ok = ~np.isnan(x)
    return float(x[ok].mean()) if ok.any() else float("nan")


def write_metrics(path: Path, rows: list[dict[str, str]], cols: list[str]) -> None:
    """Write ``rows`` (header ``cols``) to ``path`` atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())
