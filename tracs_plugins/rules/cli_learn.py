"""``tracs rules learn RULES (--table FILE.csv | --data-root DIR --cache DIR) -o OUT``.

Fits every ``P(...)`` clause weight of one rules file (except those given with ``--fix``)
and writes the program back as Resin text with the fitted numbers, every other character
unchanged (atomically). Prints a table: each weight written -> learned (with its
standard error from the table's likelihood), the loss before and after. Errors are one
line naming the file, line and column, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from tracs_plugins.errors import TracsError, one_line
from tracs_plugins.files import atomic_write_text
from tracs_plugins.resin.errors import ResinError
from tracs_plugins.resin.learn import INIT_MARGIN, FitResult
from tracs_plugins.resin.parameters import format_probability, rewrite_probabilities
from tracs_plugins.resin.program import load_rules

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tracs rules learn",
                                description="fit the P(...) clause weights of a rules file to data")
    p.add_argument("rules", metavar="RULES", help="one .resin file (or a shipped program's name)")
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="where to write the learned program")
    data = p.add_argument_group("data (one of)")
    data.add_argument("--table", metavar="FILE.csv",
                      help="labelled source values: one column per source atom (a Density atom: its mean, and "
                           "ATOM.std), one named after the target (0/1); maximum likelihood")
    data.add_argument("--data-root", metavar="DIR", help="scenario folders (with --cache): rank each scenario's "
                                                         "ground-truth future first in the pooled posterior")
    data.add_argument("--cache", metavar="DIR", help="the prediction cache (ForecastCache) of --data-root")
    data.add_argument("--config", metavar="YAML", help="the run config of `tracs test` (its TraCSCallback's StaR Map "
                                                     "settings, eps, agent selection); default: the callback's defaults")
    data.add_argument("--split", help="split folder under --data-root (default: the cache manifest's)")
    data.add_argument("--limit", type=int, help="use the first N scenarios only")
    data.add_argument("--w", type=float, default=1.0, help="pool weight w of eq. 4 while learning (default 1)")
    p.add_argument("--target", help="target atom or topic (default: the program's first)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME[=VALUE]",
                   help="keep a weight (its written value, or VALUE), e.g. --fix 'lucky#0'; repeatable")
    p.add_argument("--optimizer", choices=("lbfgs", "adam"), default="lbfgs")
    p.add_argument("--steps", type=int, default=100, help="outer steps (L-BFGS: up to 20 iterations each)")
    p.add_argument("--lr", type=float, help="learning rate (default: 1 for L-BFGS, 0.05 for Adam)")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    return p


def _progress(total: int, enabled: bool) -> tuple[Callable[[int, float], None] | None, Callable[[], None]]:
    if not enabled:
        return None, lambda: None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   transient=True)
    bar.start()
    task = bar.add_task("fitting", total=total)

    def update(step: int, loss: float) -> None:
        bar.update(task, completed=step, description=f"fitting (loss {loss:.6g})")

    return update, bar.stop


def _scene_progress(enabled: bool) -> tuple[Callable[[int, int], None] | None, Callable[[], None]]:
    """A bar over the scenes whose StaR Map values are computed (the slow part of --data-root)."""
    if not enabled:
        return None, lambda: None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("StaR Map"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), transient=True)
    state: dict[str, int] = {}

    def update(done: int, total: int) -> None:
        if "task" not in state:
            bar.start()
            state["task"] = bar.add_task("scenes", total=total)
        bar.update(state["task"], completed=done)

    return update, bar.stop


def _report(result: FitResult, loss_name: str) -> str:
    lines = [f"{'parameter':<24} {'written':>9} {'learned':>10} {'std err':>9}"]
    for name, value in result.parameters.items():
        if name in result.fixed:
            learned, se = f"{format_probability(value)} (fixed)", ""
        else:
            learned = format_probability(value)
            s = result.std_error.get(name)
            se = "" if s is None else ("inf" if s == float("inf") else f"{s:.2g}")
        lines.append(f"{name:<24} {format_probability(result.initial[name]):>9} {learned:>10} {se:>9}")
    lines.append(f"{loss_name}: {result.initial_loss:.6g} at the start (the written weights, at least "
                 f"{INIT_MARGIN:g} inside (0, 1)) -> {result.loss:.6g} after {result.steps} step(s)"
                 + ("" if result.converged or result.optimizer != "lbfgs" else " (not converged: raise --steps)"))
    for name in result.unused:
        lines.append(f"warning: the data carry no gradient for '{name}' (its clause never fires): kept at start")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(argv or []))
    if (args.table is None) == (args.data_root is None):
        print("tracs rules learn: error: give either --table FILE.csv or --data-root DIR --cache DIR",
              file=sys.stderr)
        return 2
    if args.data_root is not None and args.cache is None:
        print("tracs rules learn: error: --data-root needs --cache DIR (the prediction cache)", file=sys.stderr)
        return 2
    try:
        program = load_rules(args.rules)
        from tracs_plugins.resin.learn import resolve_fixed

        fixed = resolve_fixed(program, args.fix)
        options = {"optimizer": args.optimizer, "steps": args.steps, "lr": args.lr}
        show = not args.no_progress and sys.stderr.isatty()
        collect, stop_collect = _scene_progress(show)
        update, stop = _progress(args.steps, show)
        try:
            if args.table is not None:
                from tracs_plugins.resin.learn import learn_from_table
                from tracs_plugins.resin.table import read_table

                table = read_table(args.table, program, args.target)
                for name in table.ignored:
                    print(f"{args.table}: warning: column '{name}' is not used by the target (ignored)",
                          file=sys.stderr)
                print(f"{args.table}: {table.rows} rows, {len(table.sources)} source column(s)")
                result = learn_from_table(program, table.sources, table.labels, target=args.target, fixed=fixed,
                                          progress=update, **options)
                loss_name = "mean negative log-likelihood"
            else:
                from .trajectories import learn_from_trajectories

                result, summary = learn_from_trajectories(
                    program, Path(args.data_root), Path(args.cache), split=args.split, limit=args.limit,
                    config=args.config, w=args.w, target=args.target, fixed=fixed,
                    collect_progress=collect, progress=update, **options)
                print(summary)
                loss_name = "mean cross-entropy of the pooled posterior towards the closest mode"
        finally:
            stop_collect()
            stop()
        learned = {n: v for n, v in result.parameters.items() if n not in result.fixed}
        text = rewrite_probabilities(program.checked.program, learned)
        atomic_write_text(args.out, text)
    except ResinError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except TracsError as exc:  # the cache, the scenes, the run config
        print(f"tracs rules learn: error: {one_line(exc)}", file=sys.stderr)
        return 2
    print(_report(result, loss_name))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1:]))
