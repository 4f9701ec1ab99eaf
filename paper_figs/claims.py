#!/usr/bin/env python3
"""Audit every theoretical claim of the paper; write docs/claims.md and docs/claims.json.

    python paper_figs/claims.py            # full run
    python paper_figs/claims.py --quick    # smaller grids, under a minute
    python paper_figs/claims.py --out DIR  # write DIR/claims.md and DIR/claims.json

The checks live in kspin.exact.claims (importable, used by tests/test_claims.py).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from kspin.exact.claims import run_claims, write_reports

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller grids (< 1 minute)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs",
                    help="output folder for claims.md and claims.json (default: docs/)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    result = run_claims(quick=args.quick, seed=args.seed)
    cmd = "python paper_figs/claims.py" + (" --quick" if args.quick else "") + (
        f" --seed {args.seed}" if args.seed else "")
    write_reports(result, args.out / "claims.md", args.out / "claims.json", cmd)
    for r in result["rows"]:
        v = r["verdict"] if r["status"] == "computed" else r["status"]
        print(f"{r['id']:<28} {v[:110]}")
    print(f"wrote {args.out / 'claims.md'} and {args.out / 'claims.json'} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
