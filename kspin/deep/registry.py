"""The algorithms by name, and the config of a run directory: what every tool above the
algorithms (the run driver, seed groups, sweeps, policies, the CLI) looks up. Importing this
module registers every algorithm of ``kspin/deep/algos/``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import kspin.deep.algos  # noqa: F401 (registers the algorithms)
from kspin.deep.algorithm import ALGORITHMS, ALIASES, Algorithm
from kspin.deep.checkpoint import CONFIG
from kspin.deep.config import ADDED_FIELDS, RunConfig


def algorithm_for(algo: str) -> type[Algorithm]:
    """The algorithm class named ``algo``."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo: got {algo!r}, accepted: one of {sorted(ALGORITHMS)}")
    return ALGORITHMS[algo]


def config_from_dict(d: dict[str, Any]) -> RunConfig:
    """A config from a ``config.json`` dict (its ``algo`` picks the class; PPO if absent)."""
    if not isinstance(d, dict):
        raise ValueError(f"config: got {type(d).__name__}, accepted: a JSON object")
    return algorithm_for(d.get("algo", "ppo")).config_class.from_dict(d)


def read_config(run_dir: Path, what: str = "run_dir") -> RunConfig:
    """The config of the run in ``run_dir``, or a ``ValueError`` naming ``what``."""
    cfg_path = Path(run_dir) / CONFIG
    if not cfg_path.exists():
        raise ValueError(f"{what}: {run_dir} has no {CONFIG}; accepted: a kspin.deep run "
                         "directory")
    try:
        d = json.loads(cfg_path.read_text())
        cfg = config_from_dict(d).validate(env=False)
    except (json.JSONDecodeError, UnicodeDecodeError, TypeError) as exc:
        raise ValueError(f"{what}: {cfg_path} is not a kspin config "
                         f"({type(exc).__name__}: {exc}); accepted: the config.json "
                         "a run wrote") from None
    except ValueError as exc:
        raise ValueError(f"{what}: {cfg_path}: {exc}") from None
    missing = sorted({f.name for f in dataclasses.fields(cfg)} - set(d) - set(ADDED_FIELDS)
                     - {"out"})
    if missing:  # a run writes every field: a missing one would silently take its default
        raise ValueError(f"{what}: {cfg_path} has no {missing}; accepted: the config.json a "
                         "run wrote (every field of its config)")
    return cfg




def algo_names() -> list[str]:
    """Every ``--algo`` name: the algorithms and their aliases."""
    return sorted([*ALGORITHMS, *ALIASES])


def resolve_algo(name: str) -> tuple[type[RunConfig], dict[str, Any]]:
    """``--algo`` name (or alias) -> (config class, the alias's field overrides)."""
    if name in ALIASES:
        base, overrides = ALIASES[name]
        return algorithm_for(base).config_class, dict(overrides)
    return algorithm_for(name).config_class, {}
