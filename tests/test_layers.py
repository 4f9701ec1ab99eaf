"""kspin's modules import one way (the import-linter contracts in pyproject.toml, the layers of
docs/deep.md), and no module imports another's private name."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_layer_contracts_hold() -> None:
    cli = pytest.importorskip("importlinter.cli")
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True,
                                no_logo=True) == 0
    finally:
        os.chdir(cwd)


def _private_imports(path: Path, root: Path = ROOT) -> list[str]:
    """``file:line: module.name`` for each private name imported from a kspin module,
    absolute (``from kspin.x import _y``) or relative (``from .x import _y``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            continue
        module = "." * node.level + (node.module or "")
        if node.level or module.startswith("kspin"):
            out += [f"{path.relative_to(root)}:{node.lineno}: {module}.{a.name}"
                    for a in node.names if a.name.startswith("_") and a.name != "__version__"]
    return out


def test_no_module_imports_a_private_name_of_another() -> None:
    found = [hit for p in sorted((ROOT / "kspin").rglob("*.py")) for hit in _private_imports(p)]
    assert found == []


def test_the_private_name_check_sees_one(tmp_path: Path) -> None:
    p = tmp_path / "probe.py"
    p.write_text("import os\nfrom .values import _x, y\n\n\ndef f():\n"
                 "    from kspin.deep.run import _tensors\n")
    assert _private_imports(p, tmp_path) == ["probe.py:2: .values._x",
                                             "probe.py:6: kspin.deep.run._tensors"]
