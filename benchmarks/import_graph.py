"""The import graph of a package, in numbers: its modules, the imports between them, the
cycles (strongly connected components of more than one module) and the imports made inside
a function (which can hide a cycle from a reader). Reads the source with grimp (which comes
with import-linter), imports nothing of the package itself, so it can measure an old
checkout too::

    python benchmarks/import_graph.py kspin.deep                # this checkout
    git worktree add --detach ../old a4992f6^ && \\
        PYTHONPATH=../old python benchmarks/import_graph.py kspin.deep --root ../old

Prints one summary line, each cycle's modules, and each function-local import (``--all``:
every edge too).
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

import grimp


def function_local_imports(root: Path, package: str) -> list[str]:
    """``module:line imported`` for each import statement inside a function body."""
    base = root / Path(*package.split("."))
    out = []
    for path in sorted(base.rglob("*.py")):
        mod = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and node.module and (
                        node.level or node.module.startswith(package.split(".")[0])):
                    out.append(f"{mod}:{node.lineno} {'.' * node.level}{node.module}")
                elif isinstance(node, ast.Import):
                    out += [f"{mod}:{node.lineno} {a.name}" for a in node.names
                            if a.name.startswith(package.split(".")[0])]
    return sorted(set(out))


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("package", help="a package or subpackage, e.g. kspin.deep")
    p.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1],
                   help="the checkout holding the package (default: this one)")
    p.add_argument("--all", action="store_true", help="print every edge too")
    a = p.parse_args(argv)
    top = a.package.split(".")[0]
    g = grimp.build_graph(top, cache_dir=None)
    mods = sorted(m for m in g.modules if m == a.package or m.startswith(a.package + "."))
    edges = {m: {x for x in g.find_modules_directly_imported_by(m) if x in mods} for m in mods}
    n_edges = sum(len(v) for v in edges.values())
    found = cycles(edges)
    local = function_local_imports(a.root, a.package)
    print(f"{a.package}: {len(mods)} modules, {n_edges} imports between them, "
          f"{len(found)} cycles ({sum(len(c) for c in found)} modules in them), "
          f"{len(local)} function-local imports of {top}")
    for c in found:
        print(f"cycle of {len(c)}: {' '.join(c)}")
    for line in local:
        print(f"function-local: {line}")
    if a.all:
        for m in mods:
            for x in sorted(edges[m]):
                print(f"{m} -> {x}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
