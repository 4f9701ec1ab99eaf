"""What the throughput benchmarks share: worker processes released together by a barrier,
timed from the barrier to the end of the last worker, and a description of the machine.

A benchmark script runs itself as its workers: ``<script> --worker KIND --seeds S --steps N
--lam L --seed I --kspin-threads T --ready F --go F --result F``; a worker builds its model
and environments, calls :func:`barrier`, trains, and writes ``{"start", "end", "steps"}`` to
its result file.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def add_worker_args(p) -> None:  # noqa: ANN001 - an argparse.ArgumentParser
    """The hidden flags of the worker protocol that :func:`run_workers` passes."""
    import argparse

    p.add_argument("--worker", choices=["kspin", "sb3"], help=argparse.SUPPRESS)
    p.add_argument("--precision", default="fp32", help=argparse.SUPPRESS)
    p.add_argument("--seeds", type=int, help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--lam", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--ready", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--go", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--result", type=Path, help=argparse.SUPPRESS)


def add_kspin_args(p) -> None:  # noqa: ANN001 - an argparse.ArgumentParser
    """The flags every throughput benchmark shares: repetitions, and how kspin is measured
    (threads, seed groups, precision); :func:`check_kspin_args` checks them."""
    p.add_argument("--repeats", type=int, default=1, help="repetitions (median ratios)")
    p.add_argument("--kspin-threads", type=int, default=2,
                   help="kspin's torch_threads (intra-op threads of the update; 0 = all CPUs)")
    p.add_argument("--kspin-groups", type=int, default=1,
                   help="also measure kspin with the seeds in this many groups, one process "
                        "each with kspin-threads // groups threads (seed_groups); 1 = not")
    p.add_argument("--kspin-precision", default="fp32", choices=["fp32", "bf16"],
                   help="kspin's update precision")


def check_kspin_args(a) -> None:  # noqa: ANN001 - parsed arguments
    """Refuse, naming the flag, what :func:`add_kspin_args` and ``--seed-counts`` accept
    not."""
    if a.repeats < 1:
        raise SystemExit(f"--repeats: got {a.repeats}, accepted: an int >= 1")
    if a.kspin_threads < 0:
        raise SystemExit(f"--kspin-threads: got {a.kspin_threads}, accepted: an int >= 0 "
                         "(0 = all CPUs)")
    if min(a.seed_counts) < 1:
        raise SystemExit(f"--seed-counts: got {a.seed_counts}, accepted: ints >= 1")
    if not 1 <= a.kspin_groups <= min(a.seed_counts):
        raise SystemExit(f"--kspin-groups: got {a.kspin_groups}, accepted: an int in [1, "
                         f"smallest --seed-counts = {min(a.seed_counts)}]")


def kinds_of(a) -> list[str]:  # noqa: ANN001 - parsed arguments
    """The kinds one repetition measures, in order."""
    return ["kspin", *(["kspin-groups"] if a.kspin_groups > 1 else []), "sb3"]


def barrier(ready: Path, go: Path) -> float:
    """Say ready, wait for the go file; returns the start time."""
    ready.write_text("ready")
    while not go.exists():
        time.sleep(0.005)
    return time.time()


def run_workers(script: str, kind: str, seeds: int, steps: int, lam: float = 0.0,
                threads: int = 1, groups: int = 1, precision: str = "fp32",
                extra: tuple[str, ...] = ()) -> dict:
    """Start the workers of one measurement, release the barrier, return the timing: wall
    time and aggregate env steps/s.

    Kinds: ``kspin`` (one process for all seeds, ``threads`` update threads),
    ``kspin-groups`` (what ``seed_groups = groups`` runs: the seeds cut into ``groups``
    contiguous groups, one process each with ``max(1, threads // groups)`` threads), any
    other (one process per seed with one torch thread). ``extra``: more arguments for the
    workers (the script's own, e.g. ``("--algo", "sac")``)."""
    if kind == "kspin-groups":
        import numpy as np

        sizes = [len(g) for g in np.array_split(np.arange(seeds), groups)]
        w_threads = max(1, (threads or os.cpu_count() or 1) // groups)  # as seed_groups
    elif kind == "kspin":
        sizes, w_threads = [seeds], threads
    else:
        sizes, w_threads = [1] * seeds, 1
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        go = d / "go"
        procs, results = [], []
        for i, size in enumerate(sizes):
            ready, res = d / f"ready{i}", d / f"res{i}.json"
            first = sum(sizes[:i]) if kind.startswith("kspin") else i  # kspin: first seed
            args = [sys.executable, script, "--worker",
                    "kspin" if kind.startswith("kspin") else kind, "--seeds", str(size),
                    "--steps", str(steps), "--lam", str(lam), "--seed", str(first),
                    "--kspin-threads", str(w_threads), "--precision", precision,
                    "--ready", str(ready), "--go", str(go), "--result", str(res), *extra]
            env = {**os.environ, "PYTHONPATH": str(ROOT)}
            env.pop("OMP_NUM_THREADS", None)
            if w_threads > 0:
                env["OMP_NUM_THREADS"] = str(w_threads)
            procs.append(subprocess.Popen(args, env=env))
            results.append((ready, res))
        while not all(r.exists() for r, _ in results):
            if any(p.poll() not in (None, 0) for p in procs):
                raise RuntimeError(f"{kind} worker failed")
            time.sleep(0.05)
        go.write_text("go")
        for p in procs:
            if p.wait() != 0:
                raise RuntimeError(f"{kind} worker failed")
        rs = [json.loads(res.read_text()) for _, res in results]
    wall = max(r["end"] for r in rs) - min(r["start"] for r in rs)
    total = sum(r["steps"] for r in rs)
    return {"kind": kind, "seeds": seeds, "lam": lam, "steps_per_seed": steps,
            "torch_threads": w_threads, "processes": len(sizes),
            "precision": precision if kind.startswith("kspin") else "fp32",
            "wall_s": wall, "aggregate_sps": total / wall}


def _cpuinfo() -> str:
    """Linux's /proc/cpuinfo, or "" where there is none."""
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def isa(cpuinfo: str | None = None) -> str:
    """The vector extensions that decide torch's CPU kernels: AVX-512 or AVX2, and
    AVX512-BF16 and AMX where present, from ``cpuinfo`` (default: :func:`_cpuinfo`);
    "unknown ISA" without it."""
    flags = _cpuinfo() if cpuinfo is None else cpuinfo
    if not flags:
        return "unknown ISA"
    base = "AVX-512" if " avx512f" in flags else "AVX2" if " avx2" in flags else "no AVX2"
    return base + (", AVX512-BF16" if " avx512_bf16" in flags else "") + (
        ", AMX" if " amx_tile" in flags else "")


def machine() -> str:
    """CPU model and its vector extensions (:func:`isa`), logical CPU count, OS."""
    info = _cpuinfo()
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                  if line.startswith("model name")), platform.processor() or "unknown CPU")
    return (f"{model} ({isa(info)}), {os.cpu_count()} logical CPUs, "
            f"{platform.system()} {platform.release()}")


def ratio_table(rows: list[dict], seed_counts: list[int], repeats: int,
                h_lam: float = 0.125, h_seeds: int = 8) -> tuple[list[dict], list[float]]:
    """kspin/baseline aggregate steps/s per seed count (each ratio within one repetition;
    with ``kspin-groups`` rows, their ratios too), and the ``h_lam`` run's time over the
    plain kspin run's at ``h_seeds`` seeds."""
    import statistics

    def pick(kind: str, s: int, lam: float, rep: int) -> dict | None:
        return next((r for r in rows if r["kind"] == kind and r["seeds"] == s
                     and r["lam"] == lam and r["repeat"] == rep), None)

    table = []
    for s in seed_counts:
        ks = [pick("kspin", s, 0.0, i)["aggregate_sps"] for i in range(repeats)]
        bs = [pick("sb3", s, 0.0, i)["aggregate_sps"] for i in range(repeats)]
        ratios = [k / b for k, b in zip(ks, bs, strict=True)]
        entry = {"seeds": s, "kspin_sps": ks, "sb3_sps": bs, "ratios": ratios,
                 "ratio_median": statistics.median(ratios), "ratio_min": min(ratios)}
        if pick("kspin-groups", s, 0.0, 0) is not None:
            gs = [pick("kspin-groups", s, 0.0, i)["aggregate_sps"] for i in range(repeats)]
            g_ratios = [g / b for g, b in zip(gs, bs, strict=True)]
            entry.update({"groups_sps": gs, "groups_ratios": g_ratios,
                          "groups_ratio_median": statistics.median(g_ratios),
                          "groups_ratio_min": min(g_ratios),
                          "groups_over_one_process": [g / k for g, k in zip(gs, ks,
                                                                             strict=True)]})
        table.append(entry)
    h_ratios = [h["wall_s"] / k["wall_s"] for i in range(repeats)
                if (h := pick("kspin", h_seeds, h_lam, i)) is not None
                and (k := pick("kspin", h_seeds, 0.0, i)) is not None]
    return table, h_ratios


def gait_of(eval_result: dict[str, Any], seed: int) -> str | None:
    """The gait label (:mod:`kspin.deep.gaits`) an ``eval.json`` records for ``seed``, or
    ``None`` where it has none."""
    return eval_result["seeds"].get(str(seed), {}).get("gait", {}).get("label")


def seed_results(root: Path) -> tuple[list[int], Any, list[float], int, list[str | None]]:
    """The one-seed runs under ``root/seed_*`` (each an ``eval.json`` with ``train_wall_s``
    and ``steps_per_seed``, as the SB3 sides of the equivalence benchmarks write them):
    their seeds, mean test returns, training wall times, env steps per seed and gait labels
    (``None`` where a run has none)."""
    import numpy as np

    from kspin.deep.stats import seed_means

    rows, steps = [], 0
    for d in Path(root).glob("seed_*"):
        if not (d / "eval.json").is_file():
            continue
        ev = json.loads((d / "eval.json").read_text())
        (s,), (m,) = seed_means(ev)
        rows.append((s, m, ev["train_wall_s"], gait_of(ev, s)))
        steps = ev["steps_per_seed"]
    rows.sort()  # by seed as a number (seed_10 after seed_9)
    return ([r[0] for r in rows], np.array([r[1] for r in rows]), [r[2] for r in rows], steps,
            [r[3] for r in rows])


def kspin_seed_results(kspin_dirs: Path | Sequence[Path], label: str = ""
                       ) -> tuple[list[int], Any, list[str | None]]:
    """The seeds, mean test returns and gait labels of kspin's runs ``kspin_dirs`` (one run
    directory or several, each an ``eval.json`` over its seeds), sorted by seed; a seed found
    in two of them is refused (naming ``label``)."""
    import numpy as np

    from kspin.deep.stats import seed_means

    dirs = [Path(kspin_dirs)] if isinstance(kspin_dirs, str | Path) else [Path(d) for d in kspin_dirs]
    if not dirs:
        raise SystemExit(f"{label or 'kspin_dirs'}: no kspin run directory")
    found: dict[int, tuple[float, str | None]] = {}
    for d in dirs:
        if not (d / "eval.json").is_file():
            raise SystemExit(f"{label or d}: {d} has no eval.json (the run has not finished)")
        ev = json.loads((d / "eval.json").read_text())
        for s, m in zip(*seed_means(ev), strict=True):
            if s in found:
                raise SystemExit(f"{label or d}: seed {s} is in two kspin runs")
            found[s] = (float(m), gait_of(ev, s))
    seeds = sorted(found)
    return seeds, np.array([found[s][0] for s in seeds]), [found[s][1] for s in seeds]


def _gait_summary(gaits: list[str | None]) -> dict[str, Any]:
    from collections import Counter

    return {"per_seed": gaits, "counts": dict(Counter(g for g in gaits if g is not None)),
            "unlabelled": sum(g is None for g in gaits)}


def peer_comparison(kspin_dirs: Path | Sequence[Path], sb3_root: Path,
                    label: str = "") -> dict[str, Any]:
    """kspin's run (``kspin_dirs``: a run directory with config.json and eval.json over its
    seeds, or several on disjoint seeds, :func:`kspin_seed_results`) against the SB3
    one-seed runs under ``sb3_root`` (:func:`seed_results`) on the same seeds: each side's
    seeds, per-seed means, gait labels and summary, SB3 - kspin's comparison
    (``kspin.deep.stats.compare``, ``rng=0``), the two-sided permutation test of the mean
    difference over the seed means (``kspin.deep.stats.mean_diff_permutation_p``, exact for
    few seeds: a bootstrap over 3 to 5 seeds undercovers) and the verdict: "same within
    noise" where the mean difference's CI holds 0, "different" where it does not and the
    permutation test's p is below 0.05, else "not settled". Refuses (naming ``label``) where
    the two sides have other seeds."""
    from kspin.deep.stats import compare, mean_diff_permutation_p, summarize

    k_seeds, k_means, k_gaits = kspin_seed_results(kspin_dirs, label)
    s_seeds, s_means, s_walls, s_steps, s_gaits = seed_results(sb3_root)
    if sorted(s_seeds) != k_seeds:
        raise SystemExit(f"{label or kspin_dirs}: SB3 seeds {s_seeds} are not kspin's {k_seeds}")
    c = compare(k_means, s_means, rng=0).to_dict()
    ci = c["mean_diff_ci"]
    p = mean_diff_permutation_p(k_means, s_means, rng=0)
    verdict = ("same within noise" if ci["low"] <= 0 <= ci["high"]
               else "different" if p < 0.05 else "not settled")
    return {
        "kspin": {"seeds": k_seeds, "per_seed": k_means.tolist(),
                  "summary": summarize(k_means, rng=0).to_dict(), "gaits": _gait_summary(k_gaits)},
        "sb3": {"seeds": s_seeds, "per_seed": s_means.tolist(),
                "summary": summarize(s_means, rng=0).to_dict(), "steps_per_seed": s_steps,
                "train_wall_s_per_seed": s_walls, "gaits": _gait_summary(s_gaits)},
        "sb3_minus_kspin": c,
        "permutation_test": {"p_two_sided": p, "statistic": "mean(SB3) - mean(kspin)",
                             "method": "kspin.deep.stats.mean_diff_permutation_p "
                                       "(scipy.stats.permutation_test, independent samples, "
                                       "exact where there are at most 9999 splits)"},
        "verdict": verdict,
    }
