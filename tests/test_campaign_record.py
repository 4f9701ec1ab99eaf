"""The record of the Table 2 campaign, the paper-preset stages and the SAC stages
(benchmarks/campaign/, benchmarks/paper_preset/, benchmarks/sac/): every spec still parses, its archive agrees with it (a spec
edited after its points finished is refused by the parser), the halves that are pooled
into one arm share its setup, and the pinned stack is the one the archived points recorded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from kspin.deep.results import comparison_key
from kspin.deep.sweep import parse_spec

ROOT = Path(__file__).resolve().parents[1]
SPECS = [p for d in ("campaign", "paper_preset", "sac")
         for p in sorted((ROOT / "benchmarks" / d).glob("*.toml"))]


@pytest.fixture(autouse=True)
def _at_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # the specs' out and archive are relative to the repository


def test_every_spec_parses_against_its_archive() -> None:
    names = {p.stem for p in SPECS}
    assert {"stage1_hopper", "stage3_tasks", "stage3_ant_pph", "stage5a_ddpg",
            "stage5b_ddpg", "p1_hopper", "s1_halfcheetah"} <= names
    for path in SPECS:
        spec = parse_spec(path)  # checks each archived point's setup and seeds
        assert spec.points, path


def test_the_ant_halves_are_stage_3s_point() -> None:
    whole = next(p for p in parse_spec(ROOT / "benchmarks/campaign/stage3_tasks.toml").points
                 if p.name == "pph-authors-lam2^-9,env_id=Ant-v5")
    halves = parse_spec(ROOT / "benchmarks/campaign/stage3_ant_pph.toml").points
    assert sorted(s for p in halves for s in p.config.seeds) == list(whole.config.seeds)
    for p in halves:  # the same setup: paper_figs/table2.py pools them into the point's arm
        assert comparison_key(p.config.to_dict()) == comparison_key(whole.config.to_dict())
        assert p.dir.parent == whole.dir.parent


def pins() -> dict[str, str]:
    out = {}
    for line in (ROOT / "benchmarks/campaign/constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            out[name.strip().lower()] = version.strip()
    return out


def test_the_pinned_stack_is_the_one_the_archived_points_ran_under() -> None:
    want = pins()
    assert set(want) == {"torch", "numpy", "gymnasium", "mujoco"}
    systems = sorted((ROOT / "docs/results/table2/stage5b_ddpg").glob("*/system.json")) + sorted(
        (ROOT / "docs/results/paper_preset").glob("*/*/system.json"))
    assert len(systems) >= 6
    for path in systems:
        for entry in json.loads(path.read_text()):
            assert {k: entry[k].split("+")[0] for k in want} == want, path
