#!/usr/bin/env python3
"""Every table and figure of the deep half from run or sweep directories, in one command.

    python paper_figs/all.py RUN_OR_SWEEP_DIR... [--results docs/results] [--figures docs/figures]
    python paper_figs/all.py --quick [--out DIR]

writes ``table2.md`` / ``table2.json`` (Table 2/8, ``paper_figs/table2.py``) under
``--results`` and ``fig4_returns.png``, ``fig6_hvalues.png``, ``fig7_k_ablation.png``
(``fig4_returns.py``, ``fig6_hvalues.py``, ``fig7_k_ablation.py``) under ``--figures``.

``--quick`` runs tiny sweeps end to end first (``kspin.deep.sweep``: PPO, and PPO+H with
K = 4 and 8, on Hopper-v5, 2 seeds, 512 steps each, 2 test episodes) in ``--out`` (a
temporary directory by default) and writes the tables and figures there: a check that the
whole chain works, in about a minute; its numbers mean nothing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import fig4_returns  # noqa: E402
import fig6_hvalues  # noqa: E402
import fig7_k_ablation  # noqa: E402
import table2  # noqa: E402

QUICK_SPEC = """
out = "{out}"
seeds = [0, 1]
[base]
env = "Hopper-v5"
total_steps = 512
n_steps = 128
minibatch_size = 64
update_epochs = 2
hidden_sizes = [16, 16]
eval_episodes = 2
[grid]
{grid}
"""
QUICK_GRIDS = {"ppo": "lam = [0.0]", "pph": "lam = [0.125]\nk = [4, 8]"}
"""Two sweeps: PPO, and PPO+H for two K (K means nothing at lam = 0, so a grid over both
would train PPO twice on the same seeds)."""


def make_all(paths: list[str], results: Path, figures: Path) -> int:
    """Run every table and figure script on ``paths``; 0 if all succeeded."""
    results.mkdir(parents=True, exist_ok=True)
    figures.mkdir(parents=True, exist_ok=True)
    steps = [
        (table2.main, [*paths, "--out", str(results / "table2")]),
        (fig4_returns.main, [*paths, "--out", str(figures / "fig4_returns.png")]),
        (fig6_hvalues.main, [*paths, "--out", str(figures / "fig6_hvalues.png")]),
        (fig7_k_ablation.main, [*paths, "--out", str(figures / "fig7_k_ablation.png")]),
    ]
    for fn, argv in steps:
        rc = fn(argv)
        if rc != 0:
            return rc
    return 0


def quick(out: Path) -> int:
    """The tiny sweep, then every table and figure from it, under ``out``."""
    from kspin.deep.sweep import main as sweep_main

    out.mkdir(parents=True, exist_ok=True)
    sweeps = []
    for name, grid in QUICK_GRIDS.items():
        spec = out / f"quick_{name}.toml"
        spec.write_text(QUICK_SPEC.format(out=out / name, grid=grid))
        rc = sweep_main([str(spec), "--backend", "serial", "--quiet"])  # points of seconds
        if rc != 0:
            print(f"error: the quick sweep {name} did not finish (exit status {rc})",
                  file=sys.stderr)
            return rc
        sweeps.append(str(out / name))
    return make_all(sweeps, out / "results", out / "figures")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="*", help="run directories, sweep directories, or folders")
    p.add_argument("--results", type=Path, default=HERE.parent / "docs/results")
    p.add_argument("--figures", type=Path, default=HERE.parent / "docs/figures")
    p.add_argument("--quick", action="store_true", help="a tiny sweep end to end, then all")
    p.add_argument("--out", type=Path, default=None, help="--quick: where (default: a tmp dir)")
    a = p.parse_args(argv)
    if a.quick:
        if a.out is not None:
            return quick(a.out)
        with tempfile.TemporaryDirectory() as tmp:
            return quick(Path(tmp))
    if not a.paths:
        print("error: paths: got none, accepted: run or sweep directories (or --quick)",
              file=sys.stderr)
        return 2
    return make_all(a.paths, a.results, a.figures)


if __name__ == "__main__":
    raise SystemExit(main())
