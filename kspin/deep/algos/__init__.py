"""The algorithms of kspin.deep, each a module that plugs into the shared run machinery
(``kspin/deep/run.py``): its config class, one iteration, the state it checkpoints, its
policy. Importing this package registers them for ``--algo``.

- ``ppo`` (``kspin/deep/algos/ppo.py``): PPO and PPO+H, Algorithm 1, Table 6.
"""

from kspin.deep.algos.ppo import PPO, PPOConfig

__all__ = ["PPO", "PPOConfig"]
