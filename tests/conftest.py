"""Shared fixtures and hypothesis strategies for the tests."""

from __future__ import annotations

import os

import matplotlib
import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

matplotlib.use("Agg")

# Derandomised by default so that a run is reproducible (CI included); set
# HYPOTHESIS_PROFILE=explore to search new examples.
settings.register_profile("default", max_examples=40, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", max_examples=300, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

GAMMAS = (0.3, 0.7, 0.9, 0.99, 1.0)


@st.composite
def small_mdps(draw, gammas=GAMMAS, max_states: int = 4, max_actions: int = 3):
    """A random TabularMDP with S <= 4, A <= 3 (some sparse, some with terminal states)."""
    from kspin.exact import random_mdp

    S = draw(st.integers(1, max_states))
    A = draw(st.integers(1, max_actions))
    gamma = draw(st.sampled_from(gammas))
    seed = draw(st.integers(0, 2**32 - 1))
    n_terminal = draw(st.integers(0, S - 1))
    sparsity = draw(st.sampled_from([0.0, 0.5]))
    rng = np.random.default_rng(seed)
    return random_mdp(S, A, gamma, rng, n_terminal=n_terminal, sparsity=sparsity)


@st.composite
def logits_for(draw, mdp, scale: float = 2.0):
    seed = draw(st.integers(0, 2**32 - 1))
    return np.random.default_rng(seed).normal(scale=scale, size=(mdp.n_states, mdp.n_actions))
