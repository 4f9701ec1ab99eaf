"""Apply the rule of benchmarks/campaign/README.md ("Stage 5") to stage 5a's finished
points: which DDPG+H reading goes on to stage 5b, and 5b's spec.

For each DDPG+H reading of ``stage5a_ddpg.toml`` (every arm with ``lam > 0``) and each
task: its mean over seeds of the per-seed mean test return, divided by DDPG's (the arm with
``algo = "ddpg"``, ``lam = 0`` and no prioritised replay) on the same task. The reading with
the larger average of those ratios over the tasks wins; a tie (the averages equal once
rounded to 3 decimals) goes to the authors' reading (``h_reward_norm = "minmax"``). A DDPG
mean at or below 0 stops it (a ratio to it does not rank returns). Each archived run must
be the 5a point's setup (its resolved config equal to the point's on every field the spec
sets, and its seeds) and finished. It prints the ratios and the outcome;
with ``--write`` it writes 5b's spec: 5a's base and grid, seeds 5-9, the arms DDPG, DDPG+PER
and the winner exactly as 5a defines them (so ``paper_figs/table2.py`` pools each with its
5a half), the outcome in its header. Every point of 5a must be archived and finished::

    python benchmarks/campaign/pick_stage5b.py --write benchmarks/campaign/stage5b_ddpg.toml

With ``--before-pick`` it writes 5b's spec with DDPG and DDPG+PER only, which the rule does
not choose, so that they can start while 5a's last points still run; ``--write`` without
it later rewrites the file with the picked reading added (the two arms' points unchanged,
so the sweep keeps what they have done)::

    python benchmarks/campaign/pick_stage5b.py --before-pick --write benchmarks/campaign/stage5b_ddpg.toml
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.results import BOOKKEEPING_KEYS, load_run
from kspin.deep.stats import seed_means
from kspin.deep.sweep import _ALIASES, Spec, parse_spec

HERE = Path(__file__).resolve().parent
SEEDS_5B = [5, 6, 7, 8, 9]


def _is_ddpg(arm: dict[str, Any]) -> bool:
    return arm.get("algo") == "ddpg" and float(arm.get("lam", 0.0)) == 0.0 \
        and not arm.get("prioritized_replay", False)


def _set_fields(raw: dict[str, Any], point: Any) -> dict[str, Any]:
    """The config fields the spec sets for ``point`` (base, grid, its arm), as the point's
    validated config holds them (JSON-like: tuples as lists), and its seeds."""
    arm = next(a for a in raw["arms"] if a["name"] == point.name.split(",", 1)[0])
    keys = {_ALIASES.get(k, k) for part in (raw.get("base", {}), raw.get("grid", {}), arm)
            for k in part} - {"name", "algo"} - BOOKKEEPING_KEYS | {"seeds", "prioritized_replay"}
    # (algo is not compared: "ddpg-per" is stored as algo "ddpg" with prioritized_replay;
    # nor bookkeeping such as seed_groups: the adopted DDPG run trained in one process)
    cfg = vars(point.config)
    return {k: list(cfg[k]) if isinstance(cfg[k], tuple) else cfg[k] for k in sorted(keys)
            if k in cfg}


def pick(spec: Spec, archive: Path) -> tuple[str, dict[str, dict[str, float]], list[str]]:
    """The winning arm's name, ``{reading: {task: ratio, "average": ...}}``, and the lines
    of the report (``spec``: 5a's, parsed). Raises ``SystemExit`` naming what is missing,
    unfinished or of another setup."""
    arms = spec.raw["arms"]
    base = [a["name"] for a in arms if _is_ddpg(a)]
    readings = [a for a in arms if float(a.get("lam", 0.0)) > 0]
    if len(base) != 1 or not readings:
        raise SystemExit(f"{spec.path}: needs one DDPG arm (lam 0, no PER) and DDPG+H arms")
    means: dict[tuple[str, str], float] = {}
    missing, unfinished, other = [], [], []
    for p in spec.points:
        d = archive / p.name
        if not (d / "config.json").is_file():
            missing.append(p.name)
            continue
        rec = load_run(d)
        if not rec.finished:
            unfinished.append(p.name)
            continue
        assert rec.eval is not None
        want = _set_fields(spec.raw, p)
        got = {k: rec.config.get(k) for k in want}
        if got != want:
            diff = ", ".join(f"{k}={got[k]!r}, not {want[k]!r}" for k in want if got[k] != want[k])
            other.append(f"{p.name} ({diff})")
            continue
        means[(p.name.split(",", 1)[0], p.config.env_id)] = float(
            np.mean(seed_means(rec.eval)[1]))
    for what, names in (("not archived", missing), ("unfinished", unfinished),
                        ("another setup than the spec's", other)):
        if names:
            raise SystemExit(f"{archive}: {what}: {'; '.join(names)}")
    tasks = sorted({env for _, env in means})
    low = [f"{env} {means[(base[0], env)]:.1f}" for env in tasks if means[(base[0], env)] <= 0]
    if low:
        raise SystemExit(f"DDPG's mean is <= 0 on {', '.join(low)}: the rule's ratios do not "
                         "rank returns there; decide by hand and write it down")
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
        if any(ord(c) < 32 for c in v):
            raise ValueError(f"a string with control characters: {v!r}")
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def _key(k: str) -> str:
    if not k or not all(c.isalnum() or c in "-_" for c in k):
        raise ValueError(f"a key that is not a bare TOML key: {k!r}")
    return k


def spec_5b(spec: Spec, winner: str | None, lines: list[str], name: str) -> str:
    """Stage 5b's spec text (to be written as ``name``): 5a's base and grid, seeds 5-9, DDPG,
    DDPG+PER and ``winner`` (None: not picked yet, the first two alone). Raises
    ``ValueError`` on a value with no plain TOML form."""
    raw = spec.raw
    keep = [a for a in raw["arms"]
            if _is_ddpg(a) or a.get("algo") == "ddpg-per" or a["name"] == winner]
    if winner is None:
        lines = ["not picked yet (5a unfinished): DDPG and DDPG+PER only, which the rule does",
                 "not choose; pick_stage5b.py --write adds the picked reading when 5a is done"]
    out = ["# Table 2 at CPU scale, stage 5b: seeds 5-9 of DDPG, DDPG+PER and the DDPG+H",
           "# reading that the rule of benchmarks/campaign/README.md picked from stage 5a",
           f"# ({spec.path.name}); the same settings, so paper_figs/table2.py pools each arm",
           "# with its 5a half into 10 seeds. Written by benchmarks/campaign/pick_stage5b.py:",
           *(f"#   {line}" for line in lines),
           f"#   python -m kspin.deep.sweep benchmarks/campaign/{name} --jobs 1",
           f"out = {_toml_value(str(Path(raw['out']).parent / 'stage5b_ddpg'))}",
           f"seeds = {_toml_value(SEEDS_5B)}"]
    if "archive" in raw:
        out.append(f"archive = {_toml_value(str(Path(raw['archive']).parent / 'stage5b_ddpg'))}")
    for key, value in raw.items():
        if key not in ("out", "archive", "seeds", "arms", "base", "grid"):
            out.append(f"{_key(key)} = {_toml_value(value)}")
    for table in ("base", "grid"):
        if table in raw:
            out += ["", f"[{table}]"] + [f"{_key(k)} = {_toml_value(v)}"
                                          for k, v in raw[table].items()]
    for arm in keep:
        out += ["", "[[arms]]"] + [f"{_key(k)} = {_toml_value(v)}" for k, v in arm.items()]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", type=Path, default=HERE / "stage5a_ddpg.toml",
                    help="stage 5a's spec")
    ap.add_argument("--archive", type=Path, default=None,
                    help="the directory 5a's points were archived to (sweep --archive; "
                         "default: the spec's 'archive')")
    ap.add_argument("--write", type=Path, default=None, help="write 5b's spec here")
    ap.add_argument("--before-pick", action="store_true",
                    help="with --write: DDPG and DDPG+PER only, without the pick (5a may be "
                         "unfinished)")
    a = ap.parse_args(argv)
    spec = parse_spec(a.spec)
    if a.before_pick:
        if a.write is None:
            ap.error("--before-pick: needs --write (it picks nothing to print)")
        winner, lines = None, []
    else:
        archive = a.archive if a.archive is not None else spec.archive
        if archive is None:
            ap.error(f"--archive: {a.spec} has no 'archive' key; name the directory")
        winner, _, lines = pick(spec, archive)
        print("\n".join(lines))
    if a.write is not None:
        text = spec_5b(spec, winner, lines, a.write.name)
        with tempfile.TemporaryDirectory() as tmp:  # valid before it is written
            (Path(tmp) / a.write.name).write_text(text)
            parse_spec(Path(tmp) / a.write.name)
        atomic_write_text(a.write, text)
        print(f"wrote {a.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
