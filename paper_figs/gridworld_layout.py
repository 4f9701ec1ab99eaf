#!/usr/bin/env python3
"""Draw the kspin Gridworld (Appendix I.3) with its optimal greedy policy.

    python paper_figs/gridworld_layout.py [--out docs/figures/gridworld.png] [--gamma 0.99]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from kspin.exact import draw_gridworld, gridworld, value_iteration  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures/gridworld.png"))
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--slip", type=float, default=0.0)
    args = ap.parse_args()
    mdp = gridworld(gamma=args.gamma, slip=args.slip)
    vi = value_iteration(mdp, 0.0)
    fig = draw_gridworld(mdp, policy=vi.policy)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90, bbox_inches="tight")
    tmp.replace(args.out)
    print(f"{vi.message}; figure written to {args.out}")


if __name__ == "__main__":
    main()
