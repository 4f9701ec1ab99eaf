"""Helpers of the kspin.deep tests (a module with a unique name, imported by the tests)."""

from __future__ import annotations

from typing import Any

from kspin.deep.config import PPOConfig


def tiny_config(**overrides: Any) -> PPOConfig:
    """A few-second Hopper run: 64-step rollouts, 2 epochs, 16-unit networks."""
    base: dict[str, Any] = dict(
        env_id="Hopper-v5",
        seeds=(0,),
        total_steps=192,
        n_steps=64,
        minibatch_size=32,
        update_epochs=2,
        hidden_sizes=(16, 16),
        k=4,
        lam=0.125,
        eval_episodes=1,
        checkpoint_every=0,
        quiet=True,
    )
    base.update(overrides)
    return PPOConfig(**base)
