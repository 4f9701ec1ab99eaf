"""The trained policies of a finished run, read from its ``policy.pt`` (any algorithm; a
seed-grouped run's groups included): :func:`load_policy` and, for the tabular algorithms,
:func:`tabular_policy`. Both load with ``torch.load(weights_only=True)``: a policy file holds
tensors, numbers and plain containers only, so reading one from someone else cannot run
code."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kspin.deep.checkpoint import POLICY, load_policy_file
from kspin.deep.envs import action_bounds, make_env, obs_encoder
from kspin.deep.evaluate import Policy
from kspin.deep.registry import algorithm_for, read_config
from kspin.deep.seed_groups import policy_act as grouped_policy_act
from kspin.deep.tabular import TabularAlgorithm
from kspin.validation import invalid


def load_policy(run_dir: str | Path, seed: int) -> Policy:
    """The trained deterministic policy of run seed ``seed`` in ``run_dir``, any algorithm.

    Reads ``policy.pt`` (written at the end of a run) with ``torch.load(weights_only=True)``:
    a policy file holds tensors, numbers and plain containers only, so loading one from
    someone else cannot run code. An unfinished run has no policy file (its checkpoint is
    read only by ``--resume``).
    """
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if seed not in cfg.seeds:
        raise ValueError(f"seed: got {seed}, accepted: one of the run's seeds {list(cfg.seeds)}")
    path = run_dir / POLICY
    if not path.exists():
        raise ValueError(f"run_dir: {run_dir} has no {POLICY} (the run has not finished); "
                         "accepted: a finished run directory (resume an unfinished one with "
                         f"--resume {run_dir})")
    state = load_policy_file(path)
    _check_own(state, cfg, path)
    env = make_env(cfg.env_id, cfg.env_kwargs)
    obs_dim, encode = obs_encoder(env.observation_space)
    low, high, act_dim = action_bounds(env.action_space)
    env.close()
    try:
        if cfg.seed_groups > 1:
            act = grouped_policy_act(cfg, state, seed, obs_dim, act_dim)
        else:
            act = algorithm_for(cfg.algo).policy_act(cfg, state, cfg.seeds.index(seed),
                                                     obs_dim, act_dim)
    except (KeyError, IndexError, TypeError, AttributeError, RuntimeError) as exc:
        raise invalid("policy", str(path), f"the {POLICY} a finished {cfg.algo} run of this "
                      f"config writes (its networks do not fit: {type(exc).__name__}: "
                      f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    return Policy(act, low, high, encode)


def _check_own(state: object, cfg: object, path: Path) -> None:
    """Refuse a policy file that is not a dict, or whose recorded config is another run's
    setup than the directory's config.json (a policy.pt copied from elsewhere)."""
    from kspin.deep.results import differing_keys

    if not isinstance(state, dict):
        raise invalid("policy", str(path), f"a {POLICY} holding a dict of the run's networks",
                      got=f"{str(path)!r} (a {type(state).__name__})")
    theirs = state.get("config")
    keys = (differing_keys(cfg.to_dict(), theirs)  # type: ignore[attr-defined]
            if isinstance(theirs, dict) else [])
    if keys:
        raise invalid("policy", str(path), f"the {POLICY} of the run whose config.json is "
                      f"beside it (this one was written by another setup: {', '.join(keys[:4])}"
                      " differ)")


def tabular_policy(run_dir: str | Path, seed: int) -> np.ndarray:
    """The trained network's policy on every state, ``pi [S, A]`` (float64, rows sum to 1),
    of run seed ``seed`` of the finished DQN or DHN run in ``run_dir`` (DHN: the softmax;
    DQN: greedy, ties split evenly). Reads ``policy.pt`` with ``weights_only=True``."""
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if seed not in cfg.seeds:
        raise invalid("seed", seed, f"one of the run's seeds {list(cfg.seeds)}")
    algo = algorithm_for(cfg.algo)
    if not issubclass(algo, TabularAlgorithm):
        raise invalid("run_dir", str(run_dir), "a run of a tabular algorithm (dqn or dhn)")
    path = run_dir / POLICY
    if not path.exists():
        raise invalid("run_dir", str(run_dir), f"a finished run directory (with {POLICY})")
    state = load_policy_file(path)
    env = make_env(cfg.env_id, cfg.env_kwargs)
    n_obs = int(env.observation_space.n)
    env.close()
    return algo.policy_table(cfg, state, cfg.seeds.index(seed), n_obs)
