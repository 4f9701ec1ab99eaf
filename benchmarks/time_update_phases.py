"""Where one kspin PPO update goes: rollout vs PPO update, for each ``torch_threads``.

Builds a PPO run (``kspin.deep.run.Run``; paper preset, Hopper-v5, 3 x 256 networks, 2048-step rollouts,
minibatches of 32) with ``--seeds`` seeds, runs ``--updates`` updates per thread count and
prints the median time of the rollout and of ``ppo_update`` (the first update is included;
run it on an otherwise idle machine).

    .venv/bin/python benchmarks/time_update_phases.py --seeds 8 --threads 1 2
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import kspin.deep.algos.ppo as trainer_mod
from kspin.deep import PPOConfig
from kspin.deep.run import Run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=8, help="seeds trained together (>= 1)")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch_threads values")
    p.add_argument("--updates", type=int, default=3, help="updates per thread count (>= 1)")
    a = p.parse_args()
    if a.seeds < 1 or a.updates < 1 or min(a.threads) < 1:
        raise SystemExit("--seeds, --updates, --threads: accepted: ints >= 1")
    plain_update = trainer_mod.ppo_update
    for threads in a.threads:
        cfg = PPOConfig(env_id="Hopper-v5", seeds=tuple(range(a.seeds)),
                        total_steps=2048 * a.updates, lam=0.0, eval_episodes=0, quiet=True,
                        torch_threads=threads).validate()
        times: dict[str, list[float]] = {"rollout": [], "update": []}
        with tempfile.TemporaryDirectory() as tmp:
            tr = Run(cfg.resolved(tmp), Path(tmp))
            plain_rollout = tr.algo.rollout

            def rollout(plain_rollout=plain_rollout, times=times):  # noqa: ANN001, ANN202
                t0 = time.perf_counter()
                out = plain_rollout()
                times["rollout"].append(time.perf_counter() - t0)
                return out

            def update(*args, times=times, **kwargs):  # noqa: ANN002, ANN003, ANN202
                t0 = time.perf_counter()
                out = plain_update(*args, **kwargs)
                times["update"].append(time.perf_counter() - t0)
                return out

            tr.algo.rollout = rollout
            trainer_mod.ppo_update = update
            try:
                for _ in range(a.updates):
                    tr.step()
            finally:
                trainer_mod.ppo_update = plain_update
                tr.close()
        r, u = statistics.median(times["rollout"]), statistics.median(times["update"])
        print(f"torch_threads={threads}, {a.seeds} seeds: rollout {r:.2f} s, update {u:.2f} s, "
              f"{2048 * a.seeds / (r + u):.0f} env steps/s (median of {a.updates})", flush=True)


if __name__ == "__main__":
    main()
