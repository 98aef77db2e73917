"""The compiled decision diagram as a plain graph (nodes, edges, labels), before any drawing.

``tracs rules draw`` builds this data first and renders it second, so what is drawn can
be tested against the diagram itself: one node per reachable diagram node, one edge per
distinct child carrying the set of values that lead there, labelled in the program's own
terms (an interval between the thresholds the program compares the source with,
``true``/``false`` for booleans and clause coins). :func:`to_dot` writes the same data as
Graphviz text for users who have Graphviz.
"""

from __future__ import annotations

from dataclasses import dataclass

from tracs_plugins import vocabulary as voc

from .compiler import CompiledDiagram, Variable
from .errors import Diagnostic, ResinError
from .grounder import _clause_variables
from .mdd import FALSE, TRUE

__all__ = [
    "DiagramGraph",
    "GraphEdge",
    "GraphNode",
    "ResinDrawError",
    "diagram_graph",
    "interval_bounds",
    "specialisation",
    "to_dot",
    "value_label",
    "values_label",
]


class ResinDrawError(ResinError):
    """A circuit cannot be drawn as asked (unknown class, output path or format)."""


@dataclass(frozen=True)
class GraphNode:
    """One drawn node. ``kind``: ``"target"``, ``"variable"``, ``"true"`` or ``"false"``.

    ``ref`` is the diagram node (``mdd`` index) a variable or terminal node stands for,
    or the target key for a target node; ``var`` the diagram variable it tests.
    """

    id: str
    label: str
    kind: str
    ref: int | str
    var: int | None = None
    role: str | None = None


@dataclass(frozen=True)
class GraphEdge:
    """``src`` -> ``dst`` taken for the variable values ``values`` (empty for a target's edge)."""

    src: str
    dst: str
    label: str
    values: frozenset[int] = frozenset()


@dataclass
class DiagramGraph:
    """Nodes and edges of the diagrams of some targets, roots first, children after parents."""

    nodes: list[GraphNode]
    edges: list[GraphEdge]
    title: str

    def node(self, node_id: str) -> GraphNode:
        return self._by_id()[node_id]

    def out_edges(self, node_id: str) -> list[GraphEdge]:
        return [e for e in self.edges if e.src == node_id]

    def _by_id(self) -> dict[str, GraphNode]:
        return {n.id: n for n in self.nodes}


def _number(x: float) -> str:
    return f"{x:g}"


def interval_bounds(var: Variable, value: int) -> tuple[float | None, bool, float | None, bool]:
    """``(low, low_closed, high, high_closed)`` of interval ``value`` of a numeric variable.

    ``var.cuts`` are sorted ``(t, inclusive)``; "below" a cut means ``x < t`` (exclusive)
    or ``x <= t`` (inclusive), and interval ``v`` holds the ``x`` below cut ``v`` but not
    below cut ``v - 1``. ``None`` is an open end (minus or plus infinity).
    """
    low = high = None
    low_closed = high_closed = False
    if value > 0:
        t, inclusive = var.cuts[value - 1]
        low, low_closed = t, not inclusive  # not below (t, excl) is x >= t; not below (t, incl) is x > t
    if value < len(var.cuts):
        t, inclusive = var.cuts[value]
        high, high_closed = t, inclusive
    return low, low_closed, high, high_closed


def _bounds_text(low: float | None, low_closed: bool, high: float | None, high_closed: bool) -> str:
    if low is None and high is None:
        return "any"
    if low is None:
        return ("<= " if high_closed else "< ") + _number(high)  # type: ignore[arg-type]
    if high is None:
        return (">= " if low_closed else "> ") + _number(low)
    if low == high:
        return "= " + _number(low)
    return ("[" if low_closed else "(") + f"{_number(low)}, {_number(high)}" + ("]" if high_closed else ")")


def value_label(var: Variable, value: int) -> str:
    """The text of one value of a variable: an interval, or ``false``/``true``."""
    if var.role == "interval":
        return _bounds_text(*interval_bounds(var, value))
    if var.role == "categorical":
        return var.categories[value]
    if var.role == "pair":
        return ("<", "=", ">")[value] + f" {var.other}"
    if var.arity == 2:
        return ("false", "true")[value]
    return str(value)  # pragma: no cover - every variable role is interval, categorical, pair or two-valued


def values_label(var: Variable, values: frozenset[int]) -> str:
    """The text of a set of values; consecutive intervals merge into one (``<= 3``, ``[2, 5)``)."""
    ordered = sorted(values)
    if var.role != "interval":
        return " or ".join(value_label(var, v) for v in ordered)
    runs: list[tuple[int, int]] = []
    for v in ordered:
        if runs and runs[-1][1] == v - 1:
            runs[-1] = (runs[-1][0], v)
        else:
            runs.append((v, v))
    parts = []
    for first, last in runs:
        low, low_closed, _, _ = interval_bounds(var, first)
        _, _, high, high_closed = interval_bounds(var, last)
        parts.append(_bounds_text(low, low_closed, high, high_closed))
    return " or ".join(parts)


def variable_label(diagram: CompiledDiagram, var_index: int, clauses: list | None = None) -> str:
    """A node's text: the source atom's key, or ``P(p) clause@LINE`` (with its bindings) for a coin."""
    var = diagram.variables[var_index]
    if var.role == "categorical":
        return "{" + ", ".join(var.categories) + "}"
    if var.role == "pair":
        return f"{var.key} vs {var.other}"
    if var.role != "clause":
        return var.key
    text = f"P({_number(var.probability)})" if var.probability is not None else "P(?)"
    inner = var.key[var.key.index("(") + 1:-1] if "(" in var.key else ""
    index_text, _, args = inner.partition(",")
    try:
        clause = clauses[int(index_text)] if clauses is not None else None
    except (ValueError, IndexError):
        clause = None
    if clause is None:
        return f"{text} {var.key}"
    text += f" {clause.head.name}@{clause.span.line}"
    names = _clause_variables(clause)
    values = _split_arguments(args) if args else []
    if names and len(names) == len(values):
        text += " " + ",".join(f"{n}={v}" for n, v in zip(names, values, strict=True))
    return text


def _split_arguments(text: str) -> list[str]:
    """Top-level comma split of a clingo argument list (quoted strings and nested terms kept whole)."""
    out, depth, quoted, start = [], 0, False, 0
    for i, ch in enumerate(text):
        if ch == '"' and (i == 0 or text[i - 1] != "\\"):
            quoted = not quoted
        elif not quoted and ch in "([":
            depth += 1
        elif not quoted and ch in ")]":
            depth -= 1
        elif not quoted and depth == 0 and ch == ",":
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return out


def specialisation(diagram: CompiledDiagram, agent_class: str, path: str | None = None) -> dict[int, int]:
    """The context assignment of one agent class: its ``is_<class>`` true, every other one false.

    Raises:
        ResinDrawError: ``agent_class`` is not one of the vocabulary's classes.
    """
    name = agent_class if agent_class.startswith("is_") else f"is_{agent_class}"
    if name not in voc.CONTEXT_ATOMS:
        raise ResinDrawError(Diagnostic(
            f"unknown agent class '{agent_class}'", path=path, code="unknown-class",
            hint="use one of " + ", ".join(voc.CONTEXT_ATOMS) + " (or the class name alone, e.g. bus)"))
    return {i: int(v.key == name) for i, v in enumerate(diagram.variables) if v.role == "context"}


def diagram_graph(diagram: CompiledDiagram, targets: list[str], assignment: dict[int, int] | None = None,
                  clauses: list | None = None, title: str = "") -> DiagramGraph:
    """The graph of the targets' diagrams (shared nodes drawn once), optionally restricted.

    ``assignment`` fixes variables (diagram index -> value) as :meth:`MDD.restrict` does;
    ``clauses`` (the checked program's clauses) names the probabilistic-clause coins.
    """
    mdd = diagram.mdd
    roots = {}
    for key in targets:
        root = diagram.roots[key]
        roots[key] = mdd.restrict(root, assignment) if assignment else root
    nodes: list[GraphNode] = []
    edges: list[GraphEdge] = []
    seen: set[int] = set()

    def node_id(n: int) -> str:
        return {FALSE: "false", TRUE: "true"}.get(n, f"n{n}")

    for key in targets:
        topic = diagram.topics.get(key, "")
        nodes.append(GraphNode(f"target:{key}", f"{key} {topic}".strip(), "target", key))
        edges.append(GraphEdge(f"target:{key}", node_id(roots[key]), ""))
    order: list[int] = []
    stack = list(reversed(list(roots.values())))
    while stack:  # depth-first, parents before children
        n = stack.pop()
        if n in seen:
            continue
        seen.add(n)
        order.append(n)
        if n > TRUE:
            stack.extend(c for c in reversed(mdd.children[n]) if c not in seen)
    rank = {n: i for i, n in enumerate(order)}
    internal = sorted((n for n in order if n > TRUE), key=lambda n: (mdd.var[n], rank[n]))
    for n in internal:
        var_index = mdd.var[n]
        var = diagram.variables[var_index]
        nodes.append(GraphNode(node_id(n), variable_label(diagram, var_index, clauses), "variable", n,
                               var_index, var.role))
        by_child: dict[int, list[int]] = {}
        for value, child in enumerate(mdd.children[n]):
            by_child.setdefault(child, []).append(value)
        for child, values in by_child.items():
            edges.append(GraphEdge(node_id(n), node_id(child), values_label(var, frozenset(values)),
                                   frozenset(values)))
    for terminal in (TRUE, FALSE):
        if terminal in seen:
            nodes.append(GraphNode(node_id(terminal), node_id(terminal), node_id(terminal), terminal))
    return DiagramGraph(nodes, edges, title)


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


_DOT_STYLE = {
    "target": 'shape=box, style="rounded,filled", fillcolor="#e0e0e0"',
    "true": 'shape=box, style=filled, fillcolor="#b7e4b0"',
    "false": 'shape=box, style=filled, fillcolor="#f4b6b0"',
}
_DOT_ROLE = {"context": "#ddd0f0", "interval": "#cfe3f7", "boolean": "#d8f0d0", "clause": "#fbeec1"}


def to_dot(graph: DiagramGraph) -> str:
    """Graphviz ``dot`` text of the graph (``dot -Tsvg FILE.dot -o FILE.svg``)."""
    lines = ["digraph resin {", "    rankdir=TB;", '    node [fontname="Helvetica", fontsize=10];',
             '    edge [fontname="Helvetica", fontsize=9];']
    if graph.title:
        lines.append(f"    label={_quote(graph.title)}; labelloc=t;")
    for n in graph.nodes:
        style = _DOT_STYLE.get(n.kind) or f'shape=ellipse, style=filled, fillcolor="{_DOT_ROLE.get(n.role or "", "#ffffff")}"'
        lines.append(f"    {_quote(n.id)} [label={_quote(n.label)}, {style}];")
    for e in graph.edges:
        label = f" [label={_quote(e.label)}]" if e.label else ""
        lines.append(f"    {_quote(e.src)} -> {_quote(e.dst)}{label};")
    lines.append("}")
    return "\n".join(lines) + "\n"
