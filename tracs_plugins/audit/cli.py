"""``tracs rules audit RULES DATA_ROOT``: do the recorded futures comply with the rules?

Prints, for the focal agents' ground-truth futures: the share judged non-compliant per
program and class (all scenarios, and the ones the simulator labels compliant where it
labels them), per component of each program, the confusion with the simulator's labels, and
the worst cases with the state that failed. ``--out DIR`` also writes ``audit_rows.csv``
(one row per scenario x program x component), ``audit.json`` (settings, tables, worst
cases), ``audit.md`` and PNG pictures of the worst cases.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tracs rules audit", description=__doc__.splitlines()[0])
    p.add_argument("rules", help="rule files or shipped programs, comma-separated (e.g. all or buses,cyclists)")
    p.add_argument("data_root", help="<root>/<split>/<id>/ (tracs sim generate's layout or AV2's), a folder of "
                                     "scenario folders, or one scenario folder")
    p.add_argument("--split", default="test", help="split folder under DATA_ROOT (default: test)")
    p.add_argument("--others", choices=["truth", "extrapolate"], default="truth",
                   help="other agents: their recorded futures (default) or constant-velocity extrapolation")
    p.add_argument("--config", action="append", default=[],
                   help="a run config (tracs test's) or trust config whose StaR Map settings, eps and history steps "
                        "to use (repeatable; as `tracs trust fit --config`)")
    p.add_argument("--agent-selection", choices=["config", "authors", "all"], default="config",
                   help="which other agents' recorded futures the interaction relations read: the --config's "
                        "agent_selection (default; without --config: the authors' filter), the TraCS authors' "
                        "filter (moving > 0.25 m/s, within 25 m, at most 15), or every agent")
    p.add_argument("--eps", type=float, default=None, help="eq. 3's clamp (default: the config's, else 1e-6)")
    p.add_argument("--limit", type=int, default=None, help="audit only the first N scenarios")
    p.add_argument("--worst", type=int, default=5, help="worst cases listed per program (default 5)")
    p.add_argument("--pictures", type=int, default=3, help="worst cases drawn per program with --out (default 3)")
    p.add_argument("--out", default=None, help="folder for the CSV, JSON, Markdown and PNG files")
    return p


def _settings(configs: list[str]) -> dict:
    """StaR Map settings, eps and history steps from run / trust configs (as the callback reads them)."""
    if not configs:
        return {}
    from tracs_plugins.pipeline.run_config import read_run_config

    spec = read_run_config(configs).spec()  # the one ScoringSpec constructor: dt follows the data
    return {"starmap": spec.starmap, "eps": spec.eps, "num_history_steps": spec.num_history_steps,
            "agent_selection": spec.agent_selection}


def scoring_settings(config: list[str] | None, eps: float | None, agent_selection: str) -> dict:
    """The scoring keywords of a run config (``--config``), ``--eps`` and ``--agent-selection``
    (``config``: the config's, or the TraCS authors' without one; ``authors``; ``all``)."""
    from tracs_plugins.other_agents import AUTHORS_SELECTION

    settings = _settings(config)
    if eps is not None:
        settings["eps"] = eps
    if agent_selection == "authors" or (agent_selection == "config" and not config):
        settings["agent_selection"] = AUTHORS_SELECTION
    elif agent_selection == "all":
        settings["agent_selection"] = None
    return {k: v for k, v in settings.items() if v is not None}


def _progress(iterator, total):  # noqa: ANN001, ANN202
    from rich.progress import track

    return track(iterator, total=total, description="scoring recorded futures", transient=True,
                 disable=not sys.stderr.isatty())


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(argv or []))
    from tracs_plugins.audit.report import render, write_outputs
    from tracs_plugins.audit.run import AuditError, run_audit
    from tracs_plugins.config_io import ConfigError
    from tracs_plugins.resin import ResinError

    try:
        settings = scoring_settings(args.config, args.eps, args.agent_selection)
        result = run_audit(args.rules, args.data_root, split=args.split, others=args.others, limit=args.limit,
                           progress=_progress, **settings)
    except (AuditError, ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"tracs rules audit: error: {exc}", file=sys.stderr)
        return 2
    except ResinError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    print(render(result, worst=args.worst))
    if args.out:
        written = write_outputs(result, Path(args.out), worst=args.worst, pictures=args.pictures)
        print(f"wrote {len(written)} files under {args.out}: " + ", ".join(p.name for p in written[:6])
              + (" ..." if len(written) > 6 else ""))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
