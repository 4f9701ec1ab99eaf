"""README.md's result tables are the result files' numbers (paper_figs/readme_tables.py writes
them; this checks they are current and, independently of its formatting, that the headline
table's numbers are table2.json's), and README's Python quick start builds valid configs."""

from __future__ import annotations

import ast
import importlib
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "paper_figs"))
import readme_tables  # noqa: E402

README = (ROOT / "README.md").read_text()
TABLE2 = json.loads((ROOT / "docs/results/table2.json").read_text())
CLAIMS = {r["id"]: r for r in json.loads((ROOT / "docs/claims.json").read_text())["rows"]}


def test_readme_tables_are_current() -> None:
    assert readme_tables.main(["--check"]) == 0


def test_a_stale_or_missing_table_is_found() -> None:
    tables = readme_tables.render()
    stale, changed = readme_tables.update(README.replace("| 3292.9 ± 499.0 |", "| 1.0 ± 1.0 |",
                                                         1), tables)
    assert "ppo" in changed and stale == README
    with pytest.raises(ValueError, match="missing \\['dhn'\\]"):
        readme_tables.update(re.sub(r"<!-- generated: dhn .*?<!-- end: dhn -->", "", README,
                                    flags=re.S), tables)


def _block(name: str) -> list[list[str]]:
    body = re.search(rf"<!-- generated: {name} .*?-->\n(.*?)<!-- end: {name} -->", README,
                     re.S)
    assert body is not None
    rows = [line for line in body.group(1).splitlines() if line.startswith("|")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[2:]]


def _numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", cell)]


def test_headline_numbers_are_table2_json() -> None:
    fam = TABLE2["std_ratio_family"]
    rows = _block("ppo")
    assert [r[0] for r in rows] == [t["env"] for t in fam["tasks"]]
    for cells, t in zip(rows, fam["tasks"], strict=True):
        arms = {r["arm"]: r for r in TABLE2["rows"] if r["env"] == t["env"]}
        ppo, pph = arms["PPO"], arms[fam["arm"]]
        assert _numbers(cells[1]) == [pph["n_seeds"]]
        assert _numbers(cells[2]) == [round(ppo["mean"], 1), round(ppo["std"], 1)]
        assert _numbers(cells[3]) == [round(pph["mean"], 1), round(pph["std"], 1)]
        ci, fw = pph["std_ratio_ci"], pph["std_ratio_ci_familywise"]
        assert _numbers(cells[4]) == [round(pph["std_ratio_vs_ppo"], 2), round(ci["low"], 2),
                                      round(ci["high"], 2)]
        assert _numbers(cells[5]) == [round(fw["low"], 2), round(fw["high"], 2)]
        assert _numbers(cells[6]) == [round(1 - pph["paper"]["std_reduction_pct"] / 100, 2)]
        assert CLAIMS[f"table2_std_{t['task'].lower()}"]["verdict"].startswith(cells[8])


def test_every_theory_claim_has_a_row() -> None:
    grouped = [i for _, _, ids in readme_tables.THEORY for i, _ in ids]
    theory = [i for i in CLAIMS if not i.startswith(("table2_", "fig4_", "fig6_", "sec53_"))]
    assert sorted(grouped) == sorted(theory)
    for cells in _block("theory"):
        assert cells[1], cells


def test_short_verdict() -> None:
    sv = readme_tables.short_verdict
    assert sv("does not hold: the fixed point is unique") == "does not hold"
    assert sv("holds only per task (ratio 0.73); family-wise") == "holds only per task"
    assert sv("holds") == "holds"
    assert sv("holds only as a bound |x| <= 1; more") == "holds only as a bound \\|x\\| <= 1"


def test_readme_python_quick_start_builds_valid_configs() -> None:
    """Every Python block of README.md imports what exists; the deep one's config validates."""
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert len(blocks) >= 2
    configs = 0
    for code in blocks:
        tree = ast.parse(code)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = importlib.import_module(node.module)
                for alias in node.names:
                    assert hasattr(mod, alias.name), (node.module, alias.name)
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "preset"):
                algos = importlib.import_module("kspin.deep.algos")
                cls = getattr(algos, node.func.value.id)
                args = [ast.literal_eval(a) for a in node.args]
                kw = {k.arg: eval(compile(ast.Expression(k.value), "README", "eval"))  # noqa: S307
                      for k in node.keywords}
                cls.preset(*args, **kw).validate(env=False)
                configs += 1
    assert configs >= 1


def test_paper_preset_numbers_are_the_section_of_table2_json() -> None:
    """The paper-preset stage's README table: its arms and numbers are those of table2.json's
    section for the stage (the agreement beside the std ratio); no such section is refused."""
    (sec,) = [s for s in TABLE2["sections"] if readme_tables.PAPER_PRESET_SECTION in s["title"]]
    arms = [r for r in sec["rows"] if r["env"] == "Hopper-v5"]
    rows = _block("paper_preset")
    assert [c[0] for c in rows] == [r["arm"] for r in arms]
    for cells, r in zip(rows, arms, strict=True):
        assert _numbers(cells[1]) == [round(r["mean"], 1), round(r["std"], 1)]
        assert _numbers(cells[4]) == [round(r["disagreement"], 3)]
        if r["is_baseline"]:
            assert cells[2] == cells[3] == cells[5] == "(baseline)"
            continue
        ci, aci = r["std_ratio_ci"], r["agreement_ratio_ci"]
        assert _numbers(cells[2]) == [round(x, 2) for x in (r["std_ratio_vs_ppo"], ci["low"],
                                                            ci["high"])]
        assert _numbers(cells[5]) == [round(x, 2) for x in (r["agreement_ratio_vs_baseline"],
                                                            aci["low"], aci["high"])]
        assert sum(_numbers(cells[6])) == r["n_seeds"]  # every seed's gait label counted
    with pytest.raises(SystemExit, match="one section titled"):
        readme_tables.paper_preset_table({**TABLE2, "sections": []}, CLAIMS)
