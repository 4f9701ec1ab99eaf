#!/usr/bin/env python3
"""Fig. 9 regenerated: DHN (Alg. 3) against DQN on FrozenLake 8x8 and the 10x10 Gridworld.

    python paper_figs/fig9_dhn_vs_dqn.py RUN_DIR... [--out docs/figures/fig9_dhn_vs_dqn.png]
        [--x transitions|env_steps]
    python paper_figs/fig9_dhn_vs_dqn.py --quick [--out DIR]

Each RUN_DIR is a finished ``--algo dqn`` or ``--algo dhn`` run (``kspin.deep.train``); its
``config.json`` says the algorithm and the task. Top row: the exact score of the network's
tabular policy (FrozenLake: probability of reaching the goal within 100 steps; Gridworld:
expected reward of 100 steps; ``eval/exact``); bottom row: the paper's Monte Carlo score
(50 agents walk 100 steps: success rate / mean reward; ``eval/mc``). x: the number of
transitions learned (``charts/transitions_learned``: transitions in the gradient updates,
the paper's "number of transitions fed to the network"; DQN: batch size per update, DHN:
B x K per update), or with ``--x env_steps`` the environment steps per seed. Curves: mean
over seeds, band: mean +- one std over seeds (ddof 1). The figure's seed count is in the
legend (the paper's Fig. 9 does not say; use >= 10). ``fig9_summary.json`` beside the
figure holds each run's final scores and the stability measure (eval.json ``tabular``) and
the numbers the verdicts on the two claims rest on (:func:`numbers`), ``fig9_summary.md``
the same as a table.

``--quick`` trains the four tiny runs first (10 seeds each, a few hundred steps, small
networks) in ``--out`` (a temporary directory by default) and draws from them: a check that
the whole chain works in well under a minute; its numbers mean nothing.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

TASKS = ("FrozenLake", "Gridworld")
SEEDS10 = tuple(range(10))


def task_of(env_id: str) -> str:
    return "FrozenLake" if "FrozenLake" in env_id else "Gridworld"


def load(run_dir: Path, x: str) -> dict:
    """One run's curves: ``{"algo", "task", "seeds", "x" [n], "exact" [n, S], "mc" [n, S]}``."""
    cfg = json.loads((run_dir / "config.json").read_text())
    seeds = cfg["seeds"]
    with open(run_dir / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if not math.isnan(float(r["eval/exact"]))]
    col = "charts/transitions_learned" if x == "transitions" else "global_step"
    ev_path = run_dir / "eval.json"
    tab = json.loads(ev_path.read_text()).get("tabular") if ev_path.exists() else None
    return {
        "dir": str(run_dir),
        "algo": cfg["algo"],
        "task": task_of(cfg["env_id"]),
        "env_id": cfg["env_id"],
        "env_kwargs": cfg["env_kwargs"],
        "seeds": seeds,
        "x": np.array([float(r[col]) for r in rows]),
        "transitions": np.array([float(r["charts/transitions_learned"]) for r in rows]),
        "env_steps": np.array([float(r["global_step"]) for r in rows]),
        "horizon": int(cfg.get("eval_horizon", 100)),
        "exact": np.array([[float(r[f"eval/exact/seed_{s}"]) for s in seeds] for r in rows]),
        "mc": np.array([[float(r[f"eval/mc/seed_{s}"]) for s in seeds] for r in rows]),
        "tabular": tab,
    }


REACH = (0.5, 0.9)


def first_reach(x: np.ndarray, scores: np.ndarray, level: float) -> np.ndarray:
    """Per seed, the first ``x`` at which ``scores [n, S]`` reaches ``level`` (inf: never)."""
    hit = scores >= level
    first = np.where(hit.any(axis=0), hit.argmax(axis=0), -1)
    return np.array([x[i] if i >= 0 else np.inf for i in first])


def numbers(runs: list[dict]) -> dict:
    """What the verdicts on Fig. 9's two claims rest on, per task: the optimum of the exact
    score (:func:`kspin.deep.tabular.optimal_finite_horizon_return`), per algorithm the final
    exact score, the stability measure ("shock": largest drop between consecutive
    evaluations, fraction of evaluations below the seed's running best; mean over seeds with
    BCa 95% CIs) and, per seed, the first transitions learned / env steps at which the exact
    score reaches 50% and 90% of the optimum; the stability measure of the Monte Carlo score
    (how much "shock" the paper's 50-agent evaluation adds); and DHN minus DQN for the stability measures
    (bootstrap 95% CIs, seeds resampled independently)."""
    from kspin.deep.stats import compare
    from kspin.deep.tabular import optimal_finite_horizon_return, stability, tabular_model

    out: dict = {}
    for task in TASKS:
        group = {r["algo"]: r for r in runs if r["task"] == task}
        if not group:
            continue
        if len(group) < sum(r["task"] == task for r in runs):
            raise ValueError(f"runs: got two runs of one algorithm on {task}, accepted: one "
                             "dqn and one dhn run per task")
        any_run = next(iter(group.values()))
        mdp = tabular_model(any_run["env_id"], any_run["env_kwargs"])
        best = optimal_finite_horizon_return(mdp.P, mdp.R, mdp.d0, any_run["horizon"])
        t: dict = {"optimum": best, "horizon": any_run["horizon"], "algos": {}}
        for algo, r in sorted(group.items()):
            a: dict = {"n_seeds": len(r["seeds"]), "dir": r["dir"]}
            if r["tabular"] is not None:
                a["final_exact"] = r["tabular"]["exact"]
                a["final_exact_of_optimum"] = (r["tabular"]["exact"]["mean"] / best
                                               if best > 0 else None)
                a["stability"] = {k: {kk: v[kk] for kk in ("mean", "ci95", "per_seed")
                                      if kk in v}
                                  for k, v in r["tabular"]["stability"].items()}
            if r["mc"].size:  # the same measure on the paper's 50-agent Monte Carlo score
                st_mc = stability(r["mc"])
                a["stability_mc"] = {k: {kk: v[kk] for kk in ("mean", "ci95") if kk in v}
                                     for k, v in st_mc.items()}
            for level in REACH:
                for axis in ("transitions", "env_steps"):
                    f = first_reach(r[axis], r["exact"], level * best)
                    a[f"reach_{int(level * 100)}pct_{axis}"] = {
                        "per_seed": [None if not np.isfinite(v) else float(v) for v in f],
                        "reached": int(np.isfinite(f).sum()),
                        "median": float(np.median(f)) if np.isfinite(np.median(f)) else None}
            t["algos"][algo] = a
        if {"dqn", "dhn"} <= set(group) and all(group[k]["tabular"] for k in ("dqn", "dhn")):
            t["dhn_minus_dqn"] = {}
            for k in ("max_drop", "frac_below_best"):
                c = compare(np.array(group["dqn"]["tabular"]["stability"][k]["per_seed"]),
                            np.array(group["dhn"]["tabular"]["stability"][k]["per_seed"]),
                            rng=0)
                t["dhn_minus_dqn"][k] = {"mean_diff": c.mean_diff,
                                         "ci95": [c.mean_diff_ci.low, c.mean_diff_ci.high]}
        out[task] = t
    return out


def _ci(v: dict, digits: int = 3) -> str:
    if "mean" not in v:  # fewer than two evaluations: no drop to measure
        return "-"
    lo, hi = v["ci95"]
    return f"{v['mean']:.{digits}f} ({lo:.{digits}f} to {hi:.{digits}f})"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def _reach(v: dict, n: int) -> str:
    med = v["median"]
    return f"{'never' if med is None else f'{med:,.0f}'} ({v['reached']}/{n})"


def markdown(nums: dict) -> str:
    """The table of :func:`numbers` (one row per task and algorithm)."""
    lines = ["| task | algorithm | seeds | final exact score, mean (95% CI) | of the optimum | "
             "largest drop, mean (95% CI) | largest drop of the Monte Carlo score | "
             "evaluations below running best, mean (95% CI) | "
             "transitions to 50% of the optimum: median (seeds reaching) | to 90% | "
             "env steps to 50% |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for task, t in nums.items():
        for algo, a in t["algos"].items():
            n = a["n_seeds"]
            st = a.get("stability", {})
            lines.append(
                f"| {task} (optimum {t['optimum']:.4g}) | {algo.upper()} | {n} | "
                f"{_ci(a['final_exact'])} | {_pct(a['final_exact_of_optimum'])} | "
                f"{_ci(st['max_drop'])} | "
                f"{_ci(a['stability_mc']['max_drop']) if 'stability_mc' in a else '-'} | "
                f"{_ci(st['frac_below_best'], 2)} | "
                f"{_reach(a['reach_50pct_transitions'], n)} | "
                f"{_reach(a['reach_90pct_transitions'], n)} | "
                f"{_reach(a['reach_50pct_env_steps'], n)} |")
    diff = [f"{task}: largest drop {d['max_drop']['mean_diff']:+.3f} "
            f"({d['max_drop']['ci95'][0]:+.3f} to {d['max_drop']['ci95'][1]:+.3f}), fraction "
            f"below best {d['frac_below_best']['mean_diff']:+.2f} "
            f"({d['frac_below_best']['ci95'][0]:+.2f} to {d['frac_below_best']['ci95'][1]:+.2f})"
            for task, t in nums.items() if (d := t.get("dhn_minus_dqn"))]
    if diff:
        lines += ["", "DHN minus DQN (95% bootstrap CI): " + "; ".join(diff) + "."]
    return "\n".join(lines) + "\n"


def draw(runs: list[dict], out: Path, x: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), squeeze=False)
    colors = {"dqn": "tab:blue", "dhn": "tab:red"}
    for j, task in enumerate(TASKS):
        for i, (key, name) in enumerate((("exact", "exact"), ("mc", "Monte Carlo"))):
            ax = axes[i, j]
            for run in (r for r in runs if r["task"] == task):
                y = run[key]
                if y.size == 0:
                    continue
                m = y.mean(axis=1)
                sd = y.std(axis=1, ddof=1) if y.shape[1] > 1 else np.zeros_like(m)
                c = colors.get(run["algo"], None)
                ax.plot(run["x"], m, color=c,
                        label=f"{run['algo'].upper()} ({y.shape[1]} seeds)")
                ax.fill_between(run["x"], m - sd, m + sd, color=c, alpha=0.2)
            what = ("success probability" if task == "FrozenLake" else "reward of 100 steps")
            ax.set_ylabel(f"{what}, {name}")
            ax.set_xlabel("transitions learned" if x == "transitions" else "env steps per seed")
            ax.set_title(f"{task}: {name}")
            ax.legend(fontsize=8)
    fig.suptitle("Fig. 9: DHN vs DQN (mean +- std over seeds)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    summary = [{k: r[k] for k in ("dir", "algo", "task", "env_id", "env_kwargs", "seeds")}
               | {"final": None if r["tabular"] is None else
                  {k: r["tabular"][k] for k in ("exact", "mc", "stability")}} for r in runs]
    doc = {"runs": summary, "numbers": numbers(runs)}
    (out.parent / "fig9_summary.json").write_text(
        json.dumps(doc, indent=2, default=lambda v: None) + "\n")
    if all("stability" in a and "final_exact" in a for t in doc["numbers"].values()
           for a in t["algos"].values()):
        (out.parent / "fig9_summary.md").write_text(markdown(doc["numbers"]))
    return out


def quick_runs(base: Path) -> list[Path]:
    from kspin.deep import DHNConfig, DQNConfig, train

    small = {"seeds": SEEDS10, "hidden_sizes": (16, 16, 16), "eval_agents": 10,
             "eval_episodes": 1, "eval_interval": 1, "checkpoint_every": 0, "quiet": True}
    cfgs = [
        DQNConfig(env_id="FrozenLake8x8-v1", total_steps=600, steps_per_iteration=200,
                  learning_starts=100, out=str(base / "fl-dqn"), **small),
        DHNConfig(env_id="FrozenLake8x8-v1", total_steps=600, steps_per_episode=200,
                  gradient_steps=2, out=str(base / "fl-dhn"), **small),
        DQNConfig(env_id="kspin/Gridworld-v0", total_steps=600, steps_per_iteration=200,
                  learning_starts=100, out=str(base / "gw-dqn"), **small),
        DHNConfig(env_id="kspin/Gridworld-v0", total_steps=300, steps_per_episode=100,
                  gradient_steps=2, out=str(base / "gw-dhn"), **small),
    ]
    return [train(c) for c in cfgs]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", type=Path, help="finished dqn / dhn run directories")
    p.add_argument("--out", type=Path, default=None,
                   help="figure path (default docs/figures/fig9_dhn_vs_dqn.png); with "
                   "--quick the directory for the runs and the figure")
    p.add_argument("--x", choices=("transitions", "env_steps"), default="transitions")
    p.add_argument("--quick", action="store_true", help="train four tiny runs first")
    args = p.parse_args(argv)
    if args.quick:
        base = args.out or Path(tempfile.mkdtemp(prefix="fig9_quick_"))
        dirs = quick_runs(base)
        fig_path = base / "fig9_dhn_vs_dqn.png"
    else:
        if not args.runs:
            p.error("runs: got none, accepted: one or more run directories (or --quick)")
        dirs = args.runs
        fig_path = args.out or Path("docs/figures/fig9_dhn_vs_dqn.png")
    try:
        runs = [load(Path(d), args.x) for d in dirs]
    except (OSError, KeyError, ValueError) as exc:
        print(f"error: runs: got {[str(d) for d in dirs]}, accepted: finished dqn / dhn run "
              f"directories ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    print(f"wrote {draw(runs, fig_path, args.x)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
