#!/usr/bin/env python3
"""Fig. 6 regenerated: the H value during training, mean over seeds ± std, per arm and task.

    python paper_figs/fig6_hvalues.py PATHS... [--out docs/figures/fig6_hvalues.png]
        [--column charts/hvalue] [--smooth 1] [--per-seed]

PATHS as in ``fig4_returns.py`` (run directories, sweeps, folders of runs). The H value is
the metrics column ``charts/hvalue`` (``docs/deep.md``): eq. (7) estimated on the seed's D2
windows, ``- mean over windows of sum_k gamma^k r_k``, with the H-term's rewards (raw, or
min-max scaled for ``h_reward_norm minmax``) and discount; it is logged for lam = 0 runs
too (D2 is filled, never sampled), so every arm has a curve. NaN while D2 is empty. The paper's
Fig. 6 shows the H value averaged over 20 runs (App. H.2): trained agents reach small values.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # fig4_returns, run as a script

from fig4_returns import run_cli  # noqa: E402

COLUMN = "charts/hvalue"


def main(argv: list[str] | None = None) -> int:
    return run_cli(argv, description=__doc__.splitlines()[0],
                   default_out="docs/figures/fig6_hvalues.png", column=COLUMN,
                   ylabel="H value on D2 (reward units)",
                   title="Fig. 6: H value during training", per_seed=False)


if __name__ == "__main__":
    sys.exit(main())
