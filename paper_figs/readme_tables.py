#!/usr/bin/env python3
"""README.md's result tables, generated from the result files, so that they cannot drift.

    python paper_figs/readme_tables.py           # rewrite the tables in README.md
    python paper_figs/readme_tables.py --check   # exit 1 (naming the table) if one differs

Each table sits in README.md between ``<!-- generated: NAME (paper_figs/readme_tables.py) -->``
and ``<!-- end: NAME -->``; everything between is replaced by :func:`render`'s text for
``NAME``. Sources: ``docs/results/table2.json`` (``paper_figs/table2.py``),
``docs/claims.json`` (``paper_figs/claims.py``), ``docs/figures/fig9_summary.json``
(``paper_figs/fig9_dhn_vs_dqn.py``). tests/test_readme_tables.py runs ``--check``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # table2, as a script
from table2 import setup_phrase  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TABLE2 = ROOT / "docs/results/table2.json"
CLAIMS = ROOT / "docs/claims.json"
FIG9 = ROOT / "docs/figures/fig9_summary.json"
BLOCK = re.compile(r"(<!-- generated: (?P<name>[a-z0-9_]+) \(paper_figs/readme_tables\.py\) -->\n)"
                   r"(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)

# the theory rows of docs/claims.json, grouped into one README row each:
# (the claim, the page with the details, [(claim id, what a mixed verdict names it)])
THEORY = [
    ("eq. (7): `H = -J` (literal path sum = recursion = `-d0 . V`)", "exact.md",
     [("eq7", "")]),
    ("Theorem 1, Corollary 1: the Hamiltonian policy gradient and its K -> infinity limit",
     "exact.md", [("theorem1", "Theorem 1"), ("corollary1", "Corollary 1")]),
    ("Theorem 2, Corollary 3 (on a linear-quadratic system)", "lq_and_variance.md",
     [("theorem2", "Theorem 2"), ("corollary3", "Corollary 3")]),
    ("Corollary 2 (eq. (35))", "lq_and_variance.md", [("corollary2", "")]),
    ("truncation: `K >= log_gamma(eps)` bounds the error", "exact.md", [("truncation", "")]),
    ("Fig. 1: many Bellman fixed points at `gamma = 1`", "bellman.md",
     [("fig1a", "(a) shortest path"), ("fig1b", "(b) blackmailer"),
      ("fig1c", "(c) optimal stopping")]),
    ("App. A (a)-(c): many fixed points at `gamma < 1`", "bellman.md",
     [("appA_a", "(a)"), ("appA_b", "(b)"), ("appA_c", "(c)")]),
    ("App. A (c): the stopping radius `(1 - alpha) c` at `gamma < 1`", "bellman.md",
     [("appA_c_threshold", "")]),
    ("App. A: eq. (19)'s limit; the small demands' `K0` in (b)", "bellman.md",
     [("appA_eq19", "eq. (19)"), ("appA_b_K0", "K0")]),
    ("Sec. 3.3, App. A: `H = -inf` in the examples", "bellman.md",
     [("sec33_H", "Sec. 3.3"), ("appA_H", "App. A")]),
    ("Sec. 3.3: the H-regularised iteration picks one policy, whatever the start", "bellman.md",
     [("sec33_reg_shortest_path", "shortest path"), ("sec33_reg_blackmailer", "blackmailer"),
      ("sec33_reg_optimal_stopping", "optimal stopping")]),
    ("App. E: `Var[grad J - lam grad H] <= Var[grad J]`", "lq_and_variance.md",
     [("appE_frozenlake8x8_K16", "FrozenLake, K 16"), ("appE_frozenlake8x8_K200", "K 200"),
      ("appE_random10x4_K16", "random MDP, K 16"), ("appE_random10x4_K50", "K 50")]),
]
CLAIMS_LINK = "[claims](docs/claims.md)"


def _f(x: float, nd: int = 1) -> str:
    return f"{x:.{nd}f}"


def _ms(row: dict[str, Any]) -> str:
    return f"{_f(row['mean'])} ± {_f(row['std'])}"


def _ci(ci: dict[str, float] | None, nd: int = 2) -> str:
    return "-" if ci is None else f"[{_f(ci['low'], nd)}, {_f(ci['high'], nd)}]"


def short_verdict(verdict: str) -> str:
    """The verdict's first clause: up to its first ``": "``, ``" ("`` or ``"; "``, with any
    ``|`` escaped for a markdown table cell."""
    cut = min((i for i in (verdict.find(": "), verdict.find(" ("), verdict.find("; "))
               if i >= 0), default=len(verdict))
    return verdict[:cut].strip().replace("|", "\\|")


def _rows(table2: dict[str, Any], env: str) -> list[dict[str, Any]]:
    return [r for r in table2["rows"] if r["env"] == env]


def _one(rows: list[dict[str, Any]], arm: str) -> dict[str, Any]:
    (row,) = [r for r in rows if r["arm"] == arm]
    return row


def ppo_table(table2: dict[str, Any], claims: dict[str, dict[str, Any]]) -> str:
    fam = table2["std_ratio_family"]
    head = ["task", "seeds", "PPO", "PPO+H", "std ratio [95% CI]",
            f"family-wise [{fam['per_test_confidence']:.2%} CI]", "paper's ratio",
            "stationary gait: PPO -> PPO+H (paper)", "verdict"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in fam["tasks"]:
        rows = _rows(table2, t["env"])
        ppo, pph = _one(rows, "PPO"), _one(rows, fam["arm"])
        paper = pph["paper"]
        gait = paper["stationary"]
        n = pph["n_seeds"]
        paper_ppo = dict(zip(ppo["paper"]["policies"], ppo["paper"]["counts"], strict=True))
        paper_pph = dict(zip(paper["policies"], paper["counts"], strict=True))
        gaits = (f"{gait} {ppo['gait_counts'].get(gait, 0)}/{ppo['n_seeds']} -> "
                 f"{pph['gait_counts'].get(gait, 0)}/{n} ({paper_ppo[gait]}/{ppo['paper']['n_seeds']}"
                 f" -> {paper_pph[gait]}/{paper['n_seeds']})")
        verdict = short_verdict(claims[f"table2_std_{t['task'].lower()}"]["verdict"])
        out.append("| " + " | ".join([
            t["env"], str(n), _ms(ppo), _ms(pph),
            f"{_f(pph['std_ratio_vs_ppo'], 2)} {_ci(pph['std_ratio_ci'])}",
            _ci(pph["std_ratio_ci_familywise"]),
            _f(1 - paper["std_reduction_pct"] / 100, 2), gaits, verdict]) + " |")
    return "\n".join(out) + "\n"


def hopper_table(table2: dict[str, Any]) -> str:
    rows = _rows(table2, "Hopper-v5")
    ppo = _one(rows, "PPO")
    head = ["arm (Hopper-v5, 20 seeds)", "mean ± std", "std ratio [95% CI]",
            "mean diff [95% CI]", "paper (its H setting): mean ± std"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
           f"| PPO | {_ms(ppo)} | (baseline) | (baseline) | "
           f"{_ms(ppo['paper'])} |"]
    for r in rows:
        if r["config"]["algo"] != "ppo" or r["is_baseline"]:
            continue
        out.append(f"| {r['arm']} | {_ms(r)} | {_f(r['std_ratio_vs_ppo'], 2)} "
                   f"{_ci(r['std_ratio_ci'])} | {_f(r['mean_diff'])} {_ci(r['mean_diff_ci'], 1)} | "
                   f"{_ms(r['paper'])} |")
    return "\n".join(out) + "\n"


def ddpg_table(table2: dict[str, Any], claims: dict[str, dict[str, Any]]) -> str:
    mixed = {(n["env"], n["arm"]) for n in table2["pooled_setups"]}
    arms = [("DDPG", lambda a: a == "DDPG"), ("DDPG+PER", lambda a: a == "DDPG+PER"),
            ("DDPG+H, paper's reading", lambda a: a.startswith("DDPG+H (")),
            ("DDPG+H, authors' reading", lambda a: a.startswith("DDPG+H authors'"))]
    head = ["task (300k steps)", *[f"{name}: mean ± std (seeds)" for name, _ in arms], "verdict"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes = []
    for env in ("HalfCheetah-v5", "Hopper-v5"):
        rows = [r for r in _rows(table2, env) if r["config"]["algo"] == "ddpg"]
        cells = []
        for _, pick in arms:
            (r,) = [r for r in rows if pick(r["arm"])]
            dagger = " †" if (env, r["arm"]) in mixed else ""
            cells.append(f"{_ms(r)} ({r['n_seeds']}){dagger}")
        task = env.split("-")[0].lower()
        cells.append(short_verdict(claims[f"fig4_ddpg_{task}"]["verdict"]))
        out.append(f"| {env} | " + " | ".join(cells) + " |")
    for n in table2["pooled_setups"]:
        parts = [setup_phrase(r) for r in n["runs"]]
        notes.append(f"† {n['env']} {n['arm']}: pooled from two setups, {', '.join(parts)} "
                     f"(`{n['runs'][0]['provenance']}`).")
    return "\n".join(out) + "\n" + ("\n" + "\n".join(notes) + "\n" if notes else "")


PAPER_PRESET_SECTION = "Table 6 settings"
"""The words that name the paper-preset stage's section of docs/results/table2.json."""


def paper_preset_table(table2: dict[str, Any], claims: dict[str, dict[str, Any]]) -> str:
    """Stage P1 (Hopper, the paper's Table 6 settings): every arm against its own PPO, the
    cross-seed agreement beside the std ratio, and the stage's claims verdicts."""
    secs = [s for s in table2.get("sections", []) if PAPER_PRESET_SECTION in s["title"]]
    if len(secs) != 1:
        raise SystemExit(f"{TABLE2}: accepted: one section titled with {PAPER_PRESET_SECTION!r} "
                         f"(paper_figs/table2.py --section), got {len(secs)}")
    rows = _rows(secs[0], "Hopper-v5")
    head = ["arm (Hopper-v5, Table 6 settings, 20 seeds)", "mean ± std", "std ratio [95% CI]",
            "mean diff [95% CI]", "seed disagreement", "agreement ratio [95% CI]", "gaits"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        base = r["is_baseline"]
        gaits = ", ".join(f"{k} {v}" for k, v in sorted((r["gait_counts"] or {}).items(),
                                                        key=lambda kv: -kv[1]))
        dis = "-" if r.get("disagreement") is None else _f(r["disagreement"], 3)
        agree = ("(baseline)" if base else "-" if r.get("agreement_ratio_vs_baseline") is None
                 else f"{_f(r['agreement_ratio_vs_baseline'], 2)} {_ci(r['agreement_ratio_ci'])}")
        out.append("| " + " | ".join([
            r["arm"], _ms(r),
            "(baseline)" if base else f"{_f(r['std_ratio_vs_ppo'], 2)} {_ci(r['std_ratio_ci'])}",
            "(baseline)" if base else f"{_f(r['mean_diff'])} {_ci(r['mean_diff_ci'], 1)}",
            dis, agree, gaits]) + " |")
    ids = [("std", "spread (std ratio)"), ("gaits", "more hopping seeds"),
           ("agreement", "one stationary policy (agreement ratio)")]
    verdicts = [f"{what}: {short_verdict(claims[cid]['verdict'])}"
                for key, what in ids if (cid := f"table2_{key}_hopper_paper_preset") in claims]
    return "\n".join(out) + "\n\nVerdicts (PPO+H at lam = 2^-9 against PPO; " + "; ".join(
        verdicts) + "): [claims](docs/claims.md).\n"


def dhn_table(fig9: dict[str, Any]) -> str:
    head = ["task (10 seeds each)", "DQN: final score (of the optimum)",
            "DHN: final score (of the optimum)", "largest drop: DQN", "largest drop: DHN"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task, t in fig9["numbers"].items():
        nd = 3 if t["optimum"] < 10 else 1
        dqn, dhn = t["algos"]["dqn"], t["algos"]["dhn"]
        cell = [f"{_f(a['final_exact']['mean'], nd)} ({a['final_exact_of_optimum']:.0%})"
                for a in (dqn, dhn)]
        drop = [_f(a["stability"]["max_drop"]["mean"], nd) for a in (dqn, dhn)]
        out.append(f"| {task} (optimum {_f(t['optimum'], nd)}) | " + " | ".join(cell + drop)
                   + " |")
    return "\n".join(out) + "\n"


def theory_table(claims: dict[str, dict[str, Any]]) -> str:
    out = ["| the paper's claim | verdict | details |", "|---|---|---|"]
    for claim, page, ids in THEORY:
        short = [short_verdict(claims[i]["verdict"]) for i, _ in ids]
        if len(set(short)) == 1:
            verdict = short[0]
        else:
            verdict = "; ".join(f"{name}: {v}" for (_, name), v in zip(ids, short, strict=True))
        out.append(f"| {claim} | {verdict} | [{page[:-3]}](docs/{page}), {CLAIMS_LINK} |")
    return "\n".join(out) + "\n"


def render() -> dict[str, str]:
    """Every generated table of README.md, by name."""
    table2 = json.loads(TABLE2.read_text())
    claims = {r["id"]: r for r in json.loads(CLAIMS.read_text())["rows"]}
    fig9 = json.loads(FIG9.read_text())
    return {"ppo": ppo_table(table2, claims), "hopper": hopper_table(table2),
            "ddpg": ddpg_table(table2, claims), "paper_preset": paper_preset_table(table2, claims),
            "dhn": dhn_table(fig9),
            "theory": theory_table(claims)}


def update(text: str, tables: dict[str, str]) -> tuple[str, list[str]]:
    """``text`` with every generated block replaced; and the names of blocks that changed.

    Raises ``ValueError`` naming a table that README.md lacks or one it has that is unknown."""
    found = [m["name"] for m in BLOCK.finditer(text)]
    missing, unknown = sorted(set(tables) - set(found)), sorted(set(found) - set(tables))
    if missing or unknown or len(found) != len(set(found)):
        raise ValueError(f"README.md: generated tables {found}; accepted: each of "
                         f"{sorted(tables)} once (missing {missing}, unknown {unknown})")
    changed = [m["name"] for m in BLOCK.finditer(text) if m["body"] != tables[m["name"]]]
    new = BLOCK.sub(lambda m: m.group(1) + tables[m["name"]] + m.group(4), text)
    return new, changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="do not write; exit 1 if a table in README.md differs")
    args = ap.parse_args(argv)
    text = README.read_text()
    try:
        new, changed = update(text, render())
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.check:
        if changed:
            print(f"README.md: tables {changed} differ from the result files; run "
                  "python paper_figs/readme_tables.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(new)
    print(f"README.md: {len(changed)} table(s) rewritten: {changed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
