"""The import graph of the package: which package imports which, and whether any cycle exists.

Every ``import`` and ``from ... import`` statement counts, at any depth (function-level,
lazy imports included), and so does ``importlib.import_module("literal")``: a lazy import is
still a dependency.  ``if TYPE_CHECKING:`` blocks are skipped (annotations only).  Not seen:
``import_module`` with a computed name and ``__import__``; only the five packages are scanned
(not ``scripts/``, ``benchmarks/``, ``tests/``).

``__main__`` modules are entry points (``python -m PKG``): nothing imports them, so they cannot
close a cycle, and they may import upward (``rabbit_hzd/__main__.py`` runs the applications'
command line); they are listed apart and left out of the package edges.  Every other edge
must go down the layers of :data:`LAYERS`.  Prints the package-level edges with the modules
that create them, the entry points, then any cycle among packages and among modules and any
edge that goes up a layer, and exits 1 if there is one.

Usage::

    python scripts/import_graph.py            # table + verdict, exit status 0 / 1
    python scripts/import_graph.py --json     # {"packages": {...}, "package_cycles": [...], ...}
"""
from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rabbit_hzd", "bezier_gaits", "poincare", "rl", "rabbit_lab")
"""The packages of the distribution, in their intended layer order (lowest first)."""

LAYERS = {"rabbit_hzd": 0, "bezier_gaits": 1, "poincare": 2, "rl": 2, "rabbit_lab": 3}
"""Layer of each package: a module imports only packages of lower layers (or its own)."""


def is_entry_point(module: str) -> bool:
    """``pkg.__main__``: run by ``python -m pkg``, imported by nothing."""
    return module.rsplit(".", 1)[-1] == "__main__"


def module_name(path: Path) -> str:
    """Dotted module name of a source file under ROOT (``pkg/__init__.py`` -> ``pkg``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(path: Path, known: set[str]) -> set[str]:
    """Modules of ``known`` that the file at ``path`` imports (any depth, lazy ones included)."""
    name = module_name(path)
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    found: set[str] = set()

    def resolve(target: str) -> None:
        # the longest known prefix: "rabbit_hzd.gait.load_gait" -> "rabbit_hzd.gait"
        parts = target.split(".")
        for n in range(len(parts), 0, -1):
            cand = ".".join(parts[:n])
            if cand in known:
                if cand != name:
                    found.add(cand)
                return

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                resolve(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                resolve(f"{mod}.{alias.name}")  # a submodule, or a name of mod
        elif (isinstance(node, ast.Call) and isinstance(node.func, (ast.Attribute, ast.Name))
              and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            resolve(node.args[0].value)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def module_graph() -> dict[str, set[str]]:
    """module -> modules it imports, for every module of :data:`PACKAGES`."""
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    known = {module_name(p) for p in files}
    return {module_name(p): imports_of(p, known) for p in files}


def package_graph(modules: dict[str, set[str]]) -> dict[str, dict[str, list[str]]]:
    """package -> {imported package: [importing modules]} (edges between different packages)."""
    out: dict[str, dict[str, list[str]]] = {pkg: {} for pkg in PACKAGES}
    for mod, deps in modules.items():
        if is_entry_point(mod):
            continue
        src = mod.split(".")[0]
        for dep in sorted(deps):
            dst = dep.split(".")[0]
            if dst != src:
                out[src].setdefault(dst, [])
                if mod not in out[src][dst]:
                    out[src][dst].append(mod)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    result: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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
                result.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return sorted(result)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    modules = module_graph()
    packages = package_graph(modules)
    pkg_cycles = cycles({p: set(d) for p, d in packages.items()})
    mod_cycles = cycles(modules)
    upward = [f"{mod} -> {dst}" for src, edges in packages.items() for dst, mods in edges.items()
              if LAYERS[dst] >= LAYERS[src] for mod in mods]
    entry = {mod: sorted({d.split(".")[0] for d in deps} - {mod.split(".")[0]})
             for mod, deps in sorted(modules.items()) if is_entry_point(mod)}
    if args.json:
        print(json.dumps({"packages": packages, "package_cycles": pkg_cycles,
                          "module_cycles": mod_cycles, "upward_imports": upward,
                          "entry_points": entry}, indent=1))
    else:
        print("package-level imports (lazy ones included):")
        for src in PACKAGES:
            for dst, mods in sorted(packages[src].items()):
                print(f"  {src:<13} -> {dst:<13} ({len(mods)} modules: {', '.join(mods[:4])}"
                      + (", ..." if len(mods) > 4 else "") + ")")
        print("entry points (python -m PKG; may import upward): " + ", ".join(
            f"{m} -> {', '.join(d) or 'its own package'}" for m, d in entry.items()))
        print(f"package cycles: {pkg_cycles or 'none'}")
        print(f"module cycles: {mod_cycles or 'none'}")
        print(f"imports up a layer: {upward or 'none'}")
    return 1 if pkg_cycles or mod_cycles or upward else 0


if __name__ == "__main__":
    sys.exit(main())
