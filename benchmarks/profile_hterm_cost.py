"""Where PPO+H's extra time goes: one iteration of PPO and of PPO+H under cProfile.

The paper preset (Hopper-v5, 3 x 256 tanh, minibatches of 32, 10 epochs), ``--seeds`` seeds
in one process on one thread, lam 0 and lam 2^-3 (K = 16, B' = 2 D2 windows per minibatch),
one warm-up iteration, then one profiled iteration each; prints the top functions by own
time. Run it with background runs paused::

    benchmarks/deep_paused.sh .venv/bin/python benchmarks/profile_hterm_cost.py \\
        > docs/results/profile/hterm_cost.txt
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

from kspin.deep import PPOConfig
from kspin.deep.run import Run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--top", type=int, default=12)
    args = ap.parse_args()
    for lam in (0.0, 0.125):
        cfg = PPOConfig.preset("paper", env_id="Hopper-v5", seeds=tuple(range(args.seeds)),
                               total_steps=2048 * 3, lam=lam, eval_episodes=1,
                               checkpoint_every=0, quiet=True, torch_threads=1).validate()
        with tempfile.TemporaryDirectory() as tmp:
            run = Run(cfg.resolved(tmp), Path(tmp))
            run.step()  # warm-up: D2 holds windows from here on
            prof = cProfile.Profile()
            t = time.perf_counter()
            prof.enable()
            run.step()
            prof.disable()
            print(f"lam {lam}: one iteration {time.perf_counter() - t:.2f} s "
                  f"({args.seeds} seeds, 1 thread)", flush=True)
            pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
