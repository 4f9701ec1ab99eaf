"""kspin: the quantum K-spin Hamiltonian regularizer (H-term) for reinforcement learning.

``kspin.exact`` is the exact tabular sandbox; ``kspin.deep`` the deep-RL algorithms.
Importing ``kspin`` registers the Gymnasium env ``kspin/Gridworld-v0``.
"""

from . import exact  # noqa: F401  (registers kspin/Gridworld-v0)

__version__ = "0.1.0"
