"""Quality: PPO and PPO+H (K=16, lam=2^-3) on Hopper-v5, 1M steps per seed, same seeds.

Launch (or continue) both runs, each in the background and resumable:

    .venv/bin/python benchmarks/bench_ppo_quality.py launch --root runs/quality_cleanrl \
        --preset cleanrl --seeds 0 1 2 3 4

and, at any time, summarise what exists so far (finished: eval.json; unfinished: the
latest metrics row) into a JSON file and a markdown table:

    .venv/bin/python benchmarks/bench_ppo_quality.py report --root runs/quality_cleanrl \
        --out docs/results/quality_cleanrl.json

Any other run directories (for example a PPO+H variant started with ``python -m
kspin.deep.train ...`` directly) are summarised with ``report --runs DIR [DIR ...]``; every
finished PPO+H run is compared with the first finished PPO run on the same seeds:

    .venv/bin/python benchmarks/bench_ppo_quality.py report --runs \
        runs/quality_cleanrl/hopper-ppo runs/quality_authors/hopper-pph-authors \
        --out docs/results/quality_authors.json

``launch`` resumes a run directory that already holds a run (``--resume``), so after a
crash or a kill the same command continues it. Each run's ``config.json`` is the record
of its settings; ``report`` copies it into the JSON summary.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from kspin.deep.checkpoint import atomic_write_text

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


def _label(cfg: dict) -> str:
    if cfg["lam"] == 0:
        return "PPO"
    extra = []
    if cfg.get("h_reward_norm", "none") != "none":
        extra.append(f"{cfg['h_reward_norm']} rewards")
    if cfg.get("h_gamma") not in (None, cfg["gamma"]):
        extra.append(f"h_gamma={cfg['h_gamma']:g}")
    tail = f", {', '.join(extra)}" if extra else ""
    return f"PPO+H (K={cfg['k']}, lam={cfg['lam']:g}{tail})"


def _compare(x: np.ndarray, y: np.ndarray) -> dict:
    """Percentile bootstrap over seeds of std(y)/std(x) and mean(y) - mean(x)."""
    rng = np.random.default_rng(0)  # each run resampled separately
    ratios = []
    for _ in range(10_000):
        sx = np.std(rng.choice(x, x.size), ddof=1)
        sy = np.std(rng.choice(y, y.size), ddof=1)
        if sx > 0:
            ratios.append(sy / sx)
    lo, hi = np.percentile(ratios, [2.5, 97.5])
    diffs = [rng.choice(y, y.size).mean() - rng.choice(x, x.size).mean() for _ in range(10_000)]
    dlo, dhi = np.percentile(diffs, [2.5, 97.5])
    return {
        "std_ratio_pph_over_ppo": float(np.std(y, ddof=1) / np.std(x, ddof=1)),
        "std_ratio_bootstrap_95ci": [float(lo), float(hi)],
        "mean_diff_pph_minus_ppo": float(y.mean() - x.mean()),
        "mean_diff_bootstrap_95ci": [float(dlo), float(dhi)],
        "note": "percentile bootstrap over seeds (10000 resamples, numpy seed 0)",
    }


def report(a: argparse.Namespace) -> None:
    res = {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "command": " ".join([sys.executable, *sys.argv]), "runs": {}}
    lines = ["| run | steps/seed done | eval mean of seed means (± std over seeds) | "
             "per-seed eval means | train return, last 10 updates (mean over seeds) |",
             "|---|---|---|---|---|"]
    if a.runs:
        named = {Path(r).name.removeprefix("hopper-"): Path(r) for r in a.runs}
    else:
        named = {name: a.root / f"hopper-{name}" for name in RUNS}
    for name, run in named.items():
        if not (run / "config.json").exists():
            if a.runs:
                raise SystemExit(f"--runs: {run} holds no run (no config.json)")
            continue
        s = summarise(run)
        res["runs"][name] = s
        ev = s.get("eval")
        ev_txt = (f"{ev['mean_of_seed_means']:.1f} ± {ev['std_of_seed_means']:.1f}" if ev
                  else "not finished")
        per = ", ".join(f"{v:.0f}" for v in ev["seed_means"].values()) if ev else "-"
        tr = s.get("train_return_last10_updates", {})
        tr_txt = f"{np.nanmean(list(tr.values())):.1f}" if tr else "-"
        lines.append(f"| {_label(s['config'])} | "
                     f"{s.get('steps_per_seed_done', 0)} / "
                     f"{s['config']['total_steps']} | {ev_txt} | {per} | {tr_txt} |")
    runs = res["runs"]
    # every finished PPO+H run against the first finished PPO run on the same seeds
    base = next((n for n, r in runs.items() if r["config"]["lam"] == 0 and "eval" in r), None)
    comparisons = {}
    for name, r in runs.items():
        if base is None or r["config"]["lam"] == 0 or "eval" not in r:
            continue
        if r["config"]["seeds"] != runs[base]["config"]["seeds"]:
            continue
        x = np.array(list(runs[base]["eval"]["seed_means"].values()))
        y = np.array(list(r["eval"]["seed_means"].values()))
        c = _compare(x, y)
        comparisons[f"{name}_vs_{base}"] = c
        lo, hi = c["std_ratio_bootstrap_95ci"]
        dlo, dhi = c["mean_diff_bootstrap_95ci"]
        lines.append("")
        lines.append(f"{name} vs {base}: across-seed std ratio "
                     f"{c['std_ratio_pph_over_ppo']:.2f} (bootstrap 95% CI {lo:.2f} to {hi:.2f});"
                     f" mean difference {c['mean_diff_pph_minus_ppo']:.1f} "
                     f"(95% CI {dlo:.1f} to {dhi:.1f})")
    if "pph_vs_ppo" in comparisons:  # the name earlier summaries used
        res["comparison"] = comparisons["pph_vs_ppo"]
    res["comparisons"] = comparisons
    a.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out, json.dumps(res, indent=2) + "\n")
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
    re_.add_argument("--root", type=Path, default=Path("runs/quality"),
                     help="holds hopper-ppo and hopper-pph (ignored with --runs)")
    re_.add_argument("--runs", type=Path, nargs="+",
                     help="run directories to summarise instead (any names); each PPO+H run "
                          "is compared with the first finished PPO run on the same seeds")
    re_.add_argument("--out", type=Path, default=ROOT / "docs/results/quality.json")
    a = p.parse_args()
    launch(a) if a.cmd == "launch" else report(a)


if __name__ == "__main__":
    main()
