"""Throughput: kspin's batched PPO against Stable-Baselines3 PPO, one process per seed.

For each seed count S (default 1, 4, 8, 20) on Hopper-v5 with 3 x 256 tanh networks, both
sides do the same work: S seeds x ``--steps`` env steps, rollouts of 2048, minibatches of
32, 10 epochs, observation and reward normalisation, Adam 3e-4. kspin runs all S seeds in
one process (``kspin.deep.run.Run``, ``torch_threads=--kspin-threads``: intra-op
threads of its update; 2 = both cores here); SB3 runs S processes at once with one torch
thread each, sharing the cores. Every worker builds its model and environments, then
waits at a barrier; the clock runs from the barrier to the end of the last worker's
``learn()``. Aggregate env steps/s = S * steps / that time. kspin PPO+H (K=16, lam=2^-3)
at 8 seeds is timed beside it for the PPO+H / PPO time ratio. ``--repeats N`` measures
everything N times, interleaved (kspin, SB3, kspin, SB3, ...), and reports each ratio's
median over the repetitions (a ratio is always taken within one repetition).

    .venv/bin/python benchmarks/bench_ppo_throughput.py --repeats 3 \
        --out docs/results/throughput.json

The numbers depend on the machine and on what else runs on it: compare ratios measured in
the same run only. Needs ``stable-baselines3`` (the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness import (
    add_kspin_args,
    add_worker_args,
    check_kspin_args,
    kinds_of,
    machine,
    ratio_table,
    run_workers,
)
from harness import barrier as _barrier

from kspin.deep.checkpoint import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def worker_kspin(seeds: int, steps: int, lam: float, threads: int, ready: Path, go: Path,
                 result: Path, first_seed: int = 0, precision: str = "fp32") -> None:
    from kspin.deep import PPOConfig
    from kspin.deep.run import Run

    cfg = PPOConfig(env_id="Hopper-v5", seeds=tuple(range(first_seed, first_seed + seeds)),
                    precision=precision, total_steps=steps, lam=lam,
                    k=16, eval_episodes=0, quiet=True, torch_threads=threads).validate()
    with tempfile.TemporaryDirectory() as tmp:
        tr = Run(cfg.resolved(tmp), Path(tmp))
        t0 = _barrier(ready, go)
        while tr.update < cfg.num_updates:
            tr.step()
        t1 = time.time()
    result.write_text(json.dumps({"start": t0, "end": t1, "steps": steps * seeds}))


def worker_sb3(seed: int, steps: int, ready: Path, go: Path, result: Path) -> None:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    env = VecNormalize(make_vec_env("Hopper-v5", n_envs=1, seed=seed), norm_obs=True,
                       norm_reward=True, clip_obs=10.0, clip_reward=10.0, gamma=0.99)
    model = PPO(
        "MlpPolicy", env, learning_rate=3e-4, n_steps=2048, batch_size=32, n_epochs=10,
        gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5,
        max_grad_norm=0.5, seed=seed, device="cpu", verbose=0,
        policy_kwargs=dict(net_arch=dict(pi=[256, 256, 256], vf=[256, 256, 256]),
                           activation_fn=torch.nn.Tanh, log_std_init=0.0),
    )
    t0 = _barrier(ready, go)
    model.learn(total_timesteps=steps)
    t1 = time.time()
    result.write_text(json.dumps({"start": t0, "end": t1, "steps": steps}))


def run_group(kind: str, seeds: int, steps: int, lam: float = 0.0, threads: int = 1,
              groups: int = 1, precision: str = "fp32") -> dict:
    """One measurement: kspin in one process (or in seed groups), or SB3 in one process
    per seed."""
    return run_workers(__file__, kind, seeds, steps, lam, threads, groups, precision)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seed-counts", type=int, nargs="+", default=[1, 4, 8, 20])
    p.add_argument("--steps", type=int, default=4096, help="env steps per seed (x2048)")
    p.add_argument("--out", type=Path, default=ROOT / "docs/results/throughput.json")
    add_kspin_args(p)
    add_worker_args(p)
    a = p.parse_args()
    if a.worker == "kspin":
        worker_kspin(a.seeds, a.steps, a.lam, a.kspin_threads, a.ready, a.go, a.result,
                     a.seed, a.precision)
        return
    if a.worker == "sb3":
        worker_sb3(a.seed, a.steps, a.ready, a.go, a.result)
        return
    if a.steps < 2048 or a.steps % 2048:
        raise SystemExit("--steps: accepted: a multiple of 2048 (one rollout)")
    check_kspin_args(a)

    import stable_baselines3
    import torch

    rows = []
    for rep in range(a.repeats):
        for s in a.seed_counts:
            for kind in kinds_of(a):
                r = run_group(kind, s, a.steps, threads=a.kspin_threads, groups=a.kspin_groups,
                              precision=a.kspin_precision)
                r["repeat"] = rep
                rows.append(r)
                print(f"[{rep}] {kind:12s} S={s:2d}: {r['wall_s']:7.1f} s, "
                      f"{r['aggregate_sps']:7.0f} steps/s", flush=True)
        h8 = run_group("kspin", 8, a.steps, lam=0.125, threads=a.kspin_threads,
                       precision=a.kspin_precision)
        h8["repeat"] = rep
        rows.append(h8)
        print(f"[{rep}] kspin PPO+H S=8: {h8['wall_s']:.1f} s", flush=True)

    table, h_ratios = ratio_table(rows, a.seed_counts, a.repeats)
    out = {
        "command": " ".join([sys.executable, *sys.argv]),
        "machine": machine(),
        "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__,
                     "python": platform.python_version()},
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "settings": "Hopper-v5, 3x256 tanh actor and critic, n_steps 2048, minibatch 32, "
                    f"10 epochs, obs+reward normalisation; kspin torch_threads "
                    f"{a.kspin_threads}, precision {a.kspin_precision}, seed groups "
                    f"{a.kspin_groups}, SB3 1 torch thread per process",
        "repeats": a.repeats,
        "runs": rows,
        "table": table,
        "hterm_time_ratios_8_seeds": h_ratios,
        "hterm_time_ratio_8_seeds_median": statistics.median(h_ratios) if h_ratios else None,
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out, json.dumps(out, indent=2) + "\n")
    print(json.dumps(table, indent=2))
    print("PPO+H / PPO time at 8 seeds (median):", out["hterm_time_ratio_8_seeds_median"])


if __name__ == "__main__":
    main()
