"""Time the same runs with two versions of kspin's code, alternating, in one benchmark run:
does a change of the code move PPO's, DDPG's or SAC's speed?

Each measurement is a fresh process whose ``PYTHONPATH`` is one of the two work trees
(``--trees OLD NEW``, e.g. ``git worktree add ../old <commit>``): it builds a run
(``kspin.deep.run.Run``), runs ``--warmup`` iterations unmeasured, then times
``--iterations`` iterations. The trees alternate in the order old new, new old, old new, ...
(``--repeats`` pairs per case), so that a steady drift of the machine's speed falls on both
alike. Prints and writes (``--out``)
each case's median seconds per iteration for both trees and their ratio new/old, in wall
time and in the process's CPU time (all its threads; less sensitive to other load on a
shared or virtual machine).

    git worktree add ../old 04afeec
    .venv/bin/python benchmarks/bench_code_ab.py \\
        --trees ../old . --out docs/results/code_ab.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from kspin.deep.system import system_info

CASES = {
    "ppo": ("PPOConfig.preset('cleanrl', env_id='Hopper-v5', seeds=tuple(range(8)), "
            "total_steps=2048 * 20, lam=0.125, torch_threads=2, quiet=True)"),
    "ddpg": ("DDPGConfig(env_id='HalfCheetah-v5', seeds=tuple(range(8)), total_steps=20_000, "
             "steps_per_iteration=250, learning_starts=250, lam=0.125, torch_threads=2, "
             "quiet=True)"),
    "sac": ("SACConfig(env_id='HalfCheetah-v5', seeds=tuple(range(8)), total_steps=20_000, "
            "steps_per_iteration=200, learning_starts=200, torch_threads=2, quiet=True)"),
}
"""PPO+H (CleanRL's preset, 8 seeds, Hopper-v5: one iteration is a 2048-step rollout per seed
and its update), DDPG+H (Table 7, 8 seeds, HalfCheetah-v5: 250 steps per seed with an
update after each) and SAC (SB3's settings, 8 seeds, HalfCheetah-v5: 200 steps per seed with
an update after each; the first iteration is the random warm-up)."""

CHILD = """
import tempfile, time, sys
from pathlib import Path
from kspin.deep import DDPGConfig, PPOConfig
from kspin.deep.run import Run
try:
    from kspin.deep.algos import SACConfig
except ImportError:  # a tree from before SAC
    if "SACConfig" in {cfg!r}:
        sys.exit("--cases sac: this tree has no SAC (kspin.deep.algos.SACConfig)")
d = Path(tempfile.mkdtemp())
cfg = {cfg}.validate().resolved(str(d))
run = Run(cfg, d)
for _ in range({warmup}):
    run.step()
t, c = time.perf_counter(), time.process_time()
for _ in range({iterations}):
    run.step()
print((time.perf_counter() - t) / {iterations}, (time.process_time() - c) / {iterations})
"""


def measure(tree: Path, case: str, warmup: int, iterations: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the process, all threads) per iteration."""
    code = CHILD.format(cfg=CASES[case], warmup=warmup, iterations=iterations)
    env = {**os.environ, "PYTHONPATH": str(tree.resolve()), "OMP_NUM_THREADS": "2"}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        tail = res.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise SystemExit(f"--trees: the measurement in {tree} failed: {tail[0]}")
    wall, cpu = res.stdout.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trees", nargs=2, type=Path, required=True, metavar=("OLD", "NEW"))
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    for t in a.trees:
        if not (t / "kspin" / "deep" / "run.py").is_file():
            p.error(f"--trees: {t} is not a kspin work tree (no kspin/deep/run.py)")
    info = system_info()
    result: dict = {"cpu": info["cpu"], "system": info, "cases": {}, "command": " ".join(sys.argv),
                    "trees": [str(t) for t in a.trees], "repeats": a.repeats,
                    "warmup": a.warmup, "iterations": a.iterations}
    for case in a.cases:
        wall: dict[str, list[float]] = {"old": [], "new": []}
        cpu: dict[str, list[float]] = {"old": [], "new": []}
        for i in range(a.repeats):  # old new, new old, old new, ...: a drift falls on both
            pairs = list(zip(("old", "new"), a.trees, strict=True))
            for name, tree in (pairs if i % 2 == 0 else pairs[::-1]):
                w, c = measure(tree, case, a.warmup, a.iterations)
                wall[name].append(w)
                cpu[name].append(c)
        entry: dict = {"config": CASES[case]}
        for what, t in (("wall", wall), ("cpu", cpu)):
            med = {k: statistics.median(v) for k, v in t.items()}
            entry[what] = {"seconds_per_iteration": t, "median": med,
                           "ratio_new_over_old": med["new"] / med["old"]}
            print(f"{case} ({what}): old {med['old']:.3f} s, new {med['new']:.3f} s per "
                  f"iteration, new/old {med['new'] / med['old']:.3f} (each {t})", flush=True)
        result["cases"][case] = entry
    if a.out is not None:
        a.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
