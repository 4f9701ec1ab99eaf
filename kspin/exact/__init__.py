"""kspin.exact: the K-spin Hamiltonian of tabular MDPs, exactly."""

from . import lq, variance  # submodules: Theorem 2 / Appendix E studies
from .bellman import ValueIterationResult, bellman_optimality, greedy_policy, value_iteration
from .examples import blackmailer, optimal_stopping, shortest_path
from .frozenlake import frozenlake
from .gradients import GRAD_METHODS, corollary1_tail_bound, grad_hamiltonian, policy_gradient
from .gridworld import GridworldEnv, draw_gridworld, gridworld
from .gridworld import register as _register_envs
from .hamiltonian import (
    densities,
    hamiltonian,
    hamiltonian_limit,
    horizon_for,
    path_count,
    state_hamiltonian,
    truncation_bound,
)
from .lq import LQSystem
from .mdp import TabularMDP, random_mdp, softmax_policy, validate_logits, validate_policy
from .values import occupancy, q_value, value
from .variance import appendix_e_study, variance_study

_register_envs()

__all__ = [
    "LQSystem",
    "appendix_e_study",
    "lq",
    "variance",
    "variance_study",
    "GridworldEnv",
    "ValueIterationResult",
    "bellman_optimality",
    "blackmailer",
    "draw_gridworld",
    "frozenlake",
    "greedy_policy",
    "gridworld",
    "optimal_stopping",
    "shortest_path",
    "value_iteration",
    "GRAD_METHODS",
    "TabularMDP",
    "corollary1_tail_bound",
    "densities",
    "grad_hamiltonian",
    "hamiltonian",
    "hamiltonian_limit",
    "horizon_for",
    "occupancy",
    "path_count",
    "policy_gradient",
    "q_value",
    "random_mdp",
    "softmax_policy",
    "state_hamiltonian",
    "truncation_bound",
    "validate_logits",
    "validate_policy",
    "value",
]
