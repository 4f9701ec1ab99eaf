#!/usr/bin/env python3
"""Timing of the exact Hamiltonian: DP on FrozenLake 8x8 and enumeration vs DP against K.

    python benchmarks/bench_exact.py [--out docs/benchmarks_exact.json]

Prints a Markdown table; with --out also writes the raw numbers as JSON. Timings are the
median of repeated calls (time.perf_counter) on this machine; the ratio column compares the
two methods measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from kspin.exact import frozenlake, hamiltonian, path_count, random_mdp, softmax_policy


def timeit(fn, min_time: float = 0.2, max_reps: int = 200) -> float:
    times = []
    t_end = time.perf_counter() + min_time
    while len(times) < 3 or (time.perf_counter() < t_end and len(times) < max_reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--max-enumerate-seconds", type=float, default=5.0)
    args = ap.parse_args()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    res: dict = {"machine": machine, "numpy": np.__version__}

    fl = frozenlake("8x8", gamma=0.99)
    pi = softmax_policy(np.random.default_rng(0).normal(size=(64, 4)))
    t = timeit(lambda: hamiltonian(fl, pi, 1000, method="dp"))
    res["frozenlake8x8_dp_K1000_s"] = t
    print(f"FrozenLake 8x8 (S=64, A=4), hamiltonian(method='dp', K=1000): {t * 1e3:.2f} ms "
          f"(target < 50 ms) on {machine}\n")

    m = random_mdp(2, 2, 0.9, np.random.default_rng(1))
    pi2 = softmax_policy(np.random.default_rng(2).normal(size=(2, 2)))
    rows = []
    print("| K | paths summed | enumerate | dp | enumerate / dp |")
    print("|---:|---:|---:|---:|---:|")
    for K in range(1, 16):
        n = path_count(m, K)
        td = timeit(lambda K=K: hamiltonian(m, pi2, K, method="dp"))
        te = None
        if n <= 50_000_000:
            t0 = time.perf_counter()
            hamiltonian(m, pi2, K, method="enumerate", max_paths=50_000_000)
            first = time.perf_counter() - t0
            te = first if first > 0.5 else timeit(
                lambda K=K: hamiltonian(m, pi2, K, method="enumerate", max_paths=50_000_000))
        rows.append({"K": K, "paths": n, "enumerate_s": te, "dp_s": td})
        e = f"{te * 1e3:.3f} ms" if te is not None else "refused (> 5e7 paths)"
        ratio = f"{te / td:,.0f}x" if te is not None else "-"
        print(f"| {K} | {n:,} | {e} | {td * 1e3:.3f} ms | {ratio} |")
        if te is not None and te > args.max_enumerate_seconds:
            break
    res["two_state_table"] = rows
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(res, indent=2))
        tmp.replace(args.out)
        print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
