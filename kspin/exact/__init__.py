"""kspin.exact: the K-spin Hamiltonian of tabular MDPs, exactly."""

from .bellman import (
    TIE_TOL,
    ContractionEstimate,
    FixedPoint,
    FixedPointSet,
    ValueIterationResult,
    bellman_optimality,
    bellman_q,
    contraction_factor,
    fixed_points,
    greedy_mask,
    greedy_policy,
    greedy_sets,
    iteration_ratios,
    tie_policy,
    value_iteration,
)
from .examples import blackmailer, optimal_stopping, shortest_path, stopping_continue_radii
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
from .mdp import TabularMDP, random_mdp, softmax_policy, validate_logits, validate_policy
from .regularized import (
    H_READINGS,
    RegularizedResult,
    optimal_state_hamiltonian,
    regularized_fixed_points,
    regularized_q,
    regularized_value_iteration,
)
from .values import occupancy, q_value, value

_register_envs()

# Heavier studies load on first use (PEP 562), so that ``import kspin`` stays fast:
# ``symbolic`` (sympy), ``lq`` (Theorem 2 / Corollaries 2-3), ``variance`` (Appendix E).
# The audit of the paper's claims that reports them is paper_figs/claims.py.
_LAZY_MODULES = ("symbolic", "lq", "variance")
_LAZY_NAMES = {"LQSystem": "lq", "appendix_e_study": "variance", "variance_study": "variance"}


def __getattr__(name: str):
    import importlib

    if name in _LAZY_MODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _LAZY_NAMES:
        return getattr(importlib.import_module(f".{_LAZY_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "TIE_TOL",
    "ContractionEstimate",
    "FixedPoint",
    "FixedPointSet",
    "contraction_factor",
    "fixed_points",
    "greedy_mask",
    "greedy_sets",
    "iteration_ratios",
    "tie_policy",
    "H_READINGS",
    "RegularizedResult",
    "optimal_state_hamiltonian",
    "regularized_fixed_points",
    "regularized_q",
    "regularized_value_iteration",
    "symbolic",
    "LQSystem",
    "appendix_e_study",
    "lq",
    "variance",
    "variance_study",
    "GridworldEnv",
    "ValueIterationResult",
    "bellman_optimality",
    "bellman_q",
    "blackmailer",
    "draw_gridworld",
    "frozenlake",
    "greedy_policy",
    "gridworld",
    "optimal_stopping",
    "shortest_path",
    "stopping_continue_radii",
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
