"""The package graph of uav_soil and sim_vehicle, and whether it has a circle.

``python -m uav_soil._layers`` prints every package (a sub-package of uav_soil, a top-level
module, or sim_vehicle) with the packages it imports, in layers from the bottom up, and exits 1
naming the circle when there is one. Every import counts: at module level, inside functions
(imported on first use) and under ``TYPE_CHECKING``, since each is a dependency a reader must
follow. ``tests/test_layers.py`` runs it, and checks that no module is over 500 lines.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable
from pathlib import Path

__all__ = ["cycles", "layers", "package_graph"]

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("uav_soil", "sim_vehicle")


def _node(module: str, root: Path) -> str:
    """The package a module belongs to: ``uav_soil.flight`` for ``uav_soil.flight._planner``,
    ``uav_soil.plan`` for a top-level module, ``sim_vehicle`` for all of sim_vehicle."""
    parts = module.split(".")
    if parts[0] == "sim_vehicle" or len(parts) == 1:
        return parts[0]
    return ".".join(parts[:2])


def _imports(path: Path, module: str) -> Iterable[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    pkg = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            yield from (a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                base = pkg.split(".")
                base = base[: len(base) - n.level + 1]
                yield ".".join([*base, n.module] if n.module else base)
            elif n.module:
                yield n.module


def package_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Package -> the packages it imports (of uav_soil and sim_vehicle only; the root
    ``uav_soil/__init__.py`` is a node of its own)."""
    graph: dict[str, set[str]] = {}
    for top in PACKAGES:
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            src = _node(module, root)
            graph.setdefault(src, set())
            for target in _imports(path, module):
                if target.split(".")[0] not in PACKAGES:
                    continue
                dst = _node(target, root)
                if dst != src:
                    graph[src].add(dst)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layers(graph: dict[str, set[str]]) -> list[list[str]]:
    """Packages in layers: each imports only packages of the layers below it (a circle's
    packages, which cannot be layered, come last together)."""
    placed: set[str] = set()
    out: list[list[str]] = []
    rest = set(graph)
    while rest:
        layer = sorted(v for v in rest if graph[v] <= placed)
        if not layer:
            out.append(sorted(rest))
            break
        out.append(layer)
        placed |= set(layer)
        rest -= set(layer)
    return out


def main() -> int:
    graph = package_graph()
    for i, layer in enumerate(layers(graph)):
        print(f"layer {i}")
        for v in layer:
            print(f"  {v:26s} imports {', '.join(sorted(graph[v])) or '-'}")
    found = cycles(graph)
    for c in found:
        print(f"CIRCLE: {' <-> '.join(c)}", file=sys.stderr)
    if not found:
        print("no circle")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
