"""Apply the rule of benchmarks/campaign/README.md ("Stage 5") to stage 5a's finished
points: which DDPG+H reading goes on to stage 5b, and 5b's spec.

For each DDPG+H reading of ``stage5a_ddpg.toml`` (every arm with ``lam > 0``) and each
task: its mean over seeds of the per-seed mean test return, divided by DDPG's (the arm with
``algo = "ddpg"``, ``lam = 0`` and no prioritised replay) on the same task. The reading with
the larger average of those ratios over the tasks wins; a tie (equal to 3 decimals) goes to
the authors' reading (``h_reward_norm = "minmax"``). It prints the ratios and the outcome;
with ``--write`` it writes 5b's spec: 5a's base and grid, seeds 5-9, the arms DDPG, DDPG+PER
and the winner exactly as 5a defines them (so ``paper_figs/table2.py`` pools each with its
5a half), the outcome in its header. Every point of 5a must be archived and finished::

    python benchmarks/campaign/pick_stage5b.py --archive docs/results/table2/stage5a_ddpg \\
        --write benchmarks/campaign/stage5b_ddpg.toml
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.results import load_run
from kspin.deep.stats import seed_means
from kspin.deep.sweep import parse_spec

HERE = Path(__file__).resolve().parent
SEEDS_5B = [5, 6, 7, 8, 9]


def _is_ddpg(arm: dict[str, Any]) -> bool:
    return arm.get("algo") == "ddpg" and float(arm.get("lam", 0.0)) == 0.0 \
        and not arm.get("prioritized_replay", False)


def pick(spec_path: Path, archive: Path) -> tuple[str, dict[str, dict[str, float]], list[str]]:
    """The winning arm's name, ``{reading: {task: ratio, "average": ...}}``, and the lines
    of the report. Raises ``SystemExit`` naming what is missing or unfinished."""
    spec = parse_spec(spec_path)
    arms = spec.raw["arms"]
    base = [a["name"] for a in arms if _is_ddpg(a)]
    readings = [a for a in arms if float(a.get("lam", 0.0)) > 0]
    if len(base) != 1 or not readings:
        raise SystemExit(f"{spec_path}: needs one DDPG arm (lam 0, no PER) and DDPG+H arms")
    means: dict[tuple[str, str], float] = {}
    missing = []
    for p in spec.points:
        d = archive / p.name
        rec = load_run(d) if (d / "config.json").is_file() else None
        if rec is None or not rec.finished:
            missing.append(p.name)
            continue
        assert rec.eval is not None
        means[(p.name.split(",", 1)[0], rec.env_id)] = float(np.mean(seed_means(rec.eval)[1]))
    if missing:
        raise SystemExit(f"{archive}: not archived or unfinished: {', '.join(missing)}")
    tasks = sorted({env for _, env in means})
    ratios: dict[str, dict[str, float]] = {}
    lines = [f"mean test return / DDPG's, per task ({', '.join(tasks)}), and their average:"]
    for arm in readings:
        r = {env: means[(arm["name"], env)] / means[(base[0], env)] for env in tasks}
        r["average"] = float(np.mean([r[env] for env in tasks]))
        ratios[arm["name"]] = r
        lines.append(f"  {arm['name']}: " + ", ".join(f"{env} {r[env]:.3f}" for env in tasks)
                     + f"; average {r['average']:.3f}")
    best = max(round(r["average"], 3) for r in ratios.values())
    tied = [a for a in readings if round(ratios[a["name"]]["average"], 3) == best]
    authors = [a for a in tied if a.get("h_reward_norm") == "minmax"]
    winner = (authors or tied)[0]["name"]
    lines.append(f"picked: {winner}" + (" (a tie, to the authors' reading)"
                                        if len(tied) > 1 else ""))
    return winner, ratios, lines


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def spec_5b(spec_path: Path, winner: str, lines: list[str]) -> str:
    """Stage 5b's spec text: 5a's base and grid, seeds 5-9, DDPG, DDPG+PER and ``winner``."""
    raw = parse_spec(spec_path).raw
    keep = [a for a in raw["arms"]
            if _is_ddpg(a) or a.get("algo") == "ddpg-per" or a["name"] == winner]
    out = ["# Table 2 at CPU scale, stage 5b: seeds 5-9 of DDPG, DDPG+PER and the DDPG+H",
           "# reading that the rule of benchmarks/campaign/README.md picked from stage 5a",
           f"# ({spec_path.name}); the same settings, so paper_figs/table2.py pools each arm",
           "# with its 5a half into 10 seeds. Written by benchmarks/campaign/pick_stage5b.py:",
           *(f"#   {line}" for line in lines),
           "#   python -m kspin.deep.sweep benchmarks/campaign/stage5b_ddpg.toml --jobs 2",
           f"out = {_toml_value(str(Path(raw['out']).parent / 'stage5b_ddpg'))}",
           f"seeds = {_toml_value(SEEDS_5B)}"]
    for key, value in raw.items():
        if key not in ("out", "seeds", "arms", "base", "grid"):
            out.append(f"{key} = {_toml_value(value)}")
    for table in ("base", "grid"):
        if table in raw:
            out += ["", f"[{table}]"] + [f"{k} = {_toml_value(v)}" for k, v in raw[table].items()]
    for arm in keep:
        out += ["", "[[arms]]"] + [f"{k} = {_toml_value(v)}" for k, v in arm.items()]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", type=Path, default=HERE / "stage5a_ddpg.toml",
                    help="stage 5a's spec")
    ap.add_argument("--archive", type=Path, required=True,
                    help="the directory 5a's points were archived to (sweep --archive)")
    ap.add_argument("--write", type=Path, default=None, help="write 5b's spec here")
    a = ap.parse_args(argv)
    winner, _, lines = pick(a.spec, a.archive)
    print("\n".join(lines))
    if a.write is not None:
        atomic_write_text(a.write, spec_5b(a.spec, winner, lines))
        parse_spec(a.write)  # the written spec is valid
        print(f"wrote {a.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
