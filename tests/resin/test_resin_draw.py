"""`tracs rules draw`: the drawn graph is exactly the compiled diagram, and the files are valid.

The graph is data before it is a picture, so it is checked against the diagram itself
(every assignment of the variables follows the drawn edges to the diagram's terminal),
against the evaluator (the drawn graph's weighted count is the engine's P on real inputs),
and its labels against the comparison semantics (a label's interval holds exactly the
numbers the compiler puts in those values).
"""

from __future__ import annotations

import itertools
import math
import random
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from resin_strategies import programs

from tracs_plugins.cli import main as tracs
from tracs_plugins.resin import compile_program, load_rules
from tracs_plugins.resin import draw as draw_mod
from tracs_plugins.resin.compiler import Variable
from tracs_plugins.resin.diagram_graph import (
    DiagramGraph,
    ResinDrawError,
    diagram_graph,
    specialisation,
    to_dot,
    value_label,
    values_label,
)
from tracs_plugins.resin.draw import layout, output_format, write_drawing
from tracs_plugins.resin.errors import ResinError
from tracs_plugins.resin.mdd import TRUE
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind

CLASSES = ["vehicle", "bus", "cyclist", "motorcyclist", "pedestrian"]


def _graph(program, assignment=None, targets=None) -> DiagramGraph:
    return diagram_graph(program.diagram, targets or program.targets, assignment, program.checked.program.clauses)


def _walk_graph(graph: DiagramGraph, target: str, value_of) -> str:
    """Follow the drawn edges from a target: at each node the one edge whose values hold the variable's value."""
    out: dict[str, list] = {}
    for e in graph.edges:
        out.setdefault(e.src, []).append(e)
    (edge,) = out[f"target:{target}"]
    node = graph.node(edge.dst)
    while node.kind == "variable":
        taken = [e for e in out[node.id] if value_of(node.var) in e.values]
        assert len(taken) == 1, (node, taken)
        node = graph.node(taken[0].dst)
    return node.kind


def _walk_diagram(diagram, root: int, value_of) -> str:
    n = root
    while n > TRUE:
        n = diagram.mdd.children[n][value_of(diagram.mdd.var[n])]
    return "true" if n == TRUE else "false"


def _assert_structure(program, graph: DiagramGraph, roots: dict[str, int]) -> None:
    """One node per reachable diagram node, one edge per distinct child, value sets partitioning."""
    mdd = program.diagram.mdd
    reachable = set(mdd.reachable(*roots.values()))
    drawn = {n.ref for n in graph.nodes if n.kind == "variable"}
    assert drawn == reachable
    assert len(graph.nodes) == len({n.id for n in graph.nodes})
    for n in graph.nodes:
        if n.kind != "variable":
            continue
        var = program.diagram.variables[n.var]
        assert n.var == mdd.var[n.ref]
        if var.role != "clause":
            assert n.label == var.key
        edges = graph.out_edges(n.id)
        assert sorted(v for e in edges for v in e.values) == list(range(var.arity))  # a partition
        kids = mdd.children[n.ref]
        assert len({e.dst for e in edges}) == len(edges) == len(set(kids))  # one edge per distinct child
        for e in edges:
            (child,) = {kids[v] for v in e.values}
            assert graph.node(e.dst).ref == child
            assert e.label == values_label(var, e.values)
    for key, root in roots.items():
        (edge,) = graph.out_edges(f"target:{key}")
        assert graph.node(edge.dst).ref == root


def _assignments(program, roots, limit: int = 3000, seed: int = 0):
    support = sorted(program.diagram.mdd.support(*roots))
    arities = [program.diagram.variables[v].arity for v in support]
    total = math.prod(arities)
    if total <= limit:
        for combo in itertools.product(*(range(a) for a in arities)):
            yield dict(zip(support, combo, strict=True))
        return
    rng = random.Random(seed)
    for _ in range(limit):
        yield {v: rng.randrange(a) for v, a in zip(support, arities, strict=True)}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_drawn_paths_are_the_diagram_on_every_assignment(text: str) -> None:
    program = compile_program(text)
    graph = _graph(program)
    roots = {k: program.diagram.roots[k] for k in program.targets}
    _assert_structure(program, graph, roots)
    for key, root in roots.items():
        for a in _assignments(program, [root]):
            value_of = a.__getitem__
            assert _walk_graph(graph, key, value_of) == _walk_diagram(program.diagram, root, value_of)


@pytest.mark.parametrize("name", ["all", "pedestrians", "vehicles", "cyclists"])
def test_shipped_programs_drawn_exactly(name: str) -> None:
    program = load_rules(name)
    graph = _graph(program)
    roots = {k: program.diagram.roots[k] for k in program.targets}
    _assert_structure(program, graph, roots)
    for key, root in roots.items():
        for a in _assignments(program, [root], limit=4000, seed=len(name)):
            assert _walk_graph(graph, key, a.__getitem__) == _walk_diagram(program.diagram, root, a.__getitem__)


def _below(x: float, cut: tuple[float, bool]) -> bool:
    t, inclusive = cut
    return x <= t if inclusive else x < t


def _interval_of(var: Variable, x: float) -> int:
    """The compiler's meaning: interval v holds the x below cut v and not below cut v-1."""
    return sum(not _below(x, c) for c in var.cuts)


def _weights(var: Variable, values: dict) -> list[float]:
    """P(value) of each value of a variable, from the inputs (independently of the drawing code)."""
    if var.role == "clause":
        return [1.0 - var.probability, var.probability]
    v = values[var.key]
    if var.role != "interval":
        return [1.0 - v, v]
    if isinstance(v, Normal) and v.std > 0:
        cum = [0.5 * math.erfc(-(t - v.mean) / v.std / math.sqrt(2)) for t, _ in var.cuts]
    else:
        x = v.mean if isinstance(v, Normal) else v
        cum = [float(_below(x, c)) for c in var.cuts]
    cum = [0.0] + cum + [1.0]
    return [cum[i + 1] - cum[i] for i in range(len(cum) - 1)]


def _graph_probability(program, graph: DiagramGraph, target: str, values: dict) -> float:
    """The drawn graph's weighted count: each node sums P(edge's values) * child over its edges."""
    memo: dict[str, float] = {"true": 1.0, "false": 0.0}

    def value(node_id: str) -> float:
        if node_id not in memo:
            node = graph.node(node_id)
            w = _weights(program.diagram.variables[node.var], values)
            memo[node_id] = sum(sum(w[v] for v in e.values) * value(e.dst) for e in graph.out_edges(node_id))
        return memo[node_id]

    (edge,) = graph.out_edges(f"target:{target}")
    return value(edge.dst)


def _random_point(program, rng: random.Random, agent_class: str | None) -> dict:
    values: dict = {}
    for key, kind in program.required_atoms.items():
        if kind is SourceKind.DENSITY:
            values[key] = Normal(rng.choice([2.0, 3.0, 5.0, rng.uniform(0, 10)]), rng.choice([0.0, rng.uniform(0.1, 3)]))
        elif kind is SourceKind.NUMBER:
            values[key] = rng.choice([0.0, 0.4, 5.0, 25.0, 50.0, rng.uniform(-10, 60)])
        elif key.startswith("is_"):
            values[key] = float(key == f"is_{agent_class}") if agent_class else rng.random()
        else:
            values[key] = rng.choice([0.0, 1.0, rng.random()])
    return values


@pytest.mark.parametrize("agent_class", [None, *CLASSES])
def test_drawn_graph_counts_to_the_engines_probability(agent_class: str | None) -> None:
    """Differential: the (specialised) drawing's weighted count = the evaluator's P (tapes, not the diagram)."""
    program = load_rules("all")
    assignment = specialisation(program.diagram, agent_class) if agent_class else None
    graph = _graph(program, assignment)
    rng = random.Random(str(agent_class))
    for _ in range(25):
        values = _random_point(program, rng, agent_class)
        want = program.probability(values)
        assert _graph_probability(program, graph, "landscape", values) == pytest.approx(want, abs=1e-12)
    if agent_class:  # a class's drawing tests no context atom and is far smaller
        assert not any(n.role == "context" for n in graph.nodes)
        assert len(graph.nodes) < len(_graph(program).nodes) / 4


def test_specialisation_accepts_both_spellings_and_refuses_others() -> None:
    program = load_rules("all")
    assert specialisation(program.diagram, "bus") == specialisation(program.diagram, "is_bus")
    assert sorted(specialisation(program.diagram, "bus").values()) == [0, 0, 0, 1]
    assert set(specialisation(program.diagram, "vehicle").values()) == {0}  # no is_vehicle in `all`: all false
    with pytest.raises(ResinDrawError, match="unknown agent class 'truck'") as info:
        specialisation(program.diagram, "truck")
    assert "is_pedestrian" in (info.value.hint or "")


_LABEL = re.compile(r"^(?:(<|<=|>|>=|=) (\S+)|([\[(])(\S+), (\S+)([\])]))$")


def _holds(label: str, x: float) -> bool:
    """Does ``x`` satisfy a drawn interval label (``< 5``, ``[2, 3]``, ``<= 1 or > 3``, ...)?"""
    for part in label.split(" or "):
        m = _LABEL.match(part)
        assert m, part
        if m.group(1):
            op, t = m.group(1), float(m.group(2))
            ok = {"<": x < t, "<=": x <= t, ">": x > t, ">=": x >= t, "=": x == t}[op]
        else:
            lo, hi = float(m.group(4)), float(m.group(5))
            ok = (x >= lo if m.group(3) == "[" else x > lo) and (x <= hi if m.group(6) == "]" else x < hi)
        if ok:
            return True
    return False


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([-1.5, 0.0, 0.4, 2.0, 5.0, 10.0]), st.booleans()), min_size=1, max_size=5,
                unique=True),
       st.data())
def test_interval_labels_hold_exactly_the_compilers_numbers(cuts: list, data) -> None:
    var = Variable("interval", "x", SourceKind.NUMBER, tuple(sorted(cuts)))
    values = frozenset(data.draw(st.sets(st.integers(0, var.arity - 1), min_size=1, max_size=var.arity - 1)
                                 if var.arity > 1 else st.just({0})))
    label = values_label(var, values)
    probes = sorted({t + d for t, _ in cuts for d in (-0.25, 0.0, 0.25)} | {-100.0, 100.0})
    for x in probes:
        assert _holds(label, x) == (_interval_of(var, x) in values), (label, x, var.cuts)
    for v in range(var.arity):  # each single value's own label too
        for x in probes:
            assert _holds(value_label(var, v), x) == (_interval_of(var, x) == v)


def test_labels_read_like_the_program() -> None:
    var = Variable("interval", "d", SourceKind.DENSITY, ((5.0, False), (10.0, False)))
    assert [value_label(var, v) for v in range(3)] == ["< 5", "[5, 10)", ">= 10"]
    assert values_label(var, frozenset({0, 2})) == "< 5 or >= 10"
    assert values_label(var, frozenset({1, 2})) == ">= 5"
    point = Variable("interval", "s", SourceKind.NUMBER, ((5.0, False), (5.0, True)))
    assert [value_label(point, v) for v in range(3)] == ["< 5", "= 5", "> 5"]
    assert [value_label(Variable("boolean", "b"), v) for v in (0, 1)] == ["false", "true"]


def test_clause_coins_are_named_by_probability_head_line_and_binding() -> None:
    program = compile_program(
        "mark(crossing). mark(bike_lane).\n"
        "hit(X) <- P(0.8) if mark(X) and over(X).\n"
        "any_hit if hit(X).\n"
        'any_hit -> target("/hit").\n')
    labels = sorted(n.label for n in _graph(program).nodes if n.role == "clause")
    assert labels == ["P(0.8) hit@2 X=bike_lane", "P(0.8) hit@2 X=crossing"]


def test_several_targets_share_nodes_and_target_by_topic() -> None:
    program = compile_program(
        'a <- source("/a", Probability). b <- source("/b", Probability).\n'
        "x if a and b. y if a. z if b.\n"
        'x -> target("/x"). y -> target("/y"). z -> target("/z").\n')
    graph = _graph(program)
    assert [n.id for n in graph.nodes if n.kind == "target"] == ["target:x", "target:y", "target:z"]
    # x tests a then b (or b then a); y or z is x's second node: 3 drawn, not 4
    assert sum(n.kind == "variable" for n in graph.nodes) == 3
    assert program._target("/y") == "y"


def test_layout_draws_every_edge_once_downward_without_overlaps() -> None:
    program = load_rules("all")
    graph = _graph(program)
    for terminals in ("shared", "copied"):
        lay = layout(graph, terminals)
        assert [r.edge for r in lay.routes] == graph.edges
        for r in lay.routes:
            assert lay.boxes[r.src].node == r.edge.src and lay.boxes[r.dst].node == r.edge.dst
            ys = [p[1] for p in r.points]
            assert all(a > b for a, b in zip(ys, ys[1:], strict=False))  # strictly down, one layer a step
        real = {n.id for n in graph.nodes}
        drawn = {b.node for b in lay.boxes.values() if not b.dummy}
        assert drawn == real
        rows: dict[float, list] = {}
        for b in lay.boxes.values():
            rows.setdefault(round(b.y, 6), []).append(b)
        for row in rows.values():
            row.sort(key=lambda b: b.x)
            for a, b in zip(row, row[1:], strict=False):
                assert a.x + a.w / 2 <= b.x - b.w / 2 + 1e-9
    assert layout(graph, "copied").crossings < layout(graph, "shared").crossings


def test_files_are_valid_and_written_atomically(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    program = load_rules("all")
    graph = _graph(program, specialisation(program.diagram, "bus"))
    svg, png, dot = tmp_path / "c.svg", tmp_path / "c.png", tmp_path / "c.dot"
    assert write_drawing(graph, svg) == "svg"
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    texts = {"".join(t.itertext()).strip() for t in root.iter() if t.tag.endswith("text")}
    assert {n.label for n in graph.nodes} <= texts  # text stays text: every node label is in the file
    assert {e.label for e in graph.edges if e.label} <= texts
    assert write_drawing(graph, png) == "png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert write_drawing(graph, dot) == "dot"
    text = dot.read_text()
    assert text.startswith("digraph") and text.rstrip().endswith("}")
    assert text.count(" -> ") == len(graph.edges) and text == to_dot(graph)

    def boom(*args, **kwargs):
        raise RuntimeError("renderer failed")

    before = svg.read_bytes()
    monkeypatch.setattr(draw_mod, "render", boom)
    with pytest.raises(RuntimeError):
        write_drawing(graph, svg)
    assert svg.read_bytes() == before  # the old drawing is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.dot", "c.png", "c.svg"]  # no temporary left


def test_output_format_by_extension_or_flag() -> None:
    assert output_format("a/b.SVG") == "svg" and output_format("x.gv") == "dot"
    assert output_format("x.anything", "png") == "png"
    with pytest.raises(ResinDrawError, match="extension '.pdf'"):
        output_format("x.pdf")
    assert issubclass(ResinDrawError, ResinError)


def test_cli_draws_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "bus.svg"
    assert tracs(["rules", "draw", "all", "-o", str(out), "--specialise", "bus"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out} (svg): 11 decision nodes, 23 edges"
    ET.parse(out)
    assert tracs(["rules", "draw", "pedestrians", "-o", str(tmp_path / "p.dot"), "--target", "/landscape"]) == 0
    assert (tmp_path / "p.dot").read_text().startswith("digraph")


@pytest.mark.parametrize(("args", "message"), [
    (["--target", "nope"], "unknown target 'nope'"),
    (["--specialise", "truck"], "unknown agent class 'truck'"),
    (["-o", "{tmp}/x.pdf"], "cannot tell the drawing format from the extension '.pdf'"),
    (["-o", "{tmp}/file.txt/x.svg"], "is not a writable folder"),
    (["-o", "{tmp}", "--format", "svg"], "this is a folder"),
])
def test_cli_mistakes_are_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file.txt").write_text("not a folder")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    argv = ["rules", "draw", "all"] + (args if "-o" in args else ["-o", str(tmp_path / "c.svg"), *args])
    assert tracs(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tracs rules draw: error: ") and message in err and "\n" not in err
    assert not (tmp_path / "c.svg").exists()


def test_a_constant_target_is_drawn_as_its_terminal(tmp_path: Path) -> None:
    program = compile_program('landscape if not is_bus.\nlandscape -> target("/landscape").\n')
    graph = _graph(program, specialisation(program.diagram, "bus"))
    assert [(e.src, e.dst) for e in graph.edges] == [("target:landscape", "false")]
    assert write_drawing(graph, tmp_path / "c.svg") == "svg"
    assert ET.parse(tmp_path / "c.svg").getroot().tag.endswith("svg")
    assert _graph(program, specialisation(program.diagram, "cyclist")).edges[0].dst == "true"


def test_too_large_for_a_picture_is_refused_but_dot_is_written(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    program = load_rules("all")
    graph = _graph(program)
    monkeypatch.setattr(draw_mod, "MAX_DRAWN_NODES", 100)
    with pytest.raises(ResinDrawError, match="179 decision nodes, more than the 100") as info:
        write_drawing(graph, tmp_path / "c.png")
    assert "--specialise" in (info.value.hint or "")
    assert not (tmp_path / "c.png").exists()
    assert write_drawing(graph, tmp_path / "c.dot") == "dot"
