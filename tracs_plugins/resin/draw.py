"""Drawing a compiled decision diagram: a layered layout computed here, rendered by matplotlib.

Graphviz is not a dependency, so the layout is our own, in the Sugiyama style: one layer
per diagram variable (the diagram is ordered, so every edge points down), long edges
routed through one bend point per layer they cross, node order within a layer by
barycenter sweeps and neighbour swaps (the order with the fewest crossings kept), and
x positions the least-squares fit to each node's neighbours under the no-overlap
constraints (an isotonic regression, solved exactly). The figure is sized by the widest layer, so a
large diagram stays legible when zoomed rather than shrinking its text.

Edges into ``true``/``false`` would converge from every layer onto two boxes; with
``terminals="copied"`` (the default for more than :data:`COPY_TERMINALS_ABOVE` nodes)
each such edge gets its own small terminal box one layer below its source. That
changes the picture, not the function: every path still ends in the same terminal.
"""

from __future__ import annotations

import io
from pathlib import Path

from tracs_plugins.files import atomic_write_bytes

from .diagram_graph import DiagramGraph, ResinDrawError, to_dot
from .draw_layout import _CHAR_W, _LAYER_GAP, _NODE_H, MAX_EDGE_LABEL, Box, Layout, Route, _cap, layout
from .errors import Diagnostic

__all__ = ["FORMATS", "Box", "Layout", "Route", "check_writable", "draw_bytes", "layout", "output_format", "render",
           "write_drawing"]

#: output formats by file extension
FORMATS = {".svg": "svg", ".png": "png", ".dot": "dot", ".gv": "dot"}
MAX_DRAWN_NODES = 2_000  # decision nodes in an svg/png; past it the picture is no longer readable

_FILL = {"target": "#e0e0e0", "true": "#b7e4b0", "false": "#f4b6b0"}
_ROLE_FILL = {"context": "#ddd0f0", "interval": "#cfe3f7", "boolean": "#d8f0d0", "clause": "#fbeec1"}


def _clip(box: Box, toward: tuple[float, float]) -> tuple[float, float]:
    """The point where the segment from the box centre toward ``toward`` leaves the box."""
    dx, dy = toward[0] - box.x, toward[1] - box.y
    if box.dummy or (dx == 0 and dy == 0):
        return box.x, box.y
    sx = (box.w / 2 + 0.02) / abs(dx) if dx else float("inf")
    sy = (box.h / 2 + 0.02) / abs(dy) if dy else float("inf")
    s = min(sx, sy, 1.0)
    return box.x + dx * s, box.y + dy * s


_EDGE_FONT = 6.5
_EDGE_COLOR = {False: "#404040", True: "#b0413e"}  # into false: red, dashed
_EDGE_CHAR_W = _CHAR_W * _EDGE_FONT / 8


def _smooth(pts: list[tuple[float, float]]) -> tuple[list[tuple[float, float]], list[int]]:
    """A polyline through bend points as a smooth curve (Catmull-Rom, as cubic Bezier pieces)."""
    from matplotlib.path import Path as MplPath

    if len(pts) == 2:
        return pts, [MplPath.MOVETO, MplPath.LINETO]
    vertices = [pts[0]]
    codes = [MplPath.MOVETO]
    for i in range(len(pts) - 1):
        p0 = pts[i - 1] if i > 0 else pts[i]
        p1, p2 = pts[i], pts[i + 1]
        p3 = pts[i + 2] if i + 2 < len(pts) else p2
        c1 = (p1[0] + (p2[0] - p0[0]) / 6, p1[1] + (p2[1] - p0[1]) / 6)
        c2 = (p2[0] - (p3[0] - p1[0]) / 6, p2[1] - (p3[1] - p1[1]) / 6)
        vertices.extend([c1, c2, p2])
        codes.extend([MplPath.CURVE4] * 3)
    return vertices, codes


def _on_piece(piece: list[tuple[float, float]], t: float) -> tuple[float, float]:
    """The point at parameter ``t`` of a line (two points) or a cubic Bezier (four)."""
    if len(piece) == 2:
        (x0, y0), (x1, y1) = piece
        return x0 + (x1 - x0) * t, y0 + (y1 - y0) * t
    w = ((1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t * t * (1 - t), t**3)
    return sum(wi * p[0] for wi, p in zip(w, piece, strict=True)), sum(wi * p[1] for wi, p in zip(w, piece, strict=True))


class _Labels:
    """Greedy edge-label placement: the first spot along the edge's first piece that overlaps
    neither a box nor an earlier label (estimated text extents), else the nearest one to the source.
    Rectangles are kept in a grid of cells, so each test looks only at its neighbourhood."""

    _FRACTIONS = (0.42, 0.62, 0.25, 0.8)
    _CELL = 0.5  # inches

    def __init__(self, lay: Layout) -> None:
        self.grid: dict[tuple[int, int], list[tuple[float, float, float, float]]] = {}
        for b in lay.boxes.values():
            if not b.dummy:
                self._add((b.x - b.w / 2, b.y - b.h / 2, b.x + b.w / 2, b.y + b.h / 2))

    def _cells(self, rect: tuple[float, float, float, float]):
        c = self._CELL
        for i in range(int(rect[0] // c), int(rect[2] // c) + 1):
            for j in range(int(rect[1] // c), int(rect[3] // c) + 1):
                yield i, j

    def _add(self, rect: tuple[float, float, float, float]) -> None:
        for cell in self._cells(rect):
            self.grid.setdefault(cell, []).append(rect)

    def _free(self, rect: tuple[float, float, float, float]) -> bool:
        for cell in self._cells(rect):
            for r in self.grid.get(cell, ()):
                if r[0] < rect[2] and rect[0] < r[2] and r[1] < rect[3] and rect[1] < r[3]:
                    return False
        return True

    def place(self, piece: list[tuple[float, float]], text: str) -> tuple[float, float, tuple]:
        """A spot on ``piece`` (a line's two ends, or a cubic Bezier's four control points), and its extent."""
        half_w, half_h = len(text) * _EDGE_CHAR_W / 2 + 0.03, 0.07
        drop = max(abs(piece[0][1] - piece[-1][1]), 1e-9)
        first = None
        for f in self._FRACTIONS:
            x, y = _on_piece(piece, min(1.0, f * (_LAYER_GAP - _NODE_H) / drop))
            rect = (x - half_w, y - half_h, x + half_w, y + half_h)
            first = first or (x, y, rect)
            if self._free(rect):
                self._add(rect)
                return x, y, rect
        x, y, rect = first  # type: ignore[misc]
        self._add(rect)
        return x, y, rect


def _arrowhead(tip: tuple[float, float], before: tuple[float, float]) -> list[tuple[float, float]]:
    """A small filled triangle at ``tip`` pointing away from ``before``."""
    dx, dy = tip[0] - before[0], tip[1] - before[1]
    norm = max((dx * dx + dy * dy) ** 0.5, 1e-9)
    ux, uy = dx / norm, dy / norm
    length, half = 0.09, 0.035
    bx, by = tip[0] - ux * length, tip[1] - uy * length
    return [tip, (bx - uy * half, by + ux * half), (bx + uy * half, by - ux * half)]


def render(lay: Layout, fmt: str, dpi: float | None = None) -> bytes:
    """The layout drawn as SVG or PNG bytes (text stays text in SVG).

    Edges, arrowheads, boxes and label backgrounds are one collection each and texts
    are figure texts (no per-artist clipping or limit updates): a thousand-node diagram
    renders in seconds, not minutes.
    """
    import matplotlib
    from matplotlib.collections import PatchCollection, PathCollection, PolyCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch
    from matplotlib.path import Path as MplPath

    fig = Figure(figsize=(lay.width, lay.height))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, lay.width)
    ax.set_ylim(0, lay.height)
    ax.set_axis_off()
    W, H = lay.width, lay.height

    def text(x: float, y: float, s: str, **kw) -> None:
        fig.text(x / W, y / H, s, ha="center", va="center", **kw)

    if lay.title:
        text(W / 2, H - 0.3, _cap(lay.title, 160), fontsize=10)
    labels = _Labels(lay)
    paths: dict[bool, list] = {False: [], True: []}
    heads: dict[bool, list] = {False: [], True: []}
    backgrounds: list = []
    for route in lay.routes:
        src, dst = lay.boxes[route.src], lay.boxes[route.dst]
        pts = list(route.points)
        pts[0] = _clip(src, pts[1])
        pts[-1] = _clip(dst, pts[-2])
        to_false = dst.kind == "false"
        vertices, codes = _smooth(pts)
        paths[to_false].append(MplPath(vertices, codes))
        heads[to_false].append(_arrowhead(vertices[-1], vertices[-2]))
        if route.edge.label:
            label = _cap(route.edge.label, MAX_EDGE_LABEL)
            x, y, rect = labels.place(vertices[:4] if len(vertices) > 2 else vertices, label)
            backgrounds.append([(rect[0], rect[1]), (rect[2], rect[1]), (rect[2], rect[3]), (rect[0], rect[3])])
            text(x, y, label, fontsize=_EDGE_FONT, color=_EDGE_COLOR[to_false])
    for to_false in (False, True):
        style = "--" if to_false else "-"
        ax.add_collection(PathCollection(paths[to_false], facecolors="none", edgecolors=_EDGE_COLOR[to_false],
                                         linewidths=0.8, linestyles=style, zorder=1), autolim=False)
        ax.add_collection(PolyCollection(heads[to_false], facecolors=_EDGE_COLOR[to_false], edgecolors="none",
                                         zorder=1.5), autolim=False)
    ax.add_collection(PolyCollection(backgrounds, facecolors="white", edgecolors="none", alpha=0.85, zorder=2),
                      autolim=False)
    shown = [b for b in lay.boxes.values() if not b.dummy]
    patches = [FancyBboxPatch((b.x - b.w / 2, b.y - b.h / 2), b.w, b.h, boxstyle="round,pad=0,rounding_size=0.08")
               for b in shown]
    fills = [_FILL.get(b.kind) or _ROLE_FILL.get(b.role or "", "white") for b in shown]
    ax.add_collection(PatchCollection(patches, facecolors=fills, edgecolors="#303030", linewidths=0.8, zorder=3),
                      autolim=False)
    for b in shown:
        text(b.x, b.y, b.label, fontsize=8)
    buf = io.BytesIO()
    if dpi is None:  # PNG: 100 dpi, less for a very large figure (at most ~16,000 pixels a side)
        dpi = min(100.0, 16000.0 / max(lay.width, lay.height))
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "tracs-resin"}):
        metadata = {"Date": None} if fmt == "svg" else {"Software": None}
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=metadata)
    return buf.getvalue()


def output_format(path: str | Path, fmt: str | None = None) -> str:
    """``svg``, ``png`` or ``dot``: ``fmt`` if given, else by the extension of ``path``."""
    if fmt is not None:
        if fmt not in set(FORMATS.values()):
            raise ResinDrawError(Diagnostic(f"unknown drawing format '{fmt}'", path=str(path), code="draw-format",
                                            hint="use svg, png or dot"))
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ResinDrawError(Diagnostic(
            f"cannot tell the drawing format from the extension '{suffix or '(none)'}'", path=str(path),
            code="draw-format", hint="name the file .svg, .png or .dot, or pass --format svg|png|dot"))
    return FORMATS[suffix]


def draw_bytes(graph: DiagramGraph, fmt: str, terminals: str = "auto") -> bytes:
    """The file's bytes: Graphviz text for ``dot``, else the matplotlib rendering of :func:`layout`."""
    if fmt == "dot":
        return to_dot(graph).encode("utf-8")
    nodes = sum(n.kind == "variable" for n in graph.nodes)
    if nodes > MAX_DRAWN_NODES:
        raise ResinDrawError(Diagnostic(
            f"the diagram has {nodes} decision nodes, more than the {MAX_DRAWN_NODES} a readable {fmt} can show",
            code="draw-size", hint="draw one agent class (--specialise is_bus) or one target (--target), or write "
                                   "--format dot (any size) and render it with Graphviz"))
    return render(layout(graph, terminals), fmt)


def check_writable(path: str | Path) -> None:
    """Fail before the drawing work if ``path`` cannot be written (a folder, a read-only parent)."""
    import os

    path = Path(path)
    if path.is_dir():
        raise ResinDrawError(Diagnostic("cannot write the drawing: this is a folder", path=str(path), code="draw-output",
                                        hint="give a file name such as circuit.svg"))
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ResinDrawError(Diagnostic(f"cannot write the drawing: {parent} is not a writable folder",
                                        path=str(path), code="draw-output",
                                        hint="choose an output path in a folder you can write"))


def write_drawing(graph: DiagramGraph, path: str | Path, fmt: str | None = None, terminals: str = "auto") -> str:
    """Draw ``graph`` to ``path`` atomically (readers see the old file or the new one); returns the format."""
    fmt = output_format(path, fmt)
    check_writable(path)
    data = draw_bytes(graph, fmt, terminals)
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise ResinDrawError(Diagnostic(f"cannot write the drawing: {exc.strerror or exc}", path=str(path),
                                        code="draw-output", hint="choose an output path in a folder you can write")
                             ) from exc
    return fmt
