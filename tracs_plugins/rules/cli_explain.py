"""``tracs rules explain RULES SCENARIO_DIR [--cache DIR]``: the states and atoms that decided each score.

For the focal agent's recorded future (and, with a prediction cache, each of its K modes):
the score, the least compliant states with their share of the score's log deficit, the most
probable violation there (where it differs from the most probable compliant world) and the
single facts that would flip the verdict ``P(C) >= 0.5``. ``--format json`` prints the same
as one JSON object. The computation lives in :mod:`tracs_plugins.explain`; this module only
parses and prints (and imports torch only once a command runs).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["main", "render"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tracs rules explain", description=__doc__.splitlines()[0])
    p.add_argument("rules", help="rule files or shipped programs, comma-separated (e.g. all)")
    p.add_argument("scenario_dir", help="one scenario folder (<id>/scenario_<id>.parquet and its map)")
    p.add_argument("--cache", default=None, help="a prediction cache (tracs predict's folder): explain its K modes too")
    p.add_argument("--config", action="append", default=[],
                   help="a run config (tracs test's) whose StaR Map settings, eps and history steps to use "
                        "(repeatable; as `tracs rules audit --config`)")
    p.add_argument("--agent-selection", choices=["config", "authors", "all"], default="config",
                   help="which other agents the interaction relations read: the --config's (default; without "
                        "--config: the TraCS authors' filter, as the audit), the authors' filter, or every agent")
    p.add_argument("--others", choices=["truth", "extrapolate"], default="truth",
                   help="other agents for the recorded future: their recorded futures (default) or extrapolation")
    p.add_argument("--target", default=None, help="the program target (atom or topic) to explain; default: the "
                                                  "program's first, as the scorer's")
    p.add_argument("--eps", type=float, default=None, help="eq. 3's clamp (default: the config's, else 1e-6)")
    p.add_argument("--states", type=int, default=3, help="decisive (least compliant) states per mode (default 3)")
    p.add_argument("--critical", type=int, default=4, help="critical changes listed per state (default 4)")
    p.add_argument("--format", choices=["text", "json"], default="text")
    return p


def _num(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def render(explanation: Any, console: Any) -> None:
    """Print a :class:`~tracs_plugins.explain.ScenarioExplanation` as rich tables."""
    from rich.table import Table

    e = explanation
    s = e.settings
    from dataclasses import asdict

    from tracs_plugins.other_agents import AUTHORS_SELECTION

    selection = ("every agent" if s["agent_selection"] is None else "the TraCS authors' agent selection"
                 if s["agent_selection"] == asdict(AUTHORS_SELECTION) else f"agent selection {s['agent_selection']}")
    console.print(f"[bold]scenario {e.scenario_id}[/bold] (focal {e.agent_class}); target [bold]{e.target}[/bold] "
                  f"of {', '.join(s['rules'])}; verdict {s['verdict']}; eps {s['eps']:g}; other agents: "
                  f"{s['others']} for the recorded future, {selection}")
    summary = Table(title="scores (eq. 3: geometric mean of P(C) over the states; TraCS score = its share over "
                          "the K modes)", title_justify="left")
    for col in ("mode", "p_base", "TraCS score", "compliance", "min P(C)", "judged", "decisive steps"):
        summary.add_column(col, justify="right" if col not in ("mode", "judged") else "left")
    for m in e.modes:
        summary.add_row(m.label, _num(m.p_base), _num(m.score), _num(m.compliance), _num(m.min_p),
                        "compliant" if m.compliance >= 0.5 else "non-compliant",
                        ", ".join(str(st.step) for st in m.states))
    console.print(summary)
    for m in e.modes:
        table = Table(title=f"{m.label}: compliance {m.compliance:.3f}" +
                      ("" if m.score is None else f", TraCS score {m.score:.3f}"), title_justify="left",
                      show_lines=True)
        table.add_column("step (t)", justify="right")
        table.add_column("P(C)", justify="right")
        table.add_column("share", justify="right")
        table.add_column("most probable violation (P) - where the most probable compliant world differs")
        table.add_column("changes that flip the verdict: fact (P now) -> P(C)")
        for st in m.states:
            if st.compliant_p <= 0.0:
                violation = (f"P {st.violation_p:.3g}: no world is compliant here; "
                             + ("; ".join(st.violation) or "no single change makes it compliant"))
            else:
                violation = (f"P {st.violation_p:.3g}: " + ("; ".join(st.violation) or "-")
                             + (f"\ninstead of (P {st.compliant_p:.3g}): " + "; ".join(st.compliant)
                                if st.compliant else ""))
            flips = "\n".join(f"{fact} ({p_fact:.2g}) -> {after:.3f}" for fact, after, p_fact in st.critical) or "none"
            table.add_row(f"{st.step} ({st.time_s:g} s)", f"{st.p:.3f}", f"{st.share:.0%}", violation, flips)
        console.print(table)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(argv or []))
    from tracs_plugins.audit.cli import scoring_settings
    from tracs_plugins.explain import explain_scenario

    settings = scoring_settings(args.config, args.eps, args.agent_selection)
    from tracs_plugins.errors import TracsError

    try:
        explanation = explain_scenario(args.rules, args.scenario_dir, cache=args.cache, others=args.others,
                                       states=args.states, critical=args.critical, target=args.target, **settings)
    except TracsError:
        raise  # one line from the `tracs` entry point
    except (ValueError, FileNotFoundError) as exc:  # a wrong target or setting: one line, exit 2
        print(f"tracs rules explain: error: {exc}", file=sys.stderr)
        return 2
    if args.format == "json":
        print(json.dumps(explanation.to_dict(), indent=2))
        return 0
    from rich.console import Console

    render(explanation, Console(width=None if sys.stdout.isatty() else 160, file=sys.stdout))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
