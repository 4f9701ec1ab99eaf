"""``python -m kspin.deep.gaits RUN_DIR`` / ``kspin-gaits``: label a finished run's seeds."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kspin.deep.gaits.labelling import label_run
from kspin.deep.gaits.rules import labels_of
from kspin.deep.registry import read_config

__all__ = ["count_table", "main"]


def count_table(env_id: str, per_seed: dict[str, str]) -> str:
    """Text table: per label of the task, the number of seeds and which ones."""
    lines = [f"{'label':<10} {'seeds':>5}  which"]
    for lab in labels_of(env_id):
        which = [s for s, v in per_seed.items() if v == lab]
        lines.append(f"{lab:<10} {len(which):>5}  {' '.join(which)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m kspin.deep.gaits RUN_DIR [--episodes N] [--seeds ...]``; exit status 2
    with one line ``error: ...`` on bad input."""
    p = argparse.ArgumentParser(
        prog="python -m kspin.deep.gaits",
        description="Label the gait (policy type, paper Table 2) of each seed of a finished "
                    "kspin.deep run from its saved policies; writes eval.json's "
                    "seeds.<seed>.gait and prints the count per label.")
    p.add_argument("run_dir", help="a finished run directory (config.json, policy.pt, "
                                   "eval.json)")
    p.add_argument("--episodes", type=int, default=10,
                   help="test episodes per seed (episode j from derive_seed(seed, 4, j)); "
                        "default 10")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="only these seeds of the run (default: all)")
    args = p.parse_args(argv)
    try:
        ev = label_run(args.run_dir, args.episodes, args.seeds)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    env_id = ev.get("env_id") or _env_of(args.run_dir)
    now = None if args.seeds is None else {str(s) for s in args.seeds}  # labelled this time
    shown = {s: v for s, v in ev["seeds"].items() if "gait" in v and (now is None or s in now)}
    per_seed = {s: v["gait"]["label"] for s, v in shown.items()}
    print(f"{env_id}: {args.run_dir} ({args.episodes} episodes per seed)")
    for s, v in shown.items():
        g = v["gait"]
        agree = g["counts"][g["label"]] if g["label"] in g["counts"] else 0
        print(f"  seed {s}: {g['label']} ({agree}/{len(g['episodes'])} episodes; "
              f"median margin {float(np.median(g['margins'])):+.2f})")
    print(count_table(env_id, per_seed))
    return 0


def _env_of(run_dir: str) -> str:
    return read_config(Path(run_dir)).env_id
