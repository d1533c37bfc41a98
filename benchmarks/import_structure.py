"""The package's import structure: files, levels, imports, upward imports, cycles (JSON on stdout).

Nodes are the modules (files) of ``src/pdtilc_pin`` and ``benchmarks/`` (tests excluded); an edge is
one distinct "module A imports module B" pair, every import counted (top-level, inside functions and
under ``TYPE_CHECKING``). ``from .x import name`` is an edge to ``x.name`` when that is a module, else
to ``x`` (a package's ``__init__``). Figures:

- ``cycles``: strongly connected components of more than one module (their sizes in ``cycle_sizes``);
- ``levels``: the longest import chain of the component graph, in components (a cycle is one level);
- ``upward``: the imports that point against the best layering found (a greedy minimum feedback arc
  set, Eades–Lin–Smyth): 0 exactly when there is no cycle.

The ``core`` figures leave out ``app/`` and ``benchmarks/``. Run::

    python benchmarks/import_structure.py [--root src/pdtilc_pin] > structure.json
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def module_names(package: Path, bench: Path | None) -> dict[str, Path]:
    """Dotted module name → file."""
    out: dict[str, Path] = {}
    for path in sorted(package.rglob("*.py")):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    if bench is not None:
        for path in sorted(bench.glob("*.py")):
            out[f"benchmarks.{path.stem}"] = path
    return out


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The internal modules that ``name`` imports."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[str] = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                targets.append(sub if sub in modules else mod)
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        for target in targets:
            while target and target not in modules:  # "import pdtilc_pin.x.y" of a non-module: its owner
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def strongly_connected(nodes: list[str], edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in nodes:
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    advanced = True
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(sorted(comp))
    return out


def feedback_arcs(nodes: list[str], edges: dict[str, set[str]]) -> int:
    """Edges pointing backwards in the Eades–Lin–Smyth order (importers before the imported)."""
    rest = set(nodes)
    left: list[str] = []
    right: list[str] = []

    def out_deg(v: str) -> int:
        return sum(1 for w in edges[v] if w in rest)

    def in_deg(v: str) -> int:
        return sum(1 for u in rest if v in edges[u])

    while rest:
        changed = True
        while changed:
            changed = False
            for v in sorted(rest):
                if out_deg(v) == 0:  # imports nothing left: goes to the bottom
                    right.insert(0, v)
                    rest.discard(v)
                    changed = True
                elif in_deg(v) == 0:  # imported by nothing left: goes to the top
                    left.append(v)
                    rest.discard(v)
                    changed = True
        if rest:
            v = max(sorted(rest), key=lambda x: out_deg(x) - in_deg(x))
            left.append(v)
            rest.discard(v)
    order = {v: i for i, v in enumerate(left + right)}
    return sum(1 for u in nodes for w in edges[u] if order[w] < order[u])


def figures(modules: dict[str, Path], keep: set[str]) -> dict[str, object]:
    """The structure figures of the modules in ``keep``."""
    nodes = sorted(keep)
    edges = {v: {w for w in imports_of(v, modules[v], modules) if w in keep} for v in nodes}
    comps = strongly_connected(nodes, edges)
    comp_of = {v: i for i, c in enumerate(comps) for v in c}
    cedges = {i: {comp_of[w] for v in c for w in edges[v]} - {i} for i, c in enumerate(comps)}
    depth: dict[int, int] = {}

    def level(i: int) -> int:
        if i not in depth:
            depth[i] = 1 + max((level(j) for j in cedges[i]), default=0)
        return depth[i]

    sys.setrecursionlimit(10000)
    cycles = [c for c in comps if len(c) > 1]
    return {
        "files": len(nodes),
        "levels": max((level(i) for i in cedges), default=0),
        "imports": sum(len(e) for e in edges.values()),
        "upward": feedback_arcs(nodes, edges),
        "cycles": len(cycles),
        "cycle_sizes": sorted((len(c) for c in cycles), reverse=True),
        "cycle_members": cycles,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=str(ROOT / "src" / "pdtilc_pin"))
    parser.add_argument("--benchmarks", default=str(ROOT / "benchmarks"))
    args = parser.parse_args()
    modules = module_names(Path(args.root), Path(args.benchmarks))
    everything = set(modules)
    core = {m for m in modules if not m.startswith(("benchmarks", "pdtilc_pin.app"))}
    out = {"package_and_benchmarks": figures(modules, everything), "core": figures(modules, core)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
