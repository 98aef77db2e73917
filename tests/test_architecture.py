"""The layout the architecture page promises: no import circles, Lightning only in its package.

Built from every ``import`` statement of the package (module level and inside functions),
so a lazy import cannot hide a circle or a layering violation.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "tracs_plugins"


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _imports(name: str) -> list[tuple[str, int]]:
    """``(imported name, line)`` of every import in module ``name``, relative imports resolved."""
    path = MODULES[name]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                package = package[: len(package) - node.level + 1]
                base = ".".join(package + ([base] if base else []))
            out += [(f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base, node.lineno) for a in node.names]
    return out


def _internal(target: str) -> str | None:
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for name in MODULES:
        for target, _ in _imports(name):
            t = _internal(target)
            if t is not None and t != name:
                graph[name].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_circles() -> None:
    assert _cycles(_graph()) == []


def test_the_cycle_finder_finds_a_planted_circle() -> None:
    graph = _graph()
    graph["tracs_plugins.scene"].add("tracs_plugins.pipeline.scoring_pool")
    assert ["tracs_plugins.pipeline.scoring_pool", "tracs_plugins.scene"] in _cycles(graph)


def test_lightning_is_imported_only_under_tracs_plugins_lightning() -> None:
    offenders = [
        f"{MODULES[name].relative_to(PACKAGE.parent)}:{line} imports {target}"
        for name in MODULES if not name.startswith("tracs_plugins.lightning")
        for target, line in _imports(name)
        if target.split(".")[0] in ("lightning", "pytorch_lightning") or target.startswith("tracs_plugins.lightning")
    ]
    assert offenders == []


def test_the_library_never_imports_the_backbones() -> None:
    offenders = [f"{name}:{line}" for name in MODULES for target, line in _imports(name)
                 if target.split(".")[0] == "backbones"]
    assert offenders == []
