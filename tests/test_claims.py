"""The audit (paper_figs/claims.py: claims_theory, empirical_claims, claims_report) in quick mode:
files and verdicts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def audit(tmp_path_factory) -> dict:
    """The quick audit, run once, with one synthetic PPO run directory as ``--results`` (so
    that the empirical claims' rows come too; their verdicts are tested on synthetic runs in
    tests/test_paper_figs.py)."""
    from test_paper_figs import PPO_CFG, _fake_run

    out = tmp_path_factory.mktemp("claims")
    results = tmp_path_factory.mktemp("results")
    gaits = ["hopping"] * 10 + ["diving"] * 10
    h_last = [-6.0 + 0.01 * s for s in range(10)] + [-3.0 + 0.01 * s for s in range(10)]
    _fake_run(results / "ppo", PPO_CFG, [3000.0 + s for s in range(20)], gaits, [-1.0] * 20,
              h_last)
    proc = subprocess.run([sys.executable, str(ROOT / "paper_figs/claims.py"), "--quick",
                           "--out", str(out), "--results", str(results),
                           "--stage", "again", str(results)], capture_output=True,
                          text=True, cwd=ROOT, timeout=600,  # a hang guard: ~12 s alone
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "claims.json").read_text())
    return {"json": data, "md": (out / "claims.md").read_text(),
            "rows": {r["id"]: r for r in data["rows"]}}


def test_the_command_line_adds_the_empirical_claims(audit, tmp_path) -> None:
    md = audit["md"]
    assert "## The paper's empirical claims, against this project's runs" in md
    assert "--results" in md.splitlines()[2]
    emp = [x for x in audit["json"]["rows"] if x.get("kind") == "empirical"]
    assert {x["id"] for x in emp} >= {"table2_std_hopper", "fig6_hvalue", "fig4_ddpg_hopper",
                                      "table2_std_hopper_again", "table2_gaits_hopper_again"}
    assert "--stage again" in md.splitlines()[2]
    bad = subprocess.run([sys.executable, str(ROOT / "paper_figs/claims.py"), "--quick",
                          "--out", str(tmp_path), "--results", str(tmp_path / "nothing")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert bad.returncode != 0 and "paths" in bad.stderr


def _v(audit: dict, cid: str) -> str:
    r = audit["rows"][cid]
    assert r["status"] == "computed", r["status"]
    return r["verdict"]


def test_files_and_rows(audit) -> None:
    assert audit["md"].startswith("# Audit of the paper's claims")
    assert "| # | Section / eq." in audit["md"]
    for r in audit["json"]["rows"]:
        assert r["status"] == "computed" or r["status"].startswith("not computed")
        if r["status"] == "computed":
            assert r["verdict"].startswith(("holds", "does not hold")), r["verdict"]
    assert audit["json"]["regularized_table"]


def test_gamma1_multiple_fixed_points(audit) -> None:
    assert _v(audit, "fig1a").startswith("holds")
    assert audit["rows"]["fig1a"]["numbers"]["n_distinct_limits"] > 1
    assert _v(audit, "fig1c").startswith("holds")
    assert _v(audit, "fig1b").startswith("holds only when demands arbitrarily close to 0")


def test_appendix_a_uniqueness_does_not_hold(audit) -> None:
    for cid in ("appA_a", "appA_b", "appA_c", "appA_c_threshold"):
        assert _v(audit, cid).startswith("does not hold"), cid
    for cid in ("appA_a", "appA_b", "appA_c"):
        nums = audit["rows"][cid]["numbers"]
        assert nums["n_distinct_limits"] == 1
        assert nums["contraction_sup_ratio"] <= nums["gamma"] + 1e-9
    assert _v(audit, "appA_eq19").startswith("holds")


def test_H_values_and_regularised_iteration(audit) -> None:
    assert _v(audit, "sec33_H").startswith("does not hold")
    assert _v(audit, "appA_H").startswith("does not hold")
    assert _v(audit, "sec33_reg_shortest_path").startswith("holds only when H is read as 'min'")
    assert _v(audit, "sec33_reg_blackmailer").startswith("holds")
    assert _v(audit, "sec33_reg_optimal_stopping").startswith("does not hold")


def test_theorems(audit) -> None:
    assert _v(audit, "eq7") == "holds"
    assert _v(audit, "theorem1") == "holds"
    assert _v(audit, "corollary1").startswith("holds")
    assert _v(audit, "truncation").startswith("holds only as an absolute bound")


def test_lq_and_variance_rows_present(audit) -> None:
    ids = set(audit["rows"])
    assert {"theorem2", "corollary2", "corollary3"} <= ids or any("lq" in i for i in ids)
    assert any(i.startswith("appE") for i in ids)
