"""The H-term inside Stable-Baselines3 (the optional extra ``kspin[sb3]``).

:class:`PPOH` is ``stable_baselines3.PPO`` with the H-term of eq. (17) added to each
minibatch's gradient, on kspin's buffer D2 built from SB3's own rollouts
(``docs/integrations.md``). Importing this package imports Stable-Baselines3; the rest of
kspin never does.
"""

from kspin.sb3.ppoh import PPOH, HTermSettings

__all__ = ["PPOH", "HTermSettings"]
