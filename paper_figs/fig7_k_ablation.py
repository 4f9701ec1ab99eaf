#!/usr/bin/env python3
"""Fig. 7 regenerated: PPO+H for different K (return vs environment steps), one panel per task.

    python paper_figs/fig7_k_ablation.py PATHS... [--out docs/figures/fig7_k_ablation.png]
        [--column charts/episodic_return] [--smooth 1] [--per-seed]

PATHS as in ``fig4_returns.py``. Only PPO runs are drawn: the PPO+H arms (lam > 0) ordered by
K, then lam (one colour per arm; an arm pools the runs of one setup), mean over seeds ± one
std (ddof = 1); the plain PPO baseline (lam 0), where present, as a dashed black line with
its band. The paper's Fig. 7 shows PPO+H with K = 8, 16, 24 (App. H.2, Tables 2 and 8).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # arms, fig4_returns, as a script

from arms import arm_sort_key, is_baseline  # noqa: E402
from fig4_returns import COLUMN, ArmCurve, collect, run_cli  # noqa: E402

from kspin.deep.results import RunRecord, algo_of  # noqa: E402
from kspin.validation import invalid  # noqa: E402

BASELINE_STYLE = {"linestyle": "--", "color": "black"}
DASHES = ("--", ":", "-.")


def _prepare(records: list[RunRecord], args: argparse.Namespace
             ) -> tuple[list[ArmCurve], dict[str, Any]]:
    arms = collect(records, args.column, args.smooth,
                   select=lambda c: algo_of(c) == "ppo")
    if not any(not is_baseline(a.config) for a in arms):
        raise invalid("paths", [str(p) for p in args.paths],
                      "at least one PPO+H run (algo ppo, lam > 0) with metrics rows",
                      got=f"{len(records)} runs without a PPO+H run")
    bases = list(dict.fromkeys(a.label for a in arms if is_baseline(a.config)))
    # one baseline: dashed black; several (e.g. other total_steps): told apart by dashes
    styles = {lab: {**BASELINE_STYLE, "linestyle": DASHES[i % len(DASHES)],
                    "color": "black" if i < len(DASHES) else "dimgray"}
              for i, lab in enumerate(bases)}
    # baseline last, so that it is drawn on top and listed after the K arms
    order = {"order": lambda a: (is_baseline(a.config), arm_sort_key(a.config), a.label)}
    return arms, {"styles": styles, **order}


def main(argv: list[str] | None = None) -> int:
    return run_cli(argv, description=__doc__.splitlines()[0],
                   default_out="docs/figures/fig7_k_ablation.png", column=COLUMN,
                   ylabel="training episodic return (reward units)",
                   title="Fig. 7: PPO+H with different K (dashed: the PPO baseline)",
                   per_seed=False,
                   prepare=_prepare)


if __name__ == "__main__":
    sys.exit(main())
