"""Sweep spec text for the tests of kspin.deep.sweep and benchmarks/campaign (a module with a
unique name on the tests' import path, so both test files take the one tiny spec)."""

from __future__ import annotations

TINY_BASE = """env = "Pendulum-v1"
total_steps = {steps}
n_steps = 64
minibatch_size = 32
update_epochs = 1
hidden_sizes = [8]
k = 4
eval_episodes = 1
checkpoint_every = 1
"""
"""A few-second PPO point: Pendulum, 64-step rollouts, one epoch, 8-unit networks."""


def tiny_spec(out: str, steps: int | str, extra_base: str = "", grid: str = "") -> str:
    """A spec of two seeds (0, 1) with :data:`TINY_BASE` (``extra_base``: more ``[base]``
    lines; ``grid``: the ``[grid]`` table's lines). ``out="{out}", steps="{steps}"`` gives
    a template for ``str.format``."""
    text = f'out = "{out}"\nseeds = [0, 1]\n[base]\n' + TINY_BASE.replace(
        "{steps}", str(steps)) + extra_base
    return text + (f"[grid]\n{grid}" if grid else "")
