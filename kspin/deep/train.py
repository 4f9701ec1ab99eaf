"""``python -m kspin.deep.train``: train PPO / PPO+H (see ``--help`` and docs/deep.md).

The Python API is the function ``kspin.deep.train(config)`` (defined in
``kspin.deep.run``); this module is the command-line entry point. Importing this module
makes Python bind ``kspin.deep.train`` to it, shadowing the function; the module is
therefore made callable, so ``kspin.deep.train(config)`` trains either way.
"""

from __future__ import annotations

import sys
import types

from kspin.deep.cli import main
from kspin.deep.run import train as _train


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        return _train(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

if __name__ == "__main__":
    raise SystemExit(main())
