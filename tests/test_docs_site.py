"""The documentation site builds with ``--strict`` (what ``python3 dev.py docs`` runs), and its
configuration really fails on a broken link or anchor."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings")
pytest.importorskip("material")

sys.path.insert(0, str(ROOT / "docs" / "hooks"))
from readme_home import RECORDS, home_page, repoint_links  # noqa: E402


def mkdocs_build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
        cwd=config.parent, capture_output=True, text=True, env=env, timeout=300,
    )


def test_site_builds_strict(tmp_path: Path) -> None:
    site = tmp_path / "site"
    res = mkdocs_build(ROOT / "mkdocs.yml", site)
    assert res.returncode == 0, res.stderr[-4000:]
    # the home page is the README, the guides and the API reference are there
    home = (site / "index.html").read_text()
    assert "What kspin is" in home or "kspin" in home
    for page in ("exact", "deep", "results", "claims", "api/exact", "api/deep", "api/algos",
                 "api/sweeps", "api/sb3"):
        assert (site / page / "index.html").is_file(), page
    api = (site / "api" / "deep" / "index.html").read_text()
    assert "hterm_objective" in api and "load_policy" in api
    assert "SACConfig" in (site / "api" / "algos" / "index.html").read_text()
    # the experiment records beside their specs are pages, and results.md links to them
    for stage in RECORDS:
        record = (ROOT / "benchmarks" / stage / "README.md").read_text()
        page = (site / "records" / stage / "index.html").read_text()
        assert record.splitlines()[0].lstrip("# ").split(" (")[0].split("'")[0] in page, stage
    results = (site / "results" / "index.html").read_text()
    assert 'href="../records/campaign/#how-the-results-were-produced"' in results
    assert 'href="../records/paper_preset/"' in results


def test_site_config_fails_on_broken_links(tmp_path: Path) -> None:
    """The same mkdocs.yml (nav cut to one page) on a page with a missing page and a missing
    anchor: the strict build must fail, naming both."""
    cfg = (ROOT / "mkdocs.yml").read_text()
    head = cfg.split("\nnav:")[0].replace("docs/hooks/readme_home.py",
                                          str(ROOT / "docs" / "hooks" / "readme_home.py"))
    head = head.replace("paths: [.]", f"paths: [{ROOT}]")
    (tmp_path / "mkdocs.yml").write_text(head + "\nnav:\n  - Home: index.md\n  - Page: page.md\n")
    (tmp_path / "README.md").write_text("# home\n\n[page](docs/page.md)\n")
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "page.md").write_text("# Page\n\n[gone](missing.md) and [here](#no-such-heading)\n")
    res = mkdocs_build(tmp_path / "mkdocs.yml", tmp_path / "site")
    assert res.returncode != 0
    assert "missing.md" in res.stderr and "no-such-heading" in res.stderr
    shutil.rmtree(tmp_path / "site", ignore_errors=True)


def test_home_page_links() -> None:
    text = ("[a](docs/exact.md) ![f](docs/figures/x.png) [b](benchmarks/run.py) "
            "[`c`](paper_figs/c.py) [d](https://example.org/x) [e](#top)")
    assert home_page(text) == ("[a](exact.md) ![f](figures/x.png) `benchmarks/run.py` "
                               "`c` [d](https://example.org/x) [e](#top)")


def test_record_links() -> None:
    """Links to an experiment record, from README, a page of docs/ and a page below it, land
    on its page; other files outside docs/ are named; links inside docs/ are kept."""
    assert repoint_links("[r](benchmarks/sac/README.md#status)", "") == "[r](records/sac.md#status)"
    assert (repoint_links("[r](../benchmarks/campaign/README.md) [p](claims.md#x)", "docs")
            == "[r](records/campaign.md) [p](claims.md#x)")
    assert (repoint_links("[r](../../benchmarks/paper_preset/README.md) [t](../results.md)",
                          "docs/results") == "[r](../records/paper_preset.md) [t](../results.md)")
    assert repoint_links("[x](../benchmarks/other/README.md)", "docs") == "`benchmarks/other/README.md`"
    assert repoint_links("[s](p1_hopper.toml)", "benchmarks/paper_preset") == (
        "`benchmarks/paper_preset/p1_hopper.toml`")
    # a record's own links, from its page records/<stage>.md
    assert (repoint_links("[d](../../docs/results.md#x) [c](../campaign/README.md)",
                          "benchmarks/sac") == "[d](../results.md#x) [c](campaign.md)")
