"""kspin.deep: the H-term (the K-spin Hamiltonian regulariser) at scale on Gymnasium tasks.

All seeds of a run train in one process as one batched computation. Entry points:

- ``kspin-train --env Hopper-v5 --algo ppo --lam 0.125 --k 16 --seeds 0 1 ...`` (or
  ``python -m kspin.deep.train ...``; ``--algo ppo | ddpg | ddpg-per | sac | dqn | dhn``);
- :func:`train` (``train(PPOConfig(...))``, ``train(DDPGConfig(...))``), :func:`load_policy`,
  the configs :class:`PPOConfig`, :class:`DDPGConfig`, :class:`DQNConfig`,
  :class:`DHNConfig`, :func:`hterm_objective`, :func:`tabular_policy` (DQN / DHN).

The names are imported when first used (PEP 562), so that ``import kspin.deep.stats`` or
``python -m kspin.deep.gaits`` does not first import the whole run driver.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "DDPGConfig": "kspin.deep.algos",
    "DHNConfig": "kspin.deep.algos",
    "DQNConfig": "kspin.deep.algos",
    "PPOConfig": "kspin.deep.algos",
    "hterm_objective": "kspin.deep.hterm",
    "load_policy": "kspin.deep.policy",
    "tabular_policy": "kspin.deep.policy",
    "train": "kspin.deep.run",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'kspin.deep' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
