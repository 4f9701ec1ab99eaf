#!/usr/bin/env python3
"""Fig. 1 / Fig. 5 revisited: value-iteration trajectories V_n from several starts.

    python paper_figs/fig1_fixed_points.py [--out docs/figures/fig1_fixed_points.png]

2 x 3 panels: columns are the shortest path (V_n(1)), the blackmailer (V_n(1)) and optimal
stopping (V_n at the limit point x -> 0 and at the ring point r = 0.4 on the 180-degree
ray); top row gamma = 1 (Fig. 1), bottom row gamma = 0.9 (Fig. 5 / App. A). At gamma = 1
the shortest path and optimal stopping keep one limit per start (a continuum of fixed
points); at gamma = 0.9 every start reaches the same limit (the operator is a
0.9-contraction). The blackmailer on the 20-demand grid has the single fixed point V(1) = 1
already at gamma = 1 (see docs/bellman.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kspin.exact import blackmailer, optimal_stopping, shortest_path  # noqa: E402
from kspin.exact.bellman import value_iteration  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STARTS = (-4.0, -2.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0)
N_SHOW = 80


def _ring_state(m, radius: float, angle_deg: float) -> int:
    radii, angles = m.info["radii"], m.info["angles"]
    n = int(np.argmin(np.abs(radii - radius)))
    k = int(np.argmin(np.abs(np.degrees(angles) - angle_deg)))
    return 2 + n * len(angles) + k


def _trajectory(m, V0: float, states: list[int]) -> np.ndarray:
    res = value_iteration(m, V0, record=True, max_iter=N_SHOW)
    h = res.history[:, states]
    if len(h) < N_SHOW + 1:  # converged early: hold the limit
        h = np.vstack([h, np.repeat(h[-1:], N_SHOW + 1 - len(h), axis=0)])
    return h


def draw(out: Path) -> Path:
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.2), sharex=True)
    cmap = plt.get_cmap("viridis")
    for row, g in enumerate((1.0, 0.9)):
        panels = [
            (shortest_path(gamma=g), [1], ["V_n(1)"], "shortest path"),
            (blackmailer(gamma=g), [1], ["V_n(1)"], "blackmailer (20 demands)"),
        ]
        os_ = optimal_stopping(gamma=g)
        panels.append((os_, [1, _ring_state(os_, 0.4, 180.0)],
                       ["V_n(x->0)", "V_n(r=0.4)"], "optimal stopping"))
        for col, (m, states, labels, title) in enumerate(panels):
            ax = axes[row, col]
            for i, V0 in enumerate(STARTS):
                h = _trajectory(m, V0, states)
                color = cmap(i / (len(STARTS) - 1))
                for j, _lab in enumerate(labels):
                    ax.plot(np.arange(len(h)), h[:, j], color=color, lw=1.4,
                            ls="-" if j == 0 else "--",
                            label=f"V0 = {V0:g}" if (j == 0 and col == 0) else None)
            lim = ", ".join(f"{s}" for s in labels)
            ax.set_title(f"{title}, gamma = {g:g}\n({lim}"
                         + ("; dashed: ring" if len(labels) > 1 else "") + ")", fontsize=10)
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("iteration n")
        axes[row, 0].set_ylabel("value" + (" (Fig. 1)" if g == 1 else " (Fig. 5)"))
    axes[0, 0].legend(fontsize=8, ncol=2, loc="upper right")
    fig.suptitle("Value iteration from several starts: many limits at gamma = 1, one at "
                 "gamma = 0.9", fontsize=12)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs/figures/fig1_fixed_points.png")
    args = ap.parse_args(argv)
    print(f"wrote {draw(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
