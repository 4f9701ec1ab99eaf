"""Helpers of the kspin.deep tests (a module with a unique name, imported by the tests)."""

from __future__ import annotations

from typing import Any

from kspin.deep import PPOConfig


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


def register_toy_envs() -> None:
    """Register ``kspin-test/*`` envs: one whose constructor fails, one without a time limit,
    one with a 2-D observation, one whose state does not pickle (a lock attribute)."""
    import threading

    import gymnasium as gym
    import numpy as np

    class Toy(gym.Env):
        def __init__(self, obs_shape: tuple[int, ...] = (3,), lock: bool = False) -> None:
            self.observation_space = gym.spaces.Box(-1.0, 1.0, obs_shape, dtype=np.float64)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
            if lock:
                self.lock = threading.Lock()

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            super().reset(seed=seed)
            return self.np_random.uniform(-1, 1, self.observation_space.shape), {}

        def step(self, action):
            obs = self.np_random.uniform(-1, 1, self.observation_space.shape)
            return obs, float(np.asarray(action).sum()), False, False, {}

    def broken() -> gym.Env:
        raise ImportError("needs an extra this machine does not have")

    specs = {
        "kspin-test/Broken-v0": dict(entry_point=broken, max_episode_steps=50),
        "kspin-test/NoTimeLimit-v0": dict(entry_point=Toy),
        "kspin-test/Image-v0": dict(entry_point=lambda: Toy((2, 2)), max_episode_steps=50),
        "kspin-test/Unpicklable-v0": dict(entry_point=lambda: Toy(lock=True),
                                          max_episode_steps=50),
    }
    for env_id, kw in specs.items():
        if env_id not in gym.registry:
            gym.register(env_id, **kw)
