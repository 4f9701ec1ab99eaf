"""kspin.deep: the H-term (the K-spin Hamiltonian regulariser) at scale on Gymnasium tasks.

All seeds of a run train in one process as one batched computation. Entry points:

- ``python -m kspin.deep.train --env Hopper-v5 --algo ppo --lam 0.125 --k 16 --seeds 0 1 ...``
  (``--algo ppo | ddpg | ddpg-per | dqn | dhn``);
- :func:`train` (``train(PPOConfig(...))``, ``train(DDPGConfig(...))``), :func:`load_policy`,
  the configs :class:`PPOConfig`, :class:`DDPGConfig`, :class:`DQNConfig`,
  :class:`DHNConfig`, :func:`hterm_objective`, :func:`tabular_policy` (DQN / DHN).
"""

from kspin.deep.algos import DDPGConfig, DHNConfig, DQNConfig, PPOConfig
from kspin.deep.hterm import hterm_objective
from kspin.deep.run import load_policy, train
from kspin.deep.tabular import tabular_policy

__all__ = ["DDPGConfig", "DHNConfig", "DQNConfig", "PPOConfig", "hterm_objective",
           "load_policy", "tabular_policy", "train"]
