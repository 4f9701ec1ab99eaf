"""kspin.deep: PPO and PPO+H (the K-spin Hamiltonian H-term) on Gymnasium MuJoCo tasks.

All seeds of a run train in one process as one batched computation. Entry points:

- ``python -m kspin.deep.train --env Hopper-v5 --lam 0.125 --k 16 --seeds 0 1 ...``
- :func:`train` (``train(PPOConfig(...))``), :func:`load_policy`, :class:`PPOConfig`,
  :func:`hterm_objective`.
"""

from kspin.deep.config import PPOConfig
from kspin.deep.evaluate import load_policy
from kspin.deep.hterm import hterm_objective
from kspin.deep.trainer import train

__all__ = ["PPOConfig", "hterm_objective", "load_policy", "train"]
