"""The algorithms of kspin.deep, each a module that plugs into the shared run machinery
(``kspin/deep/run.py``): its config class, one iteration, the state it checkpoints, its
policy. Importing this package registers them for ``--algo``.

- ``ppo`` (``kspin/deep/algos/ppo.py``): PPO and PPO+H, Algorithm 1, Table 6.
- ``ddpg`` and its alias ``ddpg-per`` (``kspin/deep/algos/ddpg.py``): DDPG, DDPG+PER and
  DDPG+H, Algorithm 2, Table 7.
- ``sac`` (``kspin/deep/algos/sac.py``): SAC and SAC+H (the H-term of eq. (17) on SAC's
  own stochastic actor; not in the paper).
- ``dqn`` (``kspin/deep/algos/dqn.py``) and ``dhn`` (``kspin/deep/algos/dhn.py``): the DQN
  baseline and the Hamiltonian policy network of Appendix I (Algorithm 3), on tabular tasks.
"""

from kspin.deep.algos.ddpg import DDPG, DDPGConfig
from kspin.deep.algos.dhn import DHN, DHNConfig
from kspin.deep.algos.dqn import DQN, DQNConfig
from kspin.deep.algos.ppo import PPO, PPOConfig
from kspin.deep.algos.sac import SAC, SACConfig

__all__ = ["DDPG", "DHN", "DQN", "PPO", "SAC", "DDPGConfig", "DHNConfig", "DQNConfig",
           "PPOConfig", "SACConfig"]
