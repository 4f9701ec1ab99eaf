"""The six MuJoCo tasks' models are the ones every campaign point trained on.

HalfCheetah-v5's XML sets its total mass with ``<compiler settotalmass="14"/>``, which
MuJoCo 4.1 deprecates (the warning every HalfCheetah env prints: "will be removed in a
future release"). A MuJoCo without it would compile a cheetah of another mass, silently
changing the task under every HalfCheetah result; this test fails first.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

# Total body mass (sum of mjModel.body_mass) and physics timestep under Gymnasium 1.4.0 and
# MuJoCo 4.1.0, the stack of the Table 2 campaign (docs/results.md).
MODELS = {
    "Swimmer-v5": (106.81415022205297, 0.01),
    "Hopper-v5": (15.820013405927003, 0.002),
    "Walker2d-v5": (23.67713663255508, 0.002),
    "HalfCheetah-v5": (14.0, 0.01),
    "Ant-v5": (0.9108800827073915, 0.01),
    "Humanoid-v5": (42.11603049212989, 0.003),
}


@pytest.mark.parametrize("env_id", sorted(MODELS))
def test_task_model_has_the_campaigns_mass_and_timestep(env_id: str) -> None:
    env = gym.make(env_id)
    try:
        model = env.unwrapped.model  # type: ignore[attr-defined]
        mass, timestep = MODELS[env_id]
        assert float(model.body_mass.sum()) == pytest.approx(mass, rel=1e-9), env_id
        assert float(model.opt.timestep) == timestep
    finally:
        env.close()
