#!/usr/bin/env python3
"""Audit every claim of the paper; write docs/claims.md and docs/claims.json.

    python paper_figs/claims.py            # full run of the theoretical checks
    python paper_figs/claims.py --quick    # smaller grids, under a minute
    python paper_figs/claims.py --out DIR  # write DIR/claims.md and DIR/claims.json
    python paper_figs/claims.py --results docs/results/table2/stage*   # and the empirical rows
        [--stage paper_preset docs/results/paper_preset/p1_hopper]     # another stage's rows

The theoretical checks are in ``paper_figs/claims_theory.py`` (each computed with
kspin.exact), the empirical rows (Table 2's spread and gaits per task, Fig. 4's DDPG family,
Fig. 6's H values) in ``paper_figs/empirical_claims.py``, computed from the run or sweep
directories given to ``--results``; ``paper_figs/claims_report.py`` has the row format and
writes the two files. tests/test_claims.py runs this command line.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the claims_* modules, as a script

from claims_report import write_reports  # noqa: E402
from claims_theory import run_claims  # noqa: E402
from empirical_claims import check_stage_name, empirical_rows, stage_rows  # noqa: E402
from table2 import section  # noqa: E402

from kspin.deep.results import find_runs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller grids (< 1 minute)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs",
                    help="output folder for claims.md and claims.json (default: docs/)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    ap.add_argument("--results", nargs="+", type=Path, default=None, metavar="PATH",
                    help="run or sweep directories (or folders of them) for the empirical "
                         "rows, e.g. docs/results/table2/stage* (default: theoretical rows only)")
    ap.add_argument("--stage", nargs="+", action="append", default=[], metavar=("NAME", "PATH"),
                    help="another stage's std and gait rows (repeatable), from its own table "
                         "(ids table2_std_<task>_NAME, ...), and its cross-seed agreement "
                         "row where a directory holds an agreement.json: a name, then its "
                         "run or sweep directories, e.g. paper_preset "
                         "docs/results/paper_preset/p1_hopper")
    args = ap.parse_args(argv)
    if any(len(st) < 2 for st in args.stage):
        ap.error("--stage: accepted: a name and at least one path")
    t0 = time.perf_counter()
    records = find_runs(args.results) if args.results else None  # bad paths fail first
    try:  # a stage's runs and agreement.json are read as data and checked before any claim
        stages = [(check_stage_name(name), section(name, [Path(p) for p in paths]))
                  for name, *paths in args.stage]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = run_claims(quick=args.quick, seed=args.seed)
    if records is not None:
        result["rows"] += [{**r, "kind": "empirical"} for r in empirical_rows(records)]
    for name, table in stages:
        result["rows"] += [{**r, "kind": "empirical"} for r in stage_rows(name, table)]
    shown = [str(p.resolve().relative_to(ROOT)) if p.resolve().is_relative_to(ROOT)
             else str(p) for p in args.results or []]
    cmd = "python paper_figs/claims.py" + (" --quick" if args.quick else "") + (
        f" --seed {args.seed}" if args.seed else "") + (
        " --results " + " ".join(shown) if shown else "") + "".join(
        " --stage " + " ".join(st) for st in args.stage)
    write_reports(result, args.out / "claims.md", args.out / "claims.json", cmd)
    for r in result["rows"]:
        v = r["verdict"] if r["status"] == "computed" else r["status"]
        print(f"{r['id']:<28} {v[:110]}")
    print(f"wrote {args.out / 'claims.md'} and {args.out / 'claims.json'} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
