"""Take a finished run of the DDPG quality benchmark as the campaign point of the same setup.

The quality benchmark's DDPG run on HalfCheetah-v5 (``docs/results/quality_ddpg/
halfcheetah-ddpg/``: Table 7's settings, seeds 0-4, 300k steps, 100 test episodes per
seed, 2026-12-15) is exactly stage 5a's point ``ddpg,env_id=HalfCheetah-v5``: the same
resolved config on every key but bookkeeping, and DDPG's arithmetic has not changed since
(a short run of its commit c98ddd3 and of today's code give bit-identical metrics and test
returns, docs/results.md). Training it again would cost ~2 hours of both cores. This copies
its archive into stage 5a's, with two changes:

* the gait labels are recomputed from the episodes' stored features by today's rules
  (``kspin.deep.gaits.label_features``; the rules were revised after the run was labelled),
  so the point's labels are what a run finishing today would carry;
* ``provenance.json`` says where the copy comes from and why.

The sweep then checks it like any archived point (the same setup and seeds, or the spec is
refused) and does not run it::

    python benchmarks/campaign/adopt_quality_run.py
    python -m kspin.deep.sweep benchmarks/campaign/stage5a_ddpg.toml --status   # archived
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import atomic_write_json, atomic_write_text
from kspin.deep.gaits import FORMAT, label_features, majority
from kspin.deep.sweep import parse_spec

ROOT = Path(__file__).resolve().parents[2]


def relabel(eval_json: dict[str, Any], env_id: str) -> tuple[dict[str, Any], list[str]]:
    """``eval_json`` with every seed's gait recomputed from its stored episode features by
    today's rules; and one line per seed whose label changed."""
    out = json.loads(json.dumps(eval_json))
    changed = []
    for seed, rec in out["seeds"].items():
        gait = rec.get("gait")
        if not gait:
            continue
        labels = [label_features(env_id, f) for f in gait["features"]]
        before = gait["label"]
        gait["episodes"] = [g.label for g in labels]
        gait["margins"] = [float(g.margin) for g in labels]
        gait["rules"] = [g.rule for g in labels]
        gait["counts"] = dict(Counter(gait["episodes"]))
        gait["label"] = majority(gait["episodes"])
        gait["format"] = FORMAT
        if gait["label"] != before:
            changed.append(f"seed {seed}: {before} -> {gait['label']}")
    return out, changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=ROOT / "docs/results/quality_ddpg/halfcheetah-ddpg")
    ap.add_argument("--spec", type=Path, default=ROOT / "benchmarks/campaign/stage5a_ddpg.toml")
    ap.add_argument("--point", default="ddpg,env_id=HalfCheetah-v5")
    a = ap.parse_args(argv)
    spec = parse_spec(a.spec)
    if spec.archive is None:
        ap.error(f"{a.spec} names no archive")
    point = next((p for p in spec.points if p.name == a.point), None)
    if point is None:
        ap.error(f"--point: {a.point!r} is not a point of {a.spec}")
    cfg = json.loads((a.src / "config.json").read_text())
    ev = json.loads((a.src / "eval.json").read_text())
    new_eval, changed = relabel(ev, cfg["env_id"])
    dest = (ROOT / spec.archive if not spec.archive.is_absolute() else spec.archive) / a.point
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest / "config.json", (a.src / "config.json").read_text())
    atomic_write_text(dest / "metrics.csv", (a.src / "metrics.csv").read_text())
    atomic_write_json(dest / "eval.json", new_eval)
    atomic_write_json(dest / "provenance.json", {
        "copied_from": str(a.src.resolve().relative_to(ROOT)),
        "why": "the same setup and seeds as this point, trained by the DDPG quality "
               "benchmark on 2026-12-15 (Intel CPU with AVX-512, MuJoCo 4.0.1, code of "
               "commit c98ddd3, whose DDPG arithmetic equals today's bit for bit)",
        "gait_labels": "recomputed from the stored episode features by today's rules",
        "gait_labels_changed": changed,
        "command": "python benchmarks/campaign/adopt_quality_run.py"})
    try:  # the sweep's own check: refused unless it is this point's setup and seeds
        parse_spec(a.spec)
    except ValueError as exc:
        for f in ("config.json", "metrics.csv", "eval.json", "provenance.json"):
            (dest / f).unlink(missing_ok=True)
        dest.rmdir()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"adopted {a.src} as {dest}; gait labels changed: {changed or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
