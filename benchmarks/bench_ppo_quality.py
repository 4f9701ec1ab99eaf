"""Quality: PPO and PPO+H (K=16, lam=2^-3) on Hopper-v5, 1M steps per seed, same seeds.

Launch (or continue) both runs, each in the background and resumable:

    .venv/bin/python benchmarks/bench_ppo_quality.py launch --root runs/quality_cleanrl \
        --preset cleanrl --seeds 0 1 2 3 4

and, at any time, summarise what exists so far (finished: eval.json; unfinished: the
latest metrics row) into a JSON file and a markdown table:

    .venv/bin/python benchmarks/bench_ppo_quality.py report --root runs/quality_cleanrl \
        --out docs/results/quality_cleanrl.json

``launch`` resumes a run directory that already holds a run (``--resume``), so after a
crash or a kill the same command continues it. Each run's ``config.json`` is the record
of its settings; ``report`` copies it into the JSON summary.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RUNS = {"ppo": 0.0, "pph": 0.125}  # run name -> lam


def launch(a: argparse.Namespace) -> None:
    a.root.mkdir(parents=True, exist_ok=True)
    for name, lam in RUNS.items():
        run = a.root / f"hopper-{name}"
        if (run / "config.json").exists():
            cmd = ["--resume", str(run), "--quiet"]
        else:
            cmd = ["--preset", a.preset, "--env", "Hopper-v5", "--algo", "ppo", "--lam", str(lam),
                   "--k", "16", "--seeds", *map(str, a.seeds), "--total-steps", str(a.steps),
                   "--eval-episodes", str(a.eval_episodes), "--checkpoint-every", "5",
                   "--quiet", "--out", str(run)]
        log = open(a.root / f"hopper-{name}.log", "a")  # noqa: SIM115 - child keeps it
        p = subprocess.Popen([sys.executable, "-m", "kspin.deep.train", *cmd], stdout=log,
                             stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
        (a.root / f"hopper-{name}.pid").write_text(str(p.pid))
        print(f"{name}: pid {p.pid}: {' '.join(cmd)}")


def summarise(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    out: dict = {"run_dir": str(run), "config": cfg, "updates_done": len(rows),
                 "updates_total": cfg["total_steps"] // (cfg["n_steps"] * cfg["num_envs"])}
    if rows:
        last = rows[-1]
        out["steps_per_seed_done"] = int(last["global_step"])
        out["elapsed_s"] = float(last["time/elapsed_s"])
        # mean training return per seed over the last 10 updates (episodes ending there)
        tail = rows[-10:]
        out["train_return_last10_updates"] = {
            str(s): float(np.nanmean([float(r[f"charts/episodic_return/seed_{s}"]) for r in tail]))
            for s in cfg["seeds"]
        }
        out["hvalue_last"] = float(last["charts/hvalue"])
    ev_path = run / "eval.json"
    if ev_path.exists():
        ev = json.loads(ev_path.read_text())
        means = [ev["seeds"][str(s)]["mean"] for s in cfg["seeds"]]
        out["eval"] = {
            "episodes_per_seed": ev["episodes_per_seed"],
            "seed_means": dict(zip(map(str, cfg["seeds"]), means, strict=True)),
            "mean_of_seed_means": float(np.mean(means)),
            "std_of_seed_means": float(np.std(means, ddof=1)) if len(means) > 1 else math.nan,
            "min_seed_mean": float(np.min(means)),
        }
    return out


def report(a: argparse.Namespace) -> None:
    res = {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "command": " ".join([sys.executable, *sys.argv]), "runs": {}}
    lines = ["| run | steps/seed done | eval mean of seed means (± std over seeds) | "
             "per-seed eval means | train return, last 10 updates (mean over seeds) |",
             "|---|---|---|---|---|"]
    for name in RUNS:
        run = a.root / f"hopper-{name}"
        if not (run / "config.json").exists():
            continue
        s = summarise(run)
        res["runs"][name] = s
        ev = s.get("eval")
        ev_txt = (f"{ev['mean_of_seed_means']:.1f} ± {ev['std_of_seed_means']:.1f}" if ev
                  else "not finished")
        per = ", ".join(f"{v:.0f}" for v in ev["seed_means"].values()) if ev else "-"
        tr = s.get("train_return_last10_updates", {})
        tr_txt = f"{np.nanmean(list(tr.values())):.1f}" if tr else "-"
        cfg = s["config"]
        label = "PPO" if cfg["lam"] == 0 else f"PPO+H (K={cfg['k']}, lam={cfg['lam']:g})"
        lines.append(f"| {label} | "
                     f"{s.get('steps_per_seed_done', 0)} / "
                     f"{s['config']['total_steps']} | {ev_txt} | {per} | {tr_txt} |")
    runs = res["runs"]
    if all(n in runs and "eval" in runs[n] for n in RUNS):
        x = np.array(list(runs["ppo"]["eval"]["seed_means"].values()))
        y = np.array(list(runs["pph"]["eval"]["seed_means"].values()))
        rng = np.random.default_rng(0)  # bootstrap over seeds, each run resampled separately
        ratios = []
        for _ in range(10_000):
            sx = np.std(rng.choice(x, x.size), ddof=1)
            sy = np.std(rng.choice(y, y.size), ddof=1)
            if sx > 0:
                ratios.append(sy / sx)
        lo, hi = np.percentile(ratios, [2.5, 97.5])
        diff = y.mean() - x.mean()
        diffs = [rng.choice(y, y.size).mean() - rng.choice(x, x.size).mean()
                 for _ in range(10_000)]
        dlo, dhi = np.percentile(diffs, [2.5, 97.5])
        res["comparison"] = {
            "std_ratio_pph_over_ppo": float(np.std(y, ddof=1) / np.std(x, ddof=1)),
            "std_ratio_bootstrap_95ci": [float(lo), float(hi)],
            "mean_diff_pph_minus_ppo": float(diff),
            "mean_diff_bootstrap_95ci": [float(dlo), float(dhi)],
            "note": "percentile bootstrap over seeds (10000 resamples, numpy seed 0)",
        }
        c = res["comparison"]
        lines.append("")
        lines.append(f"across-seed std, PPO+H / PPO: {c['std_ratio_pph_over_ppo']:.2f} "
                     f"(bootstrap 95% CI {lo:.2f} to {hi:.2f}); mean difference PPO+H - PPO: "
                     f"{diff:.1f} (95% CI {dlo:.1f} to {dhi:.1f})")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    os.replace(tmp, a.out)
    print("\n".join(lines))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    la = sub.add_parser("launch")
    la.add_argument("--root", type=Path, default=Path("runs/quality"))
    la.add_argument("--preset", default="paper")
    la.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    la.add_argument("--steps", type=int, default=1_000_000)
    la.add_argument("--eval-episodes", type=int, default=100)
    re_ = sub.add_parser("report")
    re_.add_argument("--root", type=Path, default=Path("runs/quality"))
    re_.add_argument("--out", type=Path, default=ROOT / "docs/results/quality.json")
    a = p.parse_args()
    launch(a) if a.cmd == "launch" else report(a)


if __name__ == "__main__":
    main()
