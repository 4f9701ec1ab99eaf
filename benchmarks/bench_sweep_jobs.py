"""Sweep throughput: the aggregate env steps/s of a 2-job local sweep against one job.

The same two-point grid (PPO and PPO+H, ``--preset cleanrl``, Hopper-v5, 2 seeds each,
``--steps`` env steps per seed) runs as a sweep with ``--jobs 1`` (points one after the
other, each with ``torch_threads = 2``: the CPU count over the jobs) and with ``--jobs 2``
(both at once, one torch thread each), ``--repeats`` times, interleaved. Aggregate env
steps/s = all points' env steps / the sweep's wall time. Run it on an otherwise idle machine
(pause background training meanwhile: ``kill -STOP -- -PGID``, then ``kill -CONT``):

    .venv/bin/python benchmarks/bench_sweep_jobs.py \
        --out docs/results/sweep_jobs.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness import machine

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.sweep import main as sweep_main

ROOT = Path(__file__).resolve().parents[1]
SPEC = """
out = "{out}"
seeds = [0, 1]
[base]
preset = "cleanrl"
env = "Hopper-v5"
total_steps = {steps}
eval_episodes = 0
[grid]
lam = [0.0, 0.015625]
"""


def one(jobs: int, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(SPEC.format(out=Path(tmp) / "sweep", steps=steps))
        t0 = time.perf_counter()
        if sweep_main([str(spec), "--jobs", str(jobs), "--quiet"]) != 0:
            raise RuntimeError("sweep failed")
        wall = time.perf_counter() - t0
    total = 2 * 2 * steps  # points x seeds x steps
    return {"jobs": jobs, "wall_s": wall, "aggregate_sps": total / wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--steps", type=int, default=16384, help="env steps per seed (x2048)")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "docs/results/sweep_jobs.json")
    a = p.parse_args()
    runs = []
    for rep in range(a.repeats):
        for jobs in (1, 2):
            r = one(jobs, a.steps)
            r["repeat"] = rep
            runs.append(r)
            print(f"[{rep}] jobs={jobs}: {r['wall_s']:.1f} s, {r['aggregate_sps']:.0f} steps/s",
                  flush=True)
    ratios = [next(r for r in runs if r["repeat"] == i and r["jobs"] == 2)["aggregate_sps"]
              / next(r for r in runs if r["repeat"] == i and r["jobs"] == 1)["aggregate_sps"]
              for i in range(a.repeats)]
    out = {"command": " ".join([sys.executable, *sys.argv]), "machine": machine(),
           "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "settings": "2 points (lam 0 and 2^-6), PPO --preset cleanrl, Hopper-v5, 2 seeds, "
                       f"{a.steps} steps per seed, no evaluation",
           "runs": runs, "ratios_2jobs_over_1job": ratios,
           "ratio_median": statistics.median(ratios)}
    atomic_write_text(a.out, json.dumps(out, indent=2) + "\n")
    print("2 jobs / 1 job aggregate steps/s:", [round(x, 2) for x in ratios])


if __name__ == "__main__":
    main()
