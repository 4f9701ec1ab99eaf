#!/usr/bin/env python3
"""Validate the gait rules (kspin.deep.gaits) against labels given by eye, blind.

    # 1. blind filmstrips of test episode 0 of every seed of some finished runs
    python benchmarks/gait_validation.py strips RUN_DIR... --out runs/gait_validation
    # 2. a person looks at runs/gait_validation/strips/<id>.png (task, length and how the
    #    episode ended, frames stamped with time and x; no return, no label) and writes
    #    runs/gait_validation/eye.json: {"<id>": {"label": "...", "note": "..."}, ...}
    # 3. the rules' labels (RULES as they are now) against the eye's
    python benchmarks/gait_validation.py report --out runs/gait_validation [MORE_DIRS] \\
        [--md docs/results/gait_validation/eye_vs_rule.md] \\
        [--json docs/results/gait_validation/eye_vs_rule.json]

``strips`` gives each (run, seed) an anonymous id (a seeded shuffle, so that neither the
algorithm nor the seed shows in the file name) and a split fixed before anyone looks:
within each run, seeds in sorted order alternate ``tune``, ``held-out``, ``tune``, ... The
rules may be revised after looking at the ``tune`` strips and their labels; the agreement
that counts is the one on ``held-out``. ``key.json`` (id -> run, seed, episode, reset seed,
split, and the episode's physical quantities) is read by ``report``, not by the person
labelling. ``report`` relabels every episode from its stored quantities with the current
rules (:func:`kspin.deep.gaits.label_features`), so a revised rule set is judged without
replaying anything, and writes the confusion table (rows: eye, columns: rules) per task and
split, the fraction agreeing with a Wilson 95% interval, and the disagreements.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from kspin.deep.checkpoint import atomic_write_json, atomic_write_text
from kspin.deep.gaits import label_features, labels_of, task_of

SPLITS = ("tune", "held-out")


def make_strips(runs: list[Path], out: Path, episode: int, frames: int, burst: int,
                columns: int, width: int, height: int, seed: int, prefix: str = "g") -> list[str]:
    from kspin.deep.envs import STREAM_EVAL, derive_seed
    from kspin.deep.registry import read_config
    from kspin.deep.render import render_run

    items = []
    for run in runs:
        cfg = read_config(run)
        task_of(cfg.env_id)
        for i, s in enumerate(sorted(cfg.seeds)):
            items.append({"run": str(run), "env_id": cfg.env_id, "algo": cfg.algo,
                          "seed": int(s), "episode": episode,
                          "reset_seed": derive_seed(int(s), STREAM_EVAL, episode),
                          "split": SPLITS[i % 2]})
    order = np.random.default_rng(seed).permutation(len(items))
    width_id = len(str(len(items)))
    (out / "strips").mkdir(parents=True, exist_ok=True)
    key = {}
    for n, j in enumerate(order):
        item = items[j]
        sid = f"{prefix}{n:0{width_id}d}"
        trace, g = render_run(item["run"], item["seed"], None,
                              out / "strips" / f"{sid}.png", episode, frames=frames,
                              burst=burst, columns=columns, blind=True, width=width,
                              height=height, title=f"{sid}  {item['env_id']}")
        key[sid] = {**item, "steps": trace.steps,
                    "features": {k: float(v) for k, v in g.features.items()}}
        print(f"{sid}: {trace.steps} steps", flush=True)
    atomic_write_json(out / "key.json", key)
    return list(key)


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (``scipy.stats.binomtest``);
    NaNs when ``n == 0``."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def report(outs: list[Path], only: str | None = None) -> dict:
    """Rules vs eye; ``only`` (a split) leaves the other split out, e.g. ``tune`` while the
    rules are being revised, so that the held-out agreement is not seen before it counts."""
    key, eye = {}, {}
    for out in outs:
        k = json.loads((out / "key.json").read_text())
        if set(k) & set(key):
            raise SystemExit(f"error: --out: {out} repeats ids {sorted(set(k) & set(key))} "
                             "(give each batch of strips its own --prefix)")
        key.update(k)
        eye.update(json.loads((out / "eye.json").read_text()))
    missing = sorted(set(key) - set(eye))
    if missing:
        raise SystemExit(f"error: eye.json: no label for {missing}")
    rows = []
    for sid, item in sorted(key.items()):
        labels = labels_of(item["env_id"])
        e = eye[sid]["label"]
        if e not in labels:
            raise SystemExit(f"error: eye.json[{sid}].label: got {e!r}, accepted: one of "
                             f"{list(labels)}")
        if only is not None and item["split"] != only:
            continue
        g = label_features(item["env_id"], item["features"])
        rows.append({"id": sid, "task": task_of(item["env_id"]), "split": item["split"],
                     "run": item["run"], "seed": item["seed"], "eye": e, "rules": g.label,
                     "margin": g.margin, "rule": g.rule, "note": eye[sid].get("note", "")})
    result: dict = {"rows": rows, "summary": {}}
    for split in (*SPLITS, "all") if only is None else (only,):
        sel = [r for r in rows if split in ("all", r["split"])]
        k = sum(r["eye"] == r["rules"] for r in sel)
        lo, hi = wilson(k, len(sel))
        tables = {}
        for task in sorted({r["task"] for r in sel}):
            labels = list(labels_of(task))  # the task's labels, then other
            c = Counter((r["eye"], r["rules"]) for r in sel if r["task"] == task)
            tables[task] = {"labels": labels,
                            "counts": [[c[(a, b)] for b in labels] for a in labels]}
        result["summary"][split] = {"n": len(sel), "agree": k,
                                    "fraction": k / len(sel) if sel else math.nan,
                                    "wilson95": [lo, hi], "confusion": tables}
    return result


def markdown(res: dict) -> str:
    lines = []
    for split, s in res["summary"].items():
        lo, hi = s["wilson95"]
        lines.append(f"### {split}: {s['agree']} of {s['n']} agree "
                     f"({100 * s['fraction']:.0f}%, Wilson 95% CI {100 * lo:.0f}-{100 * hi:.0f}%)")
        lines.append("")
        for task, t in s["confusion"].items():
            labs = t["labels"]
            lines.append(f"{task} (rows: eye, columns: rules)")
            lines.append("")
            lines.append("| eye \\ rules | " + " | ".join(labs) + " |")
            lines.append("|---|" + "---|" * len(labs))
            for a, row in zip(labs, t["counts"], strict=True):
                lines.append(f"| {a} | " + " | ".join(str(x) for x in row) + " |")
            lines.append("")
    dis = [r for r in res["rows"] if r["eye"] != r["rules"]]
    lines.append("### Disagreements")
    lines.append("")
    if not dis:
        lines.append("None.")
    else:
        lines.append("| id | split | task | run, seed | eye | rules (margin; deciding condition) "
                     "| note |")
        lines.append("|---|---|---|---|---|---|---|")
        for r in dis:
            lines.append(f"| {r['id']} | {r['split']} | {r['task']} | {Path(r['run']).name}, "
                         f"{r['seed']} | {r['eye']} | {r['rules']} ({r['margin']:+.2f}; "
                         f"{r['rule']}) | {r['note']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("strips", help="blind filmstrips + key.json")
    s.add_argument("runs", nargs="+", type=Path)
    s.add_argument("--out", type=Path, default=Path("runs/gait_validation"))
    s.add_argument("--episode", type=int, default=0)
    s.add_argument("--frames", type=int, default=12)
    s.add_argument("--burst", type=int, default=12)
    s.add_argument("--columns", type=int, default=6)
    s.add_argument("--width", type=int, default=240)
    s.add_argument("--height", type=int, default=180)
    s.add_argument("--shuffle-seed", type=int, default=0)
    s.add_argument("--prefix", default="g", help="id prefix of this batch of strips")
    r = sub.add_parser("report", help="rules vs eye: confusion tables")
    r.add_argument("--out", type=Path, nargs="+", default=[Path("runs/gait_validation")],
                   help="one or more directories of strips (key.json + eye.json)")
    r.add_argument("--split", choices=SPLITS, default=None,
                   help="only this split (e.g. tune, while revising the rules)")
    r.add_argument("--md", type=Path, default=None)
    r.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if args.cmd == "strips":
        make_strips(args.runs, args.out, args.episode, args.frames, args.burst, args.columns,
                    args.width, args.height, args.shuffle_seed, args.prefix)
        return 0
    res = report(args.out, args.split)
    md = markdown(res)
    print(md)
    if args.md:
        atomic_write_text(args.md, md)
    if args.json:
        atomic_write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
