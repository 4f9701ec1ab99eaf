"""``python -m kspin.deep.train`` (the console script ``kspin-train``): train a run from the
command line (``--help``; docs/deep.md). The command line lives in ``kspin.deep.cli``; the
Python API is the function ``kspin.deep.train(config)``. This module is only run, never
imported: importing it would bind the name ``kspin.deep.train`` to the module."""

from kspin.deep.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
