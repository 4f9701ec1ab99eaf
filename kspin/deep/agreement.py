"""Cross-seed policy agreement of finished runs: do the seeds converge to one policy?

The paper's central claim (Sec. 1, Sec. 4) is that with the H-term training converges to one
"stationary" policy whatever the seed. Returns and gait labels are indirect; this measures
it directly (the definitions are :mod:`kspin.deep.stats`' ``probe_states``,
``pairwise_action_distance``, ``policy_disagreement`` and ``compare_agreement``;
docs/results.md, "Cross-seed policy agreement"):

1. **Probe states.** From every seed of every arm compared, its first deterministic test
   episode (episode 0 of the evaluation: ``env.reset(seed=derive_seed(seed, 4, 0))``, the
   seed's own final policy), ``per_episode`` states drawn uniformly without replacement.
   The states of all arms are pooled into one probe set, used for every arm: the states
   the trained policies actually reach, not those of one arm or one seed only.
2. **Actions.** Each seed's deterministic action on every probe state (raw observations
   through the seed's own final observation normalisation and actor, the Gaussian's mean
   clipped to the action bounds: the policy eval.json's returns come from).
3. **Distance.** Between two seeds, the root-mean-square difference of their actions per
   probe state, each action dimension in units of its range, averaged over the probe
   states (0 = the same actions everywhere, 1 = opposite bounds everywhere); an arm's
   disagreement is the mean over its pairs of seeds, and PPO+H against PPO is the ratio of
   the two, with a bootstrap CI over seeds.

``python -m kspin.deep.agreement --baseline ppo --out DIR ppo=RUN_DIR pph=RUN_DIR ...``
writes ``DIR/agreement.json`` (the comparisons) and ``DIR/agreement.npz`` (the probe states,
where each came from, every seed's actions: what recomputes the numbers without the
policies; read with ``allow_pickle=False``).
"""

from __future__ import annotations

import argparse
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.checkpoint import EVAL, atomic_write_bytes, atomic_write_json
from kspin.deep.config import RunConfig
from kspin.deep.divergence import describe
from kspin.deep.envs import STREAM_EVAL, action_bounds, derive_seed, make_env, obs_encoder
from kspin.deep.evaluate import Policy
from kspin.deep.policy import load_policy
from kspin.deep.registry import read_config
from kspin.deep.stats import (
    DEFAULT_RESAMPLES,
    compare_agreement,
    policy_disagreement,
    probe_states,
    uniform_disagreement,
)
from kspin.validation import invalid

PROBE_EPISODE = 0
"""The test episode of each seed whose states go into the probe set."""


def probe_episode_observations(run_dir: str | Path, seed: int,
                              episode: int = PROBE_EPISODE) -> np.ndarray:
    """``[T, obs_dim]`` raw observations of test episode ``episode`` of ``seed`` (the states
    its final deterministic policy acted in: the episode eval.json's return ``episode`` is
    from)."""
    return _episode_observations(read_config(Path(run_dir)), load_policy(run_dir, seed), seed,
                                 episode)


def _episode_observations(cfg: RunConfig, policy: Policy, seed: int,
                          episode: int) -> np.ndarray:
    """:func:`probe_episode_observations` with the run's config and the seed's policy."""
    env = make_env(cfg.env_id, cfg.env_kwargs)
    obs_dim, encode = obs_encoder(env.observation_space)
    if encode is not None:
        raise invalid("env_id", cfg.env_id, "a task with Box observations (the probe states are vectors)")
    t_max = cfg.resolved_max_episode_steps()
    obs, _ = env.reset(seed=derive_seed(seed, STREAM_EVAL, episode))
    seen = []
    for _ in range(t_max):
        x = np.asarray(obs, dtype=np.float64).reshape(obs_dim)
        seen.append(x)
        obs, _, term, trunc, _ = env.step(policy(x))
        if term or trunc:
            break
    env.close()
    return np.stack(seen)


def seed_actions(run_dir: str | Path, states: np.ndarray) -> np.ndarray:
    """``[n_seeds, P, act_dim]``: every seed's deterministic action on ``states [P,
    obs_dim]`` (clipped to the bounds), in the run's seed order."""
    return np.stack([policy(states) for policy in
                     _seed_policies(run_dir, read_config(Path(run_dir)))])


def _seed_policies(run_dir: str | Path, cfg: RunConfig) -> list[Policy]:
    """Every seed's final policy, in the run's seed order (each loaded once); a run with a
    seed whose training diverged is refused (it has no final policy to compare)."""
    ev_path = Path(run_dir) / EVAL
    if ev_path.is_file():
        try:
            per_seed = json.loads(ev_path.read_text()).get("seeds", {})
        except (OSError, ValueError, AttributeError):
            raise invalid("runs", str(ev_path), "a finished run's eval.json") from None
        hit = [r["diverged"] for r in per_seed.values()
               if isinstance(r, dict) and isinstance(r.get("diverged"), dict)]
        if hit:
            raise invalid("runs", str(run_dir), "runs whose seeds all finished ("
                          + "; ".join(describe(r) for r in hit) + ")")
    return [load_policy(run_dir, s) for s in cfg.seeds]


def measure(runs: Mapping[str, str | Path], baseline: str, per_episode: int = 50,
            n_resamples: int = DEFAULT_RESAMPLES, *, rng: int = 0
            ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The agreement of every arm of ``runs`` (name -> finished run directory, the same
    task) and each arm against ``baseline``.

    Returns:
        ``(report, arrays)``: the JSON report (per arm its disagreement; per other arm its
        :class:`kspin.deep.stats.AgreementComparison` against the baseline) and the arrays
        of ``agreement.npz``.
    """
    if baseline not in runs:
        raise invalid("baseline", baseline, f"one of the arms {sorted(runs)}")
    if len(runs) < 2:
        raise invalid("runs", sorted(runs), "at least two arms (a baseline and another)")
    names = list(runs)
    cfgs = {n: read_config(Path(runs[n])) for n in names}
    envs = {cfgs[n].env_id for n in names}
    if len(envs) != 1:
        raise invalid("runs", got=f"tasks {sorted(envs)}", accepted="runs of one task")
    env = make_env(cfgs[names[0]].env_id, cfgs[names[0]].env_kwargs)
    low, high, _ = action_bounds(env.action_space)
    env.close()
    policies = {n: _seed_policies(runs[n], cfgs[n]) for n in names}
    episodes, origin_arm, origin_seed = [], [], []
    for i, n in enumerate(names):
        for s, policy in zip(cfgs[n].seeds, policies[n], strict=True):
            episodes.append(_episode_observations(cfgs[n], policy, s, PROBE_EPISODE))
            origin_arm.append(i)
            origin_seed.append(s)
    states, from_episode = probe_states(episodes, per_episode, rng=rng)
    actions = {n: np.stack([policy(states) for policy in policies[n]]) for n in names}
    report: dict[str, Any] = {
        "env_id": cfgs[names[0]].env_id, "baseline": baseline,
        "probe": {"episode": PROBE_EPISODE, "per_episode": per_episode,
                  "n_states": int(len(states)), "rng": rng,
                  "from": "every seed of every arm: its test episode 0"},
        "distance": "mean over probe states of the RMS over action dimensions of the "
                    "difference of two seeds' deterministic actions, in units of each "
                    "dimension's range",
        "scale": {"independent_uniform": uniform_disagreement(len(low), rng=rng),
                  "what": "the disagreement of two policies acting independently and "
                          "uniformly at random on the action box (Monte Carlo, "
                          "kspin.deep.stats.uniform_disagreement)"},
        "arms": {n: {"run_dir": str(runs[n]), "seeds": list(cfgs[n].seeds),
                     "disagreement": policy_disagreement(actions[n], low, high)}
                 for n in names},
        "against_baseline": {},
    }
    for n in names:  # each comparison from the same seed: an arm's CI does not depend on
        if n != baseline:  # which arms come before it (as Table 2's comparisons)
            report["against_baseline"][n] = compare_agreement(
                actions[baseline], actions[n], low, high, n_resamples=n_resamples,
                rng=rng).to_dict()
    arrays = {"states": states, "origin_arm": np.asarray(origin_arm)[from_episode],
              "origin_seed": np.asarray(origin_seed)[from_episode],
              "arm_names": np.asarray(names), "low": np.asarray(low), "high": np.asarray(high),
              **{f"actions/{n}": actions[n].astype(np.float32) for n in names},
              **{f"seeds/{n}": np.asarray(cfgs[n].seeds) for n in names}}
    return report, arrays


def write(report: Mapping[str, Any], arrays: Mapping[str, np.ndarray], out: str | Path) -> None:
    """``out/agreement.json`` and ``out/agreement.npz``, atomically."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(out / "agreement.npz", buf.getvalue())
    atomic_write_json(out / "agreement.json", report)


def recompute(npz: str | Path, baseline: str, n_resamples: int = DEFAULT_RESAMPLES,
              rng: int = 0) -> dict[str, Any]:
    """The comparisons of an ``agreement.npz`` again, from its actions alone (no policies):
    ``{arm: AgreementComparison.to_dict()}`` against ``baseline``."""
    try:
        with np.load(npz, allow_pickle=False) as f:
            names = [str(n) for n in f["arm_names"]]
            if baseline not in names:
                raise invalid("baseline", baseline, f"one of the arms {names}")
            acts = {n: f[f"actions/{n}"].astype(np.float64) for n in names}
            low, high = f["low"], f["high"]
    except ValueError as exc:
        if "allow_pickle" not in str(exc):
            raise
        raise ValueError(f"npz: {npz} holds Python objects (a pickle), which are never "
                         "loaded; accepted: the agreement.npz kspin.deep.agreement wrote "
                         "(numbers only)") from None
    return {n: compare_agreement(acts[baseline], acts[n], low, high, n_resamples=n_resamples,
                                 rng=rng).to_dict() for n in names if n != baseline}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m kspin.deep.agreement",
                                description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", metavar="NAME=RUN_DIR",
                   help="finished run directories (or archived copies with policy.pt)")
    p.add_argument("--baseline", required=True, help="the NAME the others are compared with")
    p.add_argument("--out", required=True, help="directory for agreement.json / .npz")
    p.add_argument("--per-episode", type=int, default=50, help="probe states per test episode")
    p.add_argument("--n-resamples", type=int, default=DEFAULT_RESAMPLES)
    p.add_argument("--rng", type=int, default=0, help="seed of the probe draws and the bootstrap")
    a = p.parse_args(argv)
    runs = {}
    for item in a.runs:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            p.error(f"runs: got {item!r}, accepted: NAME=RUN_DIR")
        runs[name] = path
    try:
        report, arrays = measure(runs, a.baseline, a.per_episode, a.n_resamples, rng=a.rng)
    except ValueError as exc:
        p.error(str(exc))
    write(report, arrays, a.out)
    print(json.dumps({n: {"disagreement": v["disagreement"]} for n, v in report["arms"].items()}
                     | {f"{n}/ratio": v["ratio"] for n, v in report["against_baseline"].items()},
                     indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
