"""A digest of what the simulator computes for the campaign's six tasks, to compare stacks.

Each task takes 1,000 steps of uniform random actions (``numpy.random.default_rng(0)``,
``env.reset(seed=0)``, after an episode's end ``reset(seed=t)``); the digest is the SHA-256
of every observation and reward, bit for bit. Run it under two MuJoCo (or numpy) versions
on one machine: equal digests mean the simulator computes the same numbers there, so the
stack change cannot move a run through its physics (the networks' torch arithmetic is
another matter: ``tests/deep/data/fingerprint.json``).

    python benchmarks/campaign/sim_digest.py
    PYTHONPATH=/tmp/other-mujoco python benchmarks/campaign/sim_digest.py
"""

from __future__ import annotations

import hashlib
import json

import gymnasium as gym
import mujoco
import numpy as np

TASKS = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5", "Swimmer-v5", "Humanoid-v5")


def digest(env_id: str, steps: int = 1000) -> str:
    """The first 16 hex digits of the SHA-256 of ``steps`` random-action steps' outputs."""
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    h = hashlib.sha256()
    for t in range(steps):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        h.update(np.asarray(obs).tobytes())
        h.update(np.float64(reward).tobytes())
        if terminated or truncated:
            env.reset(seed=t)
    env.close()
    return h.hexdigest()[:16]


if __name__ == "__main__":
    print(json.dumps({"mujoco": mujoco.__version__, "numpy": np.__version__,
                      **{task: digest(task) for task in TASKS}}, indent=1))
