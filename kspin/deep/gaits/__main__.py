"""``python -m kspin.deep.gaits``: the command line of :mod:`kspin.deep.gaits.cli`."""

import sys

from kspin.deep.gaits.cli import main

sys.exit(main())
