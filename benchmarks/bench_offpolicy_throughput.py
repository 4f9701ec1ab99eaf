"""Throughput: kspin's batched DDPG or SAC against Stable-Baselines3's, one process per seed.

For each seed count S (default 1, 8, 20) on HalfCheetah-v5, both sides do the same work:
S seeds x ``--steps`` env steps, one gradient step per env step after ``--learning-starts``
random steps (100, SB3's default, so that almost every measured step carries an update).
``--algo ddpg`` (default): Table 7's settings, 3 x 256 ReLU actor and critic, batch 64, Adam
5e-4, tau 1e-3, gamma 0.995, Gaussian exploration noise 0.1. ``--algo sac``: SB3's SAC
settings (kspin's ``--preset sb3``): 2 x 256 ReLU actor and twin critics, batch 256, Adam
3e-4, tau 0.005, gamma 0.99, the entropy coefficient learnt. kspin runs all S seeds in one
process (``kspin.deep.run.Run``, ``torch_threads=--kspin-threads``); SB3 runs S processes
at once with one torch thread each, sharing the cores. The clock runs from a barrier (every
worker built) to the end of the last worker. Aggregate env steps/s = S * steps / that
time. kspin's algorithm with the H-term (K=16, lam=2^-3) at 8 seeds is timed beside it.
``--repeats N`` measures everything N times, interleaved, and reports each ratio's median
(a ratio is always taken within one repetition).

    .venv/bin/python benchmarks/bench_offpolicy_throughput.py --repeats 3 \
        --out docs/results/throughput_ddpg.json
    .venv/bin/python benchmarks/bench_offpolicy_throughput.py --algo sac --seed-counts 1 8 \
        --repeats 3 --out docs/results/throughput_sac.json

Needs ``stable-baselines3`` (the ``bench`` extra). Compare ratios measured in one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness import (
    add_kspin_args,
    add_worker_args,
    barrier,
    check_kspin_args,
    kinds_of,
    machine,
    ratio_table,
    run_workers,
)

from kspin.deep.checkpoint import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
ENV = "HalfCheetah-v5"
LEARNING_STARTS = 100
SETTINGS = {"ddpg": "3x256 ReLU actor and critic, batch 64, Adam 5e-4, tau 1e-3, gamma 0.995, "
                    "noise 0.1",
            "sac": "SB3's SAC: 2x256 ReLU actor and twin critics, batch 256, Adam 3e-4, tau "
                   "0.005, gamma 0.99, entropy coefficient learnt"}


def worker_kspin(algo: str, seeds: int, steps: int, lam: float, threads: int, ready: Path,
                 go: Path, result: Path, first_seed: int = 0, precision: str = "fp32") -> None:
    from kspin.deep import DDPGConfig
    from kspin.deep.algos import SACConfig
    from kspin.deep.run import Run

    cfg_cls = SACConfig if algo == "sac" else DDPGConfig
    cfg = cfg_cls(env_id=ENV, seeds=tuple(range(first_seed, first_seed + seeds)),
                  precision=precision, total_steps=steps, lam=lam,
                  k=16, learning_starts=LEARNING_STARTS, steps_per_iteration=steps,
                  eval_episodes=0, quiet=True, torch_threads=threads).validate()
    with tempfile.TemporaryDirectory() as tmp:
        run = Run(cfg.resolved(tmp), Path(tmp))
        t0 = barrier(ready, go)
        run.step()
        t1 = time.time()
    result.write_text(json.dumps({"start": t0, "end": t1, "steps": steps * seeds}))


def worker_sb3(algo: str, seed: int, steps: int, ready: Path, go: Path, result: Path) -> None:
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, SAC
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    env = gym.make(ENV)
    a = env.action_space
    if algo == "sac":  # SB3's defaults: 2 x 256, batch 256, Adam 3e-4, tau 0.005, auto alpha
        model = SAC("MlpPolicy", env, learning_starts=LEARNING_STARTS, seed=seed,
                    device="cpu", verbose=0)
    else:
        noise = NormalActionNoise(np.zeros(a.shape), 0.1 * (a.high - a.low) / 2)
        model = DDPG(
            "MlpPolicy", env, learning_rate=5e-4, buffer_size=1_000_000,
            learning_starts=LEARNING_STARTS, batch_size=64, tau=1e-3, gamma=0.995,
            train_freq=1, gradient_steps=1, action_noise=noise, seed=seed, device="cpu",
            verbose=0, policy_kwargs=dict(net_arch=dict(pi=[256, 256, 256],
                                                        qf=[256, 256, 256])),
        )
    t0 = barrier(ready, go)
    model.learn(total_timesteps=steps)
    t1 = time.time()
    result.write_text(json.dumps({"start": t0, "end": t1, "steps": steps}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algo", choices=["ddpg", "sac"], default="ddpg")
    p.add_argument("--seed-counts", type=int, nargs="+", default=[1, 8, 20])
    p.add_argument("--steps", type=int, default=2000, help="env steps per seed")
    p.add_argument("--out", type=Path, default=None,
                   help="default: docs/results/throughput_<algo>.json")
    add_kspin_args(p)
    add_worker_args(p)
    a = p.parse_args()
    if a.worker == "kspin":
        worker_kspin(a.algo, a.seeds, a.steps, a.lam, a.kspin_threads, a.ready, a.go,
                     a.result, a.seed, a.precision)
        return
    if a.worker == "sb3":
        worker_sb3(a.algo, a.seed, a.steps, a.ready, a.go, a.result)
        return
    out_path = a.out or ROOT / f"docs/results/throughput_{a.algo}.json"
    extra, name = ("--algo", a.algo), a.algo.upper()
    if a.steps <= LEARNING_STARTS:
        raise SystemExit(f"--steps: accepted: an int > {LEARNING_STARTS} (the warm-up)")
    check_kspin_args(a)

    import stable_baselines3
    import torch

    rows = []
    for rep in range(a.repeats):
        for s in a.seed_counts:
            for kind in kinds_of(a):
                r = run_workers(__file__, kind, s, a.steps, threads=a.kspin_threads, extra=extra,
                                groups=a.kspin_groups, precision=a.kspin_precision)
                r["repeat"] = rep
                rows.append(r)
                print(f"[{rep}] {kind:12s} S={s:2d}: {r['wall_s']:7.1f} s, "
                      f"{r['aggregate_sps']:7.0f} steps/s", flush=True)
        h8 = run_workers(__file__, "kspin", 8, a.steps, lam=0.125, threads=a.kspin_threads,
                         extra=extra,
                         precision=a.kspin_precision)
        h8["repeat"] = rep
        rows.append(h8)
        print(f"[{rep}] kspin {name}+H S=8: {h8['wall_s']:.1f} s", flush=True)

    table, h_ratios = ratio_table(rows, a.seed_counts, a.repeats)
    out = {
        "command": " ".join([os.path.relpath(sys.executable, ROOT), *sys.argv]),
        "machine": machine(),
        "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__,
                     "python": platform.python_version()},
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "algo": a.algo,
        "settings": f"{ENV}, {SETTINGS[a.algo]}, learning_starts {LEARNING_STARTS}, 1 gradient "
                    f"step per env step; kspin torch_threads {a.kspin_threads}, precision "
                    f"{a.kspin_precision}, seed groups {a.kspin_groups}, SB3 1 torch thread "
                    "per process",
        "repeats": a.repeats,
        "runs": rows,
        "table": table,
        "hterm_time_ratios_8_seeds": h_ratios,
        "hterm_time_ratio_8_seeds_median": statistics.median(h_ratios) if h_ratios else None,
    }
    out_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_path, json.dumps(out, indent=2) + "\n")
    print(json.dumps(table, indent=2))
    print(f"{name}+H / {name} time at 8 seeds (median):", out["hterm_time_ratio_8_seeds_median"])


if __name__ == "__main__":
    main()
