#!/usr/bin/env python3
"""The blackmailer's problem (paper Fig. 1(b) and Fig. 5(b)), exactly.

At state 1 the blackmailer demands ``a`` in (0, 1]; the victim pays ``a`` and then refuses
for good (terminal state 0) with probability ``a``, or stays with probability ``1 - a``.
Bellman's optimality equation is ``V(1) = max_a {a + gamma (1 - a) V(1)}``.

The report shows, for gamma = 1 and gamma = 0.9:

1. value iteration started from several ``V0(1)``: where it ends, after how many steps,
   and which demands are greedy there;
2. the K-spin Hamiltonian ``H_K`` (eq. (7)) and its K -> infinity limit for candidate
   policies (always demand ``a``);

and writes a figure of both.

    python examples/blackmailer.py [--out DIR] [--gamma 0.9] [--starts -1 0 0.5 ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from kspin.exact import (
    blackmailer,
    contraction_factor,
    fixed_points,
    greedy_sets,
    hamiltonian,
    hamiltonian_limit,
    value_iteration,
)

DEFAULT_STARTS = (-2.0, 0.0, 0.5, 1.0, 1.5, 3.0, 10.0)
CANDIDATES = (0.05, 0.25, 0.5, 1.0)
KS = (1, 2, 4, 8, 16, 64)


def greedy_demands(mdp, V: np.ndarray) -> np.ndarray:
    """The demands that are greedy at state 1 for ``V`` (ties kept: ``greedy_sets``)."""
    Q = mdp.R + mdp.gamma * (mdp.P @ np.where(mdp.terminal, 0.0, V))
    return mdp.info["demands"][list(greedy_sets(Q)[1])]


def _fmt_set(a: np.ndarray) -> str:
    if len(a) == 1:
        return f"{a[0]:g}"
    return f"all {len(a)} demands" if len(a) >= 20 else "{" + ", ".join(f"{x:g}" for x in a) + "}"


def policy_demanding(mdp, a: float) -> np.ndarray:
    i = int(np.argmin(np.abs(mdp.info["demands"] - a)))
    pi = np.zeros((mdp.n_states, mdp.n_actions))
    pi[:, i] = 1.0
    return pi


def report(gamma: float, starts: tuple[float, ...], max_iter: int) -> dict:
    mdp = blackmailer(gamma=gamma)
    print(f"\n=== blackmailer, gamma = {gamma:g} ({mdp.info['figure']}), "
          f"{mdp.n_actions} demands {mdp.info['demands'][0]:g}..{mdp.info['demands'][-1]:g} ===")
    print("Value iteration V <- max_a {a + gamma (1 - a) V}:")
    print(f"  {'V0(1)':>7}  {'V(1) at the end':>16}  {'iterations':>10}  "
          f"{'converged':>9}  greedy demand(s) there")
    runs = []
    for v0 in starts:
        res = value_iteration(mdp, np.array([0.0, v0]), max_iter=max_iter, record=True)
        g = mdp.info["demands"][list(res.greedy[1])]
        first = greedy_demands(mdp, res.history[0])
        runs.append({"V0": v0, "history": res.history[:, 1], "V": res.V[1]})
        print(f"  {v0:>7g}  {res.V[1]:>16.10f}  {res.n_iter:>10d}  {str(res.converged):>9}  "
              f"{_fmt_set(g)}  (first step: {_fmt_set(first)})")
    fps = fixed_points(mdp, np.array([[0.0, v] for v in starts]), max_iter=max_iter)
    rho = contraction_factor(mdp, np.random.default_rng(0), n_pairs=500)
    print(f"  -> {len(fps.points)} distinct limit(s) of V(1): "
          + ", ".join(f"{p.V[1]:g} (from {p.count} starts)" for p in fps.points)
          + f"; measured contraction factor {rho.sup_ratio:.4f} (gamma = {gamma:g})")
    print("K-spin Hamiltonian H_K of 'always demand a' (eq. (7)); H = -J, lower is better:")
    print("  " + f"{'a':>5}  " + "  ".join(f"{'H_' + str(K):>9}" for K in KS) + f"  {'H_inf':>9}")
    table = {}
    for a in CANDIDATES:
        pi = policy_demanding(mdp, a)
        hk = [hamiltonian(mdp, pi, K) for K in KS]
        lim = hamiltonian_limit(mdp, pi)
        table[a] = (hk, lim)
        print("  " + f"{a:>5g}  " + "  ".join(f"{h:>9.5f}" for h in hk) + f"  {lim:>9.5f}")
    h_min = min(lim for _, lim in table.values())
    best = [a for a, (_, lim) in table.items() if lim <= h_min + 1e-9]
    print(f"  lowest energy H_inf = {h_min:.6f} (= highest value) for a in "
          + "{" + ", ".join(f"{a:g}" for a in best) + "}"
          + (": a tie, H alone does not pick a demand" if len(best) > 1 else ""))
    return {"gamma": gamma, "runs": runs, "table": table}


def figure(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(results), figsize=(5.2 * len(results), 7.5), squeeze=False)
    for j, res in enumerate(results):
        ax = axes[0, j]
        for run in res["runs"]:
            h = run["history"]
            ax.plot(np.arange(len(h)), h, marker=".", ms=3, label=f"V0 = {run['V0']:g}")
        ax.set_xscale("symlog", linthresh=10)
        ax.set_xlabel("value-iteration step n")
        ax.set_ylabel("V_n(1)")
        ax.set_title(f"Bellman iteration, gamma = {res['gamma']:g}")
        ax.legend(fontsize=7)
        ax = axes[1, j]
        for a, (hk, lim) in res["table"].items():
            line, = ax.plot(KS, hk, marker="o", label=f"a = {a:g}")
            ax.axhline(lim, color=line.get_color(), ls=":", lw=1)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("K (terms of eq. (7))")
        ax.set_ylabel("H_K (dotted: K -> inf)")
        ax.set_title(f"K-spin Hamiltonian, gamma = {res['gamma']:g}")
        ax.legend(fontsize=7)
    fig.suptitle("Blackmailer's problem: Bellman fixed points and K-spin Hamiltonian")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/blackmailer"),
                    help="folder for the figure (default: runs/blackmailer)")
    ap.add_argument("--gamma", type=float, default=0.9,
                    help="the discounted case shown beside gamma = 1 (default 0.9)")
    ap.add_argument("--starts", type=float, nargs="+", default=list(DEFAULT_STARTS),
                    help="initial values V0(1) for value iteration")
    ap.add_argument("--max-iter", type=int, default=20_000,
                    help="value-iteration step limit (default 20000)")
    args = ap.parse_args(argv)
    if not 0 < args.gamma < 1:
        ap.error(f"--gamma: got {args.gamma}, accepted: a number in (0, 1) "
                 "(gamma = 1 is always shown)")
    results = [report(1.0, tuple(args.starts), args.max_iter),
               report(args.gamma, tuple(args.starts), args.max_iter)]
    print("\nWhat this shows: at gamma = 1 every demand a > 0 ends the game with probability 1 "
          "and earns 1 in total,\nso on a grid of demands the fixed point V(1) = 1 is unique "
          "but every demand is greedy there:\nwhich one value iteration prints depends on "
          "tie-breaking and on V0 (the paper's a -> 0 policy for V0 > 1).\nOnly with demands "
          "on all of (0, 1] does sup_a (attained as a -> 0) make every V(1) >= 1 a solution.\n"
          "At gamma < 1 the "
          "operator is a gamma-contraction: one fixed point and one greedy demand (a = 1) "
          "from every V0,\nagainst Appendix A's 'any V(1) >= 1 is a feasible solution'.")
    path = args.out / "blackmailer.png"
    figure(results, path)
    print(f"\nfigure written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
