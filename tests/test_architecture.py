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


#: The core's layers, lowest first (docs/architecture.md, "Layers"): a module imports only its own
#: layer and the ones below it. ``tracs_plugins.<name>`` (a package or a top-level module).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "files", "vocabulary", "constants", "config_io", "runtime", "contracts", "frames", "av2io",
     "sources", "scene", "cache", "other_agents", "recorded_agents", "adapters", "resources"),
    ("resin", "starmap", "metrics", "scoring"),
    ("scorer", "explain"),
    ("trust",),
    ("pipeline",),
    ("reports",),
    ("jobs",),
    ("audit", "rules", "stream", "sim", "agentic"),
    ("lightning", "cli"),
)


def _layer(module: str) -> int | None:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else ""
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    return None


def test_every_package_has_a_layer() -> None:
    unplaced = sorted({m.split(".")[1] for m in MODULES if "." in m and _layer(m) is None})
    assert unplaced == [], f"add these to LAYERS (and docs/architecture.md): {unplaced}"


def test_no_import_runs_up_the_layers() -> None:
    offenders = []
    for name in MODULES:
        for target, line in _imports(name):
            t = _internal(target)
            if t is None or t == "tracs_plugins" or name == "tracs_plugins":
                continue
            mine, theirs = _layer(name), _layer(t)
            if mine is not None and theirs is not None and theirs > mine:
                offenders.append(f"{MODULES[name].relative_to(PACKAGE.parent)}:{line} imports {t} "
                                 f"(layer {LAYERS[theirs]} above {LAYERS[mine]})")
    assert offenders == []


def test_no_circles_between_packages() -> None:
    graph: dict[str, set[str]] = {}
    for a, targets in _graph().items():
        pa = a.split(".")[1] if "." in a else a
        graph.setdefault(pa, set())
        for b in targets:
            pb = b.split(".")[1] if "." in b else b
            graph.setdefault(pb, set())
            if pa != pb:
                graph[pa].add(pb)
    assert _cycles(graph) == []


#: What the rule engine may import from the rest of the package: it is the lowest layer.
RESIN_MAY_IMPORT = ("errors", "files", "sources", "vocabulary", "resources", "resin")


def test_resin_imports_only_the_layers_below_it() -> None:
    offenders = [
        f"{MODULES[name].relative_to(PACKAGE.parent)}:{line} imports {target}"
        for name in MODULES if name == "tracs_plugins.resin" or name.startswith("tracs_plugins.resin.")
        for target, line in _imports(name)
        if (t := _internal(target)) is not None and (t.split(".") + [""])[1] not in RESIN_MAY_IMPORT
    ]
    assert offenders == [], "tracs_plugins/resin/ must not import the layers above it:\n" + "\n".join(offenders)


def test_every_starmap_module_is_at_most_400_lines() -> None:
    long = {str(p.relative_to(PACKAGE.parent)): n for p in sorted((PACKAGE / "starmap").glob("*.py"))
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 400}
    assert long == {}, f"split these StaR Map modules (one job each, at most 400 lines): {long}"
