"""mkdocs hook: the site's home page is the repository's README.md.

README.md links to documentation pages as ``docs/<page>.md`` (right on GitHub, where it is
read from the repository root); on the site those pages sit at ``<page>.md``. Links to
files outside docs/ (``benchmarks/...``, ``paper_figs/...``) have no page on the site, so
they become code spans naming the file. Nothing else of the README changes, so the home
page cannot drift from it.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

_LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")


def home_page(readme: str) -> str:
    """README's text with its links re-pointed from the repository root to docs/."""

    def repoint(m: re.Match[str]) -> str:
        bang, text, target = m.groups()
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            return m.group(0)
        if target.startswith("docs/"):
            return f"{bang}[{text}]({target[len('docs/'):]})"
        # a file outside docs/: name it instead of linking to nothing
        return text if text.startswith("`") else f"`{target}`"

    return _LINK.sub(repoint, readme)


def on_files(files: Files, config) -> Files:
    readme = Path(config["config_file_path"]).parent / "README.md"
    files.append(File.generated(config, "index.md", content=home_page(readme.read_text())))
    return files
