"""Take a finished run of the DDPG quality benchmark as the campaign point of the same setup.

The quality benchmark's DDPG run on HalfCheetah-v5 (``docs/results/quality_ddpg/
halfcheetah-ddpg/``: Table 7's settings, seeds 0-4, 300k steps, 100 test episodes per
seed, 2026-12-15) is exactly stage 5a's point ``ddpg,env_id=HalfCheetah-v5``: the same
resolved config on every key but bookkeeping, and DDPG's arithmetic has not changed since
(a short run of its commit c98ddd3 and of today's code give bit-identical metrics and test
returns, docs/results.md). Training it again would cost ~2 hours of both cores. This copies
its archive into stage 5a's, with two changes:

* the gait labels are recomputed from the episodes' stored features by today's rules
  (``kspin.deep.gaits.relabel_record``; the rules were revised after the run was labelled),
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
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import atomic_write_json, atomic_write_text
from kspin.deep.gaits import relabel_record
from kspin.deep.sweep import parse_spec, spec_point_status

ROOT = Path(__file__).resolve().parents[2]


def relabel(eval_json: dict[str, Any], env_id: str) -> tuple[dict[str, Any], list[str]]:
    """``eval_json`` with every seed's gait recomputed from its stored episode features by
    today's rules (:func:`kspin.deep.gaits.relabel_record`); and one line per seed whose
    label changed."""
    out = json.loads(json.dumps(eval_json))
    changed = []
    for seed, rec in out["seeds"].items():
        if not rec.get("gait"):
            continue
        before = rec["gait"]["label"]
        rec["gait"] = relabel_record(env_id, rec["gait"])
        if rec["gait"]["label"] != before:
            changed.append(f"seed {seed}: {before} -> {rec['gait']['label']}")
    return out, changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=ROOT / "docs/results/quality_ddpg/halfcheetah-ddpg")
    ap.add_argument("--spec", type=Path, default=ROOT / "benchmarks/campaign/stage5a_ddpg.toml")
    ap.add_argument("--point", default="ddpg,env_id=HalfCheetah-v5")
    a = ap.parse_args(argv)
    here = os.getcwd()
    os.chdir(ROOT)  # the specs' paths (out, archive) are relative to the repository root
    try:
        return _adopt(ap, a, a.src.resolve() if a.src.is_absolute() else Path(here) / a.src,
                      a.spec if a.spec.is_absolute() else Path(here) / a.spec)
    finally:
        os.chdir(here)


def _adopt(ap: argparse.ArgumentParser, a: argparse.Namespace, src: Path,
           spec_path: Path) -> int:
    spec = parse_spec(spec_path)
    if spec.archive is None:
        ap.error(f"{spec_path} names no archive")
    point = next((p for p in spec.points if p.name == a.point), None)
    if point is None:
        ap.error(f"--point: {a.point!r} is not a point of {spec_path}")
    dest = spec.archive.resolve() / a.point
    if dest.exists():
        ap.error(f"{dest} exists: the point is archived already (move it away to adopt again)")
    try:
        origin = str(src.relative_to(ROOT))
    except ValueError:
        origin = str(src)
    cfg = json.loads((src / "config.json").read_text())
    new_eval, changed = relabel(json.loads((src / "eval.json").read_text()), cfg["env_id"])
    tmp = dest.with_name(dest.name + ".adopting")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    atomic_write_text(tmp / "config.json", (src / "config.json").read_text())
    atomic_write_text(tmp / "metrics.csv", (src / "metrics.csv").read_text())
    atomic_write_json(tmp / "eval.json", new_eval)
    atomic_write_json(tmp / "provenance.json", {
        "copied_from": origin,
        "why": "the same setup and seeds as this point, trained by the DDPG quality "
               "benchmark on 2026-12-15 (Intel CPU with AVX-512, MuJoCo 4.0.1, code of "
               "commit c98ddd3, whose DDPG arithmetic equals today's bit for bit)",
        "gait_labels": "recomputed from the stored episode features by today's rules",
        "gait_labels_changed": changed,
        "command": "python benchmarks/campaign/adopt_quality_run.py"})
    tmp.rename(dest)
    try:  # the sweep's own check: refused unless it is this point's setup and seeds
        spec = parse_spec(spec_path)
        ok = spec_point_status(spec, point)[0] in ("archived", "done")
        why = "" if ok else f"the sweep does not see {dest} as the point's archived copy"
    except ValueError as exc:
        ok, why = False, str(exc)
    if not ok:
        shutil.rmtree(dest)
        print(f"error: {why}", file=sys.stderr)
        return 2
    print(f"adopted {src} as {dest}; gait labels changed: {changed or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
