"""mkdocs hook: the site's home page is the repository's README.md, and the experiment
records that live beside their specs (``benchmarks/<stage>/README.md``) are pages too.

README.md links to documentation pages as ``docs/<page>.md`` (right on GitHub, where it is
read from the repository root); on the site those pages sit at ``<page>.md``. An experiment
record ``benchmarks/<stage>/README.md`` becomes the page ``records/<stage>.md`` (its text
unchanged), and links to it from README.md (``benchmarks/<stage>/README.md``) or from a page
in docs/ (``../benchmarks/<stage>/README.md``) are re-pointed there. Links to other files
outside docs/ (``benchmarks/...``, ``paper_figs/...``) have no page on the site, so they
become code spans naming the file. Nothing else of a page changes, so the site cannot drift
from the repository.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files
from mkdocs.structure.pages import Page

_LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s#]+)(#[^)\s]*)?\)")

RECORDS = ("campaign", "paper_preset", "sac")
"""The stages whose ``benchmarks/<stage>/README.md`` is a page ``records/<stage>.md``."""


def record_page(repo_path: str) -> str | None:
    """``benchmarks/<stage>/README.md`` (a path from the repository root) -> its page
    ``records/<stage>.md``, or None for any other path."""
    m = re.fullmatch(r"benchmarks/([a-z0-9_]+)/README\.md", repo_path)
    return f"records/{m.group(1)}.md" if m and m.group(1) in RECORDS else None


def _site_dir(page_dir: str) -> str:
    """The folder on the site of a page read from ``page_dir`` (from the repository root):
    docs/ is the site's root, README.md its home page, a record its ``records/`` page."""
    if page_dir == "docs" or page_dir.startswith("docs/"):
        return posixpath.relpath(page_dir, "docs")
    if record_page(posixpath.join(page_dir, "README.md")) is not None:
        return "records"
    return "."


def repoint_links(text: str, page_dir: str, records_only: bool = False) -> str:
    """The links of a page read from ``page_dir`` (its folder from the repository root: ``""``
    for README.md, ``"docs"`` or ``"docs/results"`` for pages in docs/) re-pointed to the
    site's layout, whose root is docs/; ``records_only``: only the links to an experiment
    record, every other link kept as it is (a page of docs/)."""

    def repoint(m: re.Match[str]) -> str:
        bang, text, target, anchor = m.groups()
        anchor = anchor or ""
        if re.match(r"[a-z]+:", target):
            return m.group(0)
        repo_path = posixpath.normpath(posixpath.join(page_dir, target))
        site_dir = _site_dir(page_dir)
        page = record_page(repo_path)
        if records_only and page is None:
            return m.group(0)
        if repo_path.startswith("docs/"):
            new = posixpath.relpath(repo_path[len("docs/"):], site_dir)
            return f"{bang}[{text}]({new}{anchor})"
        if page is not None:
            return f"{bang}[{text}]({posixpath.relpath(page, site_dir)}{anchor})"
        # a file outside docs/: name it instead of linking to nothing
        return text if text.startswith("`") else f"`{repo_path}`"

    return _LINK.sub(repoint, text)


def home_page(readme: str) -> str:
    """README's text with its links re-pointed from the repository root to docs/."""
    return repoint_links(readme, "")


def on_files(files: Files, config: MkDocsConfig) -> Files:
    root = Path(config["config_file_path"]).parent
    files.append(File.generated(config, "index.md",
                                content=home_page((root / "README.md").read_text())))
    for stage in RECORDS:  # one missing leaves its nav entry dangling: the strict build fails
        path = root / "benchmarks" / stage / "README.md"
        if not path.is_file():
            continue
        text = path.read_text()
        files.append(File.generated(config, f"records/{stage}.md",
                                    content=repoint_links(text, f"benchmarks/{stage}")))
    return files


def on_page_markdown(markdown: str, page: Page, config: MkDocsConfig, files: Files) -> str:
    """Pages of docs/ keep their links, except those to an experiment record."""
    src = page.file.src_uri
    if src == "index.md" or src.startswith("records/"):
        return markdown
    page_dir = posixpath.dirname(posixpath.join("docs", src))
    return repoint_links(markdown, page_dir, records_only=True)
