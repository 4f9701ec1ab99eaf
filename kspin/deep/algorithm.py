"""The base every kspin.deep algorithm builds on, and the registry ``--algo`` names.

An algorithm is a subclass of :class:`Algorithm` in ``kspin/deep/algos/`` that supplies only
its own part: its config class, one iteration (collect data, update), the state it alone
holds, its deterministic action and its policy file; :func:`register` makes it an ``--algo``.
The run machinery (``kspin/deep/run.py``) never branches on the algorithm's name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from kspin.deep.config import RunConfig
from kspin.deep.envs import EnvSet

TIME_COLUMNS = ("time/elapsed_s", "charts/SPS")
"""Wall-clock columns of metrics.csv: the only ones that differ between identical runs."""


ActFn = Callable[[np.ndarray], np.ndarray]
"""Deterministic action of ``S`` seeds: raw observations ``[S, B, obs_dim]`` -> actions
``[S, B, act_dim]`` (float64, before clipping to the action bounds)."""


class Algorithm(ABC):
    """One algorithm's own part of a run of ``S`` seeds.

    The base builds the environments (``self.envs``, ``S x num_envs``, checkpointed by the
    run machinery) and sets ``self.device`` and ``self.update_threads`` from the config. A subclass sets :attr:`config_class`, the metric names, and implements
    :meth:`iterate`, :meth:`state_dict` / :meth:`load_state_dict` (what it alone holds:
    networks, optimisers, generators, buffers, running episodes), :meth:`act`,
    :meth:`policy_state` and :meth:`policy_act`.

    Args:
        cfg: a validated, resolved config of :attr:`config_class`.
        run_dir: the run directory (an algorithm may keep large arrays there).
    """

    config_class: ClassVar[type[RunConfig]]
    scalar_metrics: ClassVar[tuple[str, ...]] = ()
    """Columns of metrics.csv with one value per iteration (after the shared ones)."""
    per_seed_metrics: ClassVar[tuple[str, ...]] = ()
    """Columns with a value per seed: each gets a mean-over-seeds column and ``/seed_<s>``."""
    policy_description: ClassVar[str] = "deterministic"
    """What :meth:`act` is, for eval.json (e.g. ``deterministic (Gaussian mean)``)."""
    loss_metrics: ClassVar[tuple[str, ...]] = ()
    """Per-seed metrics that are losses: a non-finite one means the seed diverged
    (``kspin/deep/divergence.py``)."""
    gradient_metrics: ClassVar[tuple[str, ...]] = ()
    """Per-seed metrics that are gradient statistics (e.g. a pre-clipping norm), likewise."""

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        self.device = torch.device(cfg.device)
        self.update_threads = cfg.resolved_torch_threads
        """Intra-op threads of the gradient updates (the algorithm sets them)."""
        self.t_max = cfg.resolved_max_episode_steps()
        self.envs = EnvSet(cfg.env_id, cfg.seeds, cfg.num_envs, self.t_max, cfg.env_kwargs)
        self.metric_counts: dict[str, np.ndarray] = {}
        """Set by :meth:`iterate` where a per-seed metric averages a number of updates that
        may be 0 (its NaN then means "no update", not a divergence): metric -> counts ``[S]``."""

    @property
    def stopped(self) -> np.ndarray:
        """bool ``[S]``: seeds whose training stopped (diverged); their envs are not stepped,
        and an algorithm may skip their other work."""
        return self.envs.stopped

    def seed_tensors(self) -> list[torch.Tensor]:
        """The tensors with the seed on axis 0 whose finiteness is checked after each
        iteration: by default every parameter of every network the algorithm holds."""
        return [p for m in vars(self).values() if isinstance(m, torch.nn.Module)
                for p in m.parameters()]

    @abstractmethod
    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """Run iteration ``iteration`` (1-based): ``cfg.iteration_steps`` env steps per seed
        and the updates that go with them. Returns the scalar metrics and the per-seed
        metrics (arrays ``[S]``) named in :attr:`scalar_metrics` / :attr:`per_seed_metrics`."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything of the algorithm's that the rest of the run depends on (not the envs)."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def before_checkpoint(self, final: bool) -> None:  # noqa: B027 (optional hook)
        """Called before each checkpoint is written (e.g. to flush arrays kept on disk)."""

    def final_evaluation(self) -> dict[str, Any]:
        """Sections the algorithm adds to eval.json after the shared test episodes (e.g. the
        exact scores of a tabular policy); the default adds none."""
        return {}

    @abstractmethod
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        """The deterministic policy of every seed (an :data:`ActFn`)."""

    @abstractmethod
    def policy_state(self) -> dict[str, Any]:
        """What ``policy.pt`` holds besides the config: tensors, numbers and plain containers
        only, so that it loads with ``torch.load(weights_only=True)``."""

    @classmethod
    @abstractmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        """The deterministic policy of one seed (``S = 1``) from a ``policy.pt`` state."""

    def close(self) -> None:
        """Close the environments."""
        self.envs.close()


# ---------------------------------------------------------------------------------- registry
ALGORITHMS: dict[str, type[Algorithm]] = {}
"""``--algo`` name -> algorithm class (filled by ``kspin.deep.algos``)."""
ALIASES: dict[str, tuple[str, dict[str, Any]]] = {}
"""``--algo`` alias -> (algorithm name, field overrides), e.g. ``ddpg-per``."""


def register(cls: type[Algorithm], aliases: dict[str, dict[str, Any]] | None = None
             ) -> type[Algorithm]:
    """Make ``cls`` available as ``--algo <cls.config_class.algo>`` (and its aliases)."""
    ALGORITHMS[cls.config_class.algo] = cls
    for alias, overrides in (aliases or {}).items():
        ALIASES[alias] = (cls.config_class.algo, overrides)
    return cls


def metric_columns(algo: type[Algorithm], seeds: tuple[int, ...]) -> list[str]:
    """The columns of metrics.csv, in order."""
    cols = ["update", "global_step", "env_steps_total", *TIME_COLUMNS, *algo.scalar_metrics]
    for name in algo.per_seed_metrics:
        cols.append(name)
        cols.extend(f"{name}/seed_{s}" for s in seeds)
    return cols

