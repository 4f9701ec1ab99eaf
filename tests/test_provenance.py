"""docs/results/table2/provenance.json against the archive it describes (benchmarks/provenance.py
writes it): every archived point is in it, every recorded fact is what the point's files say
(read again here), every inferred fact names its source (a commit, or a document that still
says it), and the points without a system.json are the ones marked so. JSON reading only;
``python benchmarks/provenance.py --check`` checks the commits and quotes against git."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "docs/results/table2"
_spec = importlib.util.spec_from_file_location("provenance_script",
                                               ROOT / "benchmarks/provenance.py")
assert _spec is not None and _spec.loader is not None
prov = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(prov)

DATA = json.loads((ARCHIVE / "provenance.json").read_text())
POINTS = {(stage, name): p for stage, s in DATA["stages"].items()
          for name, p in s["points"].items()}
HEX = re.compile(r"[0-9a-f]{7,40}")


def test_every_archived_point_of_every_stage_is_in_it() -> None:
    assert DATA["schema"] == prov.SCHEMA
    stages = sorted(p.name for p in ARCHIVE.iterdir() if p.is_dir())
    assert stages == sorted(DATA["stages"]) == sorted(prov.STAGES)
    on_disk = {(p.parent.parent.name, p.parent.name) for p in ARCHIVE.glob("*/*/config.json")}
    assert on_disk == set(POINTS)
    for (stage, name), p in POINTS.items():
        path = ARCHIVE / stage / name
        assert p["dir"] == str(path.relative_to(ROOT))
        assert p["files"] == sorted(f.name for f in path.iterdir() if f.is_file())
        for spec in DATA["stages"][stage]["specs"]:
            assert (ROOT / spec["spec"]).is_file()


@pytest.mark.parametrize("key", sorted(POINTS), ids="/".join)
def test_every_recorded_fact_is_what_the_archive_says(key: tuple[str, str]) -> None:
    path = ARCHIVE.joinpath(*key)
    facts = [f for f in prov.iter_facts(POINTS[key]) if f["status"] == "recorded"]
    assert facts
    for fact in facts:
        (src,) = fact["sources"]
        assert src["file"] in ("system.json", "provenance.json", "config.json", "eval.json")
        got = prov.read_source(path, src)
        if src["take"] == "contains":
            assert isinstance(fact["value"], str) and fact["value"] in got, (src, fact)
        else:
            assert got == fact["value"], (src, fact)


def _texts() -> dict[str, str]:
    docs = {s["doc"] for f in prov.iter_facts(DATA) for s in f.get("sources", []) if "doc" in s}
    return {d: prov.normalised((ROOT / d).read_text()) for d in docs}


def test_every_inferred_fact_names_its_source() -> None:
    texts = _texts()
    statuses = {"recorded", "inferred", "unknown"}
    n = 0
    for fact in prov.iter_facts(DATA):
        assert fact["status"] in statuses, fact
        if fact["status"] == "unknown":
            assert fact["value"] is None and fact["note"], fact
            continue
        assert fact["value"] is not None and fact["sources"], fact
        if fact["status"] != "inferred":
            continue
        n += 1
        for src in fact["sources"]:
            if "doc" in src:  # the document still says it
                assert prov.normalised(src["quote"]) in texts[src["doc"]], src
            else:
                assert HEX.fullmatch(src["commit"]) and (src.get("quote") or src.get("what")), src
    assert n > 0


def test_the_points_without_system_json_are_the_ones_marked() -> None:
    without = {k for k in POINTS if not (ARCHIVE.joinpath(*k) / "system.json").is_file()}
    marked = {k for k, p in POINTS.items() if not p["has_system_json"]}
    assert without == marked
    assert len(marked) == 13  # stage 1's five, stage 3's seven, stage 5a's adopted DDPG run
    assert {s for s, _ in marked} == {"stage1_hopper", "stage3_tasks", "stage5a_ddpg"}
    for k in marked:  # their stack and CPU are not read from a system.json
        p = POINTS[k]
        assert all(src.get("file") != "system.json"
                   for f in prov.iter_facts(p) for src in f.get("sources", []))


def _setup(stage: str, point: str) -> dict[str, Any]:
    p = POINTS[(stage, point)]
    return {"mujoco": p["stack"]["mujoco"]["value"],
            "threads": p["run"]["torch_threads"]["value"],
            "seeds": p["run"]["seeds"]["value"]}


def test_the_pooled_halfcheetah_ddpg_baseline_mixes_two_setups() -> None:
    point = "ddpg,env_id=HalfCheetah-v5"
    assert _setup("stage5a_ddpg", point) == {"mujoco": "4.0.1", "threads": 1,
                                             "seeds": [0, 1, 2, 3, 4]}
    assert _setup("stage5b_ddpg", point) == {"mujoco": "4.1.0", "threads": 2,
                                             "seeds": [5, 6, 7, 8, 9]}


def test_table2_names_the_pooled_setups() -> None:
    """docs/results/table2.md/.json (paper_figs/table2.py) footnote the pooled DDPG arm with
    the setups provenance.json gives its runs."""
    table = json.loads((ROOT / "docs/results/table2.json").read_text())
    (note,) = table["pooled_setups"]
    assert (note["env"], note["arm"]) == ("HalfCheetah-v5", "DDPG")
    for run in note["runs"]:
        stage, point = Path(run["run"]).parts[-2:]
        want = _setup(stage, point)
        assert (run["mujoco"], run["torch_threads"], run["seeds"]) == (
            want["mujoco"], want["threads"], want["seeds"])
    md = (ROOT / "docs/results/table2.md").read_text()
    assert "† DDPG: pooled from runs of different setups, seeds 0-4" in md
    assert "7691.7 ± 987.6 †" in md


def test_claims_and_fig4_name_the_pooled_setups() -> None:
    """The claims row of Fig. 4's DDPG family on HalfCheetah (docs/claims.json, written by
    paper_figs/claims.py) states the pooled baseline's setups beside its numbers, and Fig. 4's
    curves (paper_figs/fig4_returns.py) mark that arm, and only that arm, as pooled."""
    rows = {r["id"]: r for r in json.loads((ROOT / "docs/claims.json").read_text())["rows"]}
    summary = rows["fig4_ddpg_halfcheetah"]["summary"]
    assert ("DDPG 7691.7 ± 987.6 (10 seeds; pooled from runs of different setups: seeds 0-4 "
            "under MuJoCo 4.0.1 and 1 torch thread, seeds 5-9 under MuJoCo 4.1.0 and 2 torch "
            "threads") in summary
    assert "pooled" not in rows["fig4_ddpg_hopper"]["summary"]
    import sys
    sys.path.insert(0, str(ROOT / "paper_figs"))
    from fig4_returns import collect

    from kspin.deep.results import find_runs
    arms = collect(find_runs([ARCHIVE / "stage5a_ddpg", ARCHIVE / "stage5b_ddpg"]),
                   "charts/episodic_return")
    assert {(a.env, a.label) for a in arms if a.mixed_setups} == {("HalfCheetah-v5", "DDPG")}
