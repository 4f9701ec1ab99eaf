"""Quality: DDPG, DDPG+PER and DDPG+H (Table 7; K = 16, lam = 2^-3) on HalfCheetah-v5 and
Hopper-v5, the same seeds, 100 deterministic test episodes per seed (the paper's Fig. 4
claim: DDPG+H highest, with the smallest spread).

Launch (or continue after a crash: every run resumes from its checkpoint, finished runs are
skipped) the six runs in the background as ``--jobs`` chains of runs, one torch thread
each:

    .venv/bin/python benchmarks/bench_ddpg_quality.py launch --root runs/quality_ddpg \
        --seeds 0 1 2 3 4 --steps 300000

and, at any time, summarise what exists (finished runs: eval.json; others: the latest
metrics row) with across-seed statistics from ``kspin.deep.stats`` (std over seeds with
ddof 1, BCa bootstrap 95% CIs) into JSON and a Markdown table:

    .venv/bin/python benchmarks/bench_ddpg_quality.py report --root runs/quality_ddpg \
        --out docs/results/quality_ddpg.json

and copy what each run has (config.json, eval.json, a compact metrics.csv) into the
repository, so that nothing finished is lost with the machine:

    .venv/bin/python benchmarks/bench_ddpg_quality.py archive --root runs/quality_ddpg \
        --dest docs/results/quality_ddpg
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.results import archive_run
from kspin.deep.stats import compare, seed_means, summarize

ROOT = Path(__file__).resolve().parents[1]
ENVS = ("HalfCheetah-v5", "Hopper-v5")
ARMS = {  # run name -> train flags
    "ddpg": ["--algo", "ddpg", "--lam", "0"],
    "ddpg-per": ["--algo", "ddpg-per", "--lam", "0"],
    "ddpg-h": ["--algo", "ddpg", "--lam", "0.125", "--k", "16"],
}
LABELS = {"ddpg": "DDPG", "ddpg-per": "DDPG+PER", "ddpg-h": "DDPG+H (K=16, lam=2^-3)"}


def run_names() -> list[tuple[str, str]]:
    """(env, arm) of every run, in launch order: HalfCheetah's three arms first."""
    return [(env, arm) for env in ENVS for arm in ARMS]


def run_dir(root: Path, env: str, arm: str) -> Path:
    return root / f"{env.split('-')[0].lower()}-{arm}"


def chain(a: argparse.Namespace) -> None:
    """Run the given runs one after another (resume where a run exists, skip finished),
    after process ``--after`` (if given) has ended."""
    while a.after is not None and Path(f"/proc/{a.after}").exists():
        time.sleep(30)
    for item in a.items:
        env, arm = item.split(":")
        run = run_dir(a.root, env, arm)
        if (run / "eval.json").exists():
            continue
        if (run / "config.json").exists():
            cmd = ["--resume", str(run), "--quiet"]
        else:
            cmd = ["--env", env, *ARMS[arm], "--seeds", *map(str, a.seeds), "--total-steps",
                   str(a.steps), "--eval-episodes", str(a.eval_episodes), "--torch-threads",
                   "1", "--quiet", "--out", str(run)]
        print(f"{time.strftime('%H:%M:%S')} {env} {arm}: {' '.join(cmd)}", flush=True)
        subprocess.run([sys.executable, "-m", "kspin.deep.train", *cmd], cwd=ROOT, check=True)


def launch(a: argparse.Namespace) -> None:
    a.root.mkdir(parents=True, exist_ok=True)
    items = [f"{env}:{arm}" for env, arm in run_names()]
    for j in range(a.jobs):
        mine = items[j :: a.jobs]
        log = open(a.root / f"chain{j}.log", "a")  # noqa: SIM115 - the child keeps it
        p = subprocess.Popen(
            [sys.executable, __file__, "chain", "--root", str(a.root), "--seeds",
             *map(str, a.seeds), "--steps", str(a.steps), "--eval-episodes",
             str(a.eval_episodes), "--items", *mine],
            stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
        (a.root / f"chain{j}.pid").write_text(str(p.pid))
        print(f"chain {j}: pid {p.pid}: {' '.join(mine)}")


def _f(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def summarise(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    out: dict = {"run_dir": str(run), "config": cfg}
    if (run / "metrics.csv").exists():
        with open(run / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        if rows:
            last = rows[-1]
            out["steps_per_seed_done"] = int(last["global_step"])
            out["elapsed_s"] = float(last["time/elapsed_s"])
            tail = rows[-10:]
            out["train_return_last10_iterations"] = {
                str(s): float(np.nanmean([float(r[f"charts/episodic_return/seed_{s}"])
                                          for r in tail]))
                for s in cfg["seeds"]}
    if (run / "eval.json").exists():
        ev = json.loads((run / "eval.json").read_text())
        seeds, means = seed_means(ev)
        out["eval"] = {"episodes_per_seed": ev["episodes_per_seed"],
                       "seed_means": dict(zip(map(str, seeds), means.tolist(), strict=True)),
                       "summary": summarize(means, rng=0).to_dict()}
    return out


def report(a: argparse.Namespace) -> None:
    res: dict = {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "command": " ".join([sys.executable, *sys.argv]), "runs": {},
                 "comparisons": {}}
    lines = ["| task | algorithm | steps/seed done | test return, mean ± std over seeds "
             "(95% CI of the mean) | per-seed means | std ratio vs DDPG (95% CI) |",
             "|---|---|---|---|---|---|"]
    for env, arm in run_names():
        run = run_dir(a.root, env, arm)
        if not (run / "config.json").exists():
            continue
        s = summarise(run)
        name = run.name
        res["runs"][name] = s
        ev = s.get("eval")
        cmp_txt = "-"
        base = res["runs"].get(run_dir(a.root, env, "ddpg").name)
        if ev and arm != "ddpg" and base and "eval" in base:
            x = np.array(list(base["eval"]["seed_means"].values()))
            y = np.array(list(ev["seed_means"].values()))
            c = compare(x, y, rng=0).to_dict()
            res["comparisons"][f"{name}_vs_ddpg"] = c
            lo, hi = c["std_ratio_ci"]["low"], c["std_ratio_ci"]["high"]
            cmp_txt = f"{_f(c['std_ratio'], 2)} ({_f(lo, 2)} to {_f(hi, 2)})"
        if ev:
            sm = ev["summary"]
            ci = sm["mean_ci"]
            ev_txt = (f"{_f(sm['mean'])} ± {_f(sm['std'])} ({_f(ci['low'])} to "
                      f"{_f(ci['high'])})")
            per = ", ".join(f"{v:.0f}" for v in ev["seed_means"].values())
        else:
            ev_txt, per = "not finished", "-"
        lines.append(f"| {env} | {LABELS[arm]} | {s.get('steps_per_seed_done', 0)} / "
                     f"{s['config']['total_steps']} | {ev_txt} | {per} | {cmp_txt} |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out, json.dumps(res, indent=2, allow_nan=False) + "\n")
    print("\n".join(lines))


COMPACT = ("update", "global_step", "time/elapsed_s", "charts/episodic_return",
           "charts/hvalue", "losses/qf_loss", "losses/actor_loss", "losses/hterm")


def archive(a: argparse.Namespace) -> None:
    """Copy each run's config.json, eval.json (if finished) and a compact metrics.csv (the
    columns of ``COMPACT``, each with its per-seed columns) to ``--dest/<run>/``
    (:func:`kspin.deep.results.archive_run`: the copy is a run directory that
    ``paper_figs/`` reads like the original; numbers other than whole ones are kept to 6
    significant digits, where the archives made before it copied the cells verbatim)."""
    for env, arm in run_names():
        run = run_dir(a.root, env, arm)
        if not (run / "config.json").exists():
            continue
        dest = archive_run(run, a.dest / run.name, columns=COMPACT)
        state = "finished" if (run / "eval.json").exists() else "unfinished"
        print(f"{run.name}: {state} -> {dest}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("launch", "chain"):
        sp = sub.add_parser(name)
        sp.add_argument("--root", type=Path, default=Path("runs/quality_ddpg"))
        sp.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
        sp.add_argument("--steps", type=int, default=300_000)
        sp.add_argument("--eval-episodes", type=int, default=100)
        if name == "launch":
            sp.add_argument("--jobs", type=int, default=2, help="runs at once (one core each)")
        else:
            sp.add_argument("--items", nargs="+", required=True, help="ENV:ARM ...")
            sp.add_argument("--after", type=int, help="start once this pid has ended")
    ar = sub.add_parser("archive")
    ar.add_argument("--root", type=Path, default=Path("runs/quality_ddpg"))
    ar.add_argument("--dest", type=Path, default=ROOT / "docs/results/quality_ddpg")
    re_ = sub.add_parser("report")
    re_.add_argument("--root", type=Path, default=Path("runs/quality_ddpg"))
    re_.add_argument("--out", type=Path, default=ROOT / "docs/results/quality_ddpg.json")
    a = p.parse_args()
    {"launch": launch, "chain": chain, "report": report, "archive": archive}[a.cmd](a)


if __name__ == "__main__":
    main()
