"""``tracs rules draw RULES... -o circuit.svg``: the compiled decision diagram as a picture.

The format follows the extension (``.svg``, ``.png``; ``.dot``/``.gv`` for Graphviz text)
or ``--format``. ``--target`` draws one target (default: all, shared nodes once);
``--specialise CLASS`` draws the diagram restricted to one agent class, as the evaluator
specialises on the context atoms. A mistake (unknown target or class, a path that cannot
be written, an unknown extension) is one line and exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from tracs_plugins.errors import debug_enabled, one_line
from tracs_plugins.resin.diagram_graph import diagram_graph, specialisation
from tracs_plugins.resin.draw import check_writable, output_format, write_drawing
from tracs_plugins.resin.errors import ResinError
from tracs_plugins.resin.program import load_rules

__all__ = ["register", "draw_command"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``draw`` sub-command to ``tracs rules`` (its handler is ``args.handler``)."""
    p = sub.add_parser("draw", help="draw the compiled decision diagram (svg, png or Graphviz dot)",
                       description="Draw the compiled decision diagram of each target: one node per diagram node "
                                   "(its source atom, or P(p) head@line for a clause coin), edges labelled with the "
                                   "values they carry (intervals between the program's thresholds, true/false). "
                                   "The format follows the extension (.svg, .png, .dot/.gv) or --format.")
    p.add_argument("files", nargs="+", metavar="RULES", help="a .resin path or a shipped program's name (all, ...)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="circuit.svg, circuit.png or circuit.dot")
    p.add_argument("--format", choices=("svg", "png", "dot"), help="override the format the extension gives")
    p.add_argument("--target", help="target atom or topic (default: every target)")
    p.add_argument("--specialise", "--specialize", metavar="CLASS", dest="specialise",
                   help="restrict to one agent class: is_bus (or bus), is_pedestrian, ...")
    p.add_argument("--terminals", choices=("auto", "shared", "copied"), default="auto",
                   help="draw true/false once (shared) or once per edge (copied; auto: for more than 20 nodes)")
    p.set_defaults(handler=draw_command)


def draw_command(args: argparse.Namespace) -> int:
    try:
        fmt = output_format(args.output, args.format)  # cheap checks before compiling
        check_writable(args.output)
        program = load_rules(args.files)
        targets = [program._target(args.target)] if args.target else list(program.targets)
        assignment = specialisation(program.diagram, args.specialise, program.path) if args.specialise else None
        names = " ".join(args.files)
        title = f"{names}: {', '.join(targets)}" + (f", specialised to {args.specialise}" if args.specialise else "")
        graph = diagram_graph(program.diagram, targets, assignment, program.checked.program.clauses, title)
        write_drawing(graph, args.output, fmt, args.terminals)
    except ResinError as exc:
        if debug_enabled():
            raise
        print(f"tracs rules draw: error: {one_line(exc)}", file=sys.stderr)
        return 2
    variables = sum(n.kind == "variable" for n in graph.nodes)
    print(f"wrote {args.output} ({fmt}): {variables} decision nodes, {len(graph.edges)} edges")
    return 0
