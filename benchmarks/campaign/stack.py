"""Check that the installed packages are the campaign's pinned stack (``constraints.txt``).

The campaign's points must run under one software stack: a newer MuJoCo, numpy or torch
changes float round-off, so a point resumed or run under it does not reproduce the others
bit for bit, and a mix inside one point is the worst case. ``start.sh`` runs this first:

    python benchmarks/campaign/stack.py             # exit 0, or 2 naming every mismatch
    python benchmarks/campaign/stack.py --constraints FILE

Each line of the constraints file is ``name==version`` (``#`` starts a comment); a local
build tag of the installed version (``2.13.0+cpu``) is ignored.
"""

from __future__ import annotations

import argparse
import sys
from importlib import metadata
from pathlib import Path

CONSTRAINTS = Path(__file__).resolve().parent / "constraints.txt"


def read_constraints(path: Path) -> dict[str, str]:
    """``{package: version}`` of a file of ``name==version`` lines (comments, blanks skipped)."""
    pins: dict[str, str] = {}
    for n, raw in enumerate(Path(path).read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        if not sep or not name.strip() or not version.strip():
            raise ValueError(f"constraints: line {n} of {path} is {raw!r}; accepted: "
                             "'name==version'")
        pins[name.strip().lower()] = version.strip()
    return pins


def mismatches(pins: dict[str, str], installed=metadata.version) -> list[str]:  # noqa: ANN001
    """``'name: installed X, pinned Y'`` for every pinned package whose installed version
    (without its ``+local`` tag) differs, ``'name: not installed, pinned Y'`` for a missing one."""
    out = []
    for name, want in pins.items():
        try:
            have = installed(name)
        except metadata.PackageNotFoundError:
            out.append(f"{name}: not installed, pinned {want}")
            continue
        if have.split("+", 1)[0] != want:
            out.append(f"{name}: installed {have}, pinned {want}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--constraints", type=Path, default=CONSTRAINTS,
                    help="the pinned stack (default: %(default)s)")
    args = ap.parse_args(argv)
    bad = mismatches(read_constraints(args.constraints))
    if bad:
        print("error: this environment is not the campaign's stack (" + "; ".join(bad) +
              f"); install it with: pip install -c {args.constraints} -e .", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
