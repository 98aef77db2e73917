"""The layered layout of a drawn decision diagram (Sugiyama style; Graphviz is not a dependency).

One layer per diagram variable (the diagram is ordered, so every edge points down), long
edges routed through one bend point per layer they cross, node order within a layer by
barycenter sweeps and neighbour swaps (the order with the fewest crossings kept), and x
positions the least-squares fit to each node's neighbours under the no-overlap constraints
(an isotonic regression, solved exactly). Rendering is :mod:`.draw`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .diagram_graph import DiagramGraph, GraphEdge

__all__ = ["COPY_TERMINALS_ABOVE", "MAX_EDGE_LABEL", "MAX_NODE_LABEL", "Box", "Layout", "Route", "layout"]

COPY_TERMINALS_ABOVE = 20  # internal nodes; above this, terminals are drawn once per edge
MAX_NODE_LABEL = 30  # characters; longer labels end in an ellipsis (the dot output keeps them whole)
MAX_EDGE_LABEL = 24
_CHAR_W = 0.068  # inches per character at 8 pt (DejaVu Sans, average)
_NODE_H = 0.32
_LAYER_GAP = 1.0
_GAP = 0.25  # horizontal space between neighbouring boxes
_MARGIN = 0.4


@dataclass
class Box:
    """A placed node: ``node`` is the graph node it draws (several boxes for a copied terminal)."""

    id: str
    node: str
    label: str
    kind: str
    role: str | None
    rank: int
    x: float = 0.0
    y: float = 0.0
    w: float = 0.0
    h: float = _NODE_H
    dummy: bool = False


@dataclass
class Route:
    """One graph edge as drawn: from box ``src`` to box ``dst`` through ``points`` (centres, bends)."""

    edge: GraphEdge
    src: str
    dst: str
    points: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class Layout:
    boxes: dict[str, Box]
    routes: list[Route]
    width: float
    height: float
    title: str = ""
    crossings: int = 0  # between consecutive layers: what the ordering minimises


def _cap(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "\u2026"


def _ranks(graph: DiagramGraph) -> dict[str, int]:
    """Target nodes on layer 0, a variable's nodes on one layer per variable present, terminals last."""
    levels = sorted({n.var for n in graph.nodes if n.kind == "variable"})
    position = {v: i + 1 for i, v in enumerate(levels)}
    bottom = len(levels) + 1
    ranks = {}
    for n in graph.nodes:
        if n.kind == "target":
            ranks[n.id] = 0
        elif n.kind == "variable":
            ranks[n.id] = position[n.var]  # type: ignore[index]
        else:
            ranks[n.id] = bottom
    return ranks


def layout(graph: DiagramGraph, terminals: str = "auto", sweeps: int = 24) -> Layout:
    """Place every node and route every edge of ``graph`` (``terminals``: auto, shared, copied)."""
    if terminals not in ("auto", "shared", "copied"):
        raise ValueError(f"terminals must be auto, shared or copied, not {terminals!r}")
    internal = sum(n.kind == "variable" for n in graph.nodes)
    copied = terminals == "copied" or (terminals == "auto" and internal > COPY_TERMINALS_ABOVE)
    ranks = _ranks(graph)
    boxes: dict[str, Box] = {}
    for n in graph.nodes:
        if copied and n.kind in ("true", "false"):
            continue
        boxes[n.id] = Box(n.id, n.id, _cap(n.label, MAX_NODE_LABEL), n.kind, n.role, ranks[n.id])
    routes: list[Route] = []
    chains: list[list[str]] = []  # box ids along each route, src .. dst (dummies between)
    for k, e in enumerate(graph.edges):
        dst = e.dst
        if copied and graph.node(e.dst).kind in ("true", "false"):
            dst = f"{e.dst}#{k}"
            boxes[dst] = Box(dst, e.dst, e.dst, e.dst, None, boxes[e.src].rank + 1)
        chain = [e.src]
        for r in range(boxes[e.src].rank + 1, boxes[dst].rank):
            dummy = f"~{k}.{r}"
            boxes[dummy] = Box(dummy, "", "", "dummy", None, r, w=0.05, h=0.0, dummy=True)
            chain.append(dummy)
        chain.append(dst)
        chains.append(chain)
        routes.append(Route(e, e.src, dst))
    for b in boxes.values():
        if not b.dummy:
            b.w = len(b.label) * _CHAR_W + 0.24
    n_layers = max(b.rank for b in boxes.values()) + 1
    layers: list[list[str]] = [[] for _ in range(n_layers)]
    for b in boxes.values():  # insertion order: graph order (roots first, depth-first), then copies and bends
        layers[b.rank].append(b.id)
    up: dict[str, list[str]] = {b: [] for b in boxes}
    down: dict[str, list[str]] = {b: [] for b in boxes}
    for chain in chains:
        for a, b in zip(chain, chain[1:], strict=False):
            down[a].append(b)
            up[b].append(a)
    layers = _order(layers, up, down, sweeps)
    _place_x(layers, boxes, up, down)
    left = min(b.x - b.w / 2 for b in boxes.values())
    right = max(b.x + b.w / 2 for b in boxes.values())
    title_h = 0.5 if graph.title else 0.0
    height = (n_layers - 1) * _LAYER_GAP + _NODE_H + 2 * _MARGIN + title_h
    for b in boxes.values():
        b.x += _MARGIN - left
        b.y = height - title_h - _MARGIN - _NODE_H / 2 - b.rank * _LAYER_GAP
    for route, chain in zip(routes, chains, strict=True):
        route.points = [(boxes[i].x, boxes[i].y) for i in chain]
    return Layout(boxes, routes, right - left + 2 * _MARGIN, height, graph.title, _count_crossings(layers, down))


def _count_crossings(layers: list[list[str]], down: dict[str, list[str]]) -> int:
    total = 0
    for upper, lower in zip(layers, layers[1:], strict=False):
        pos = {b: i for i, b in enumerate(lower)}
        ends = [pos[c] for a in upper for c in sorted(down[a], key=pos.__getitem__)]
        total += _inversions(ends)
    return total


def _inversions(seq: list[int]) -> int:
    """Pairs i < j with seq[i] > seq[j] (merge sort, O(n log n))."""
    if len(seq) < 2:
        return 0
    mid = len(seq) // 2
    left, right = sorted(seq[:mid]), sorted(seq[mid:])
    count = _inversions(seq[:mid]) + _inversions(seq[mid:])
    j = 0
    for x in left:  # for each left item, the right items smaller than it
        while j < len(right) and right[j] < x:
            j += 1
        count += j
    return count


def _order(layers: list[list[str]], up: dict, down: dict, sweeps: int) -> list[list[str]]:
    """Barycenter sweeps down and up; returns the ordering with the fewest crossings seen."""
    best = [list(layer) for layer in layers]
    best_count = _count_crossings(best, down)
    current = [list(layer) for layer in layers]
    for sweep in range(sweeps):
        downward = sweep % 2 == 0
        indices = range(1, len(current)) if downward else range(len(current) - 2, -1, -1)
        for r in indices:
            ref = current[r - 1] if downward else current[r + 1]
            pos = {b: i for i, b in enumerate(ref)}
            links = up if downward else down
            old = {b: i for i, b in enumerate(current[r])}

            def key(b: str, pos=pos, links=links, old=old, ref=ref) -> tuple[float, int]:
                ns = [pos[n] for n in links[b] if n in pos]
                return (sum(ns) / len(ns) if ns else float(old[b]) * len(ref) / max(len(old), 1), old[b])

            current[r] = sorted(current[r], key=key)
        _transpose(current, up, down)
        count = _count_crossings(current, down)
        if count < best_count:
            best, best_count = [list(layer) for layer in current], count
        if best_count == 0:
            break
    return best


def _pair_crossings(u: str, v: str, up: dict, down: dict, above: dict, below: dict) -> int:
    """Crossings between the edges of ``u`` and ``v`` (neighbours in a layer) with ``u`` on the left."""
    count = 0
    for links, pos in ((up, above), (down, below)):
        pv = [pos[n] for n in links[v]]
        count += sum(1 for n in links[u] for b in pv if pos[n] > b)
    return count


def _transpose(layers: list[list[str]], up: dict, down: dict, rounds: int = 4) -> None:
    """Swap neighbours in a layer while that removes crossings (every edge spans one layer)."""
    for _ in range(rounds):
        improved = False
        for r, layer in enumerate(layers):
            above = {b: i for i, b in enumerate(layers[r - 1])} if r > 0 else {}
            below = {b: i for i, b in enumerate(layers[r + 1])} if r + 1 < len(layers) else {}
            for i in range(len(layer) - 1):
                u, v = layer[i], layer[i + 1]
                if _pair_crossings(u, v, up, down, above, below) > _pair_crossings(v, u, up, down, above, below):
                    layer[i], layer[i + 1] = v, u
                    improved = True
        if not improved:
            return


def _isotonic(values: list[float]) -> list[float]:
    """Least-squares non-decreasing fit (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [sum, count]
    for v in values:
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] / blocks[-2][1] > blocks[-1][0] / blocks[-1][1]:
            s, c = blocks.pop()
            blocks[-1][0] += s
            blocks[-1][1] += c
    out: list[float] = []
    for s, c in blocks:
        out.extend([s / c] * int(c))
    return out


def _fit_layer(layer: list[str], boxes: dict[str, Box], desired: list[float]) -> None:
    """x of one layer: closest to ``desired`` (least squares) with boxes in order and apart."""
    offsets = [0.0]
    for a, b in zip(layer, layer[1:], strict=False):
        offsets.append(offsets[-1] + (boxes[a].w + boxes[b].w) / 2 + _GAP)
    fitted = _isotonic([d - o for d, o in zip(desired, offsets, strict=True)])
    for b, y, o in zip(layer, fitted, offsets, strict=True):
        boxes[b].x = y + o


def _place_x(layers: list[list[str]], boxes: dict[str, Box], up: dict, down: dict, rounds: int = 12) -> None:
    for layer in layers:
        _fit_layer(layer, boxes, [0.0] * len(layer))
    for rnd in range(rounds):
        order = range(1, len(layers)) if rnd % 2 == 0 else range(len(layers) - 2, -1, -1)
        for r in order:
            layer = layers[r]
            desired = []
            for b in layer:
                ns = (up[b] if rnd % 2 == 0 else down[b]) or (down[b] if rnd % 2 == 0 else up[b])
                desired.append(sum(boxes[n].x for n in ns) / len(ns) if ns else boxes[b].x)
            _fit_layer(layer, boxes, desired)
    # final pass: both sides at once, so a node sits between its parents and children
    for r in range(len(layers)):
        layer = layers[r]
        desired = []
        for b in layer:
            ns = up[b] + down[b]
            desired.append(sum(boxes[n].x for n in ns) / len(ns) if ns else boxes[b].x)
        _fit_layer(layer, boxes, desired)
