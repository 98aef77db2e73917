"""``tracs report ...``: tables (and later plots) from result files.

``tracs report table RESULTS... -o DIR`` writes Table 1 as Markdown, CSV and LaTeX.
RESULTS are run results: a test run's ``result.json``, its output folder or a ``tracs demo``
run folder; ``NAME=PATH`` names the backbone. Each result carries its metric convention.

``tracs report curve METRICS_CSV -o PNG`` draws a backbone's training curve from its Lightning CSV log.

``tracs report build RUN_DIR [--compare RUN_DIR ...] -o DIR`` writes the paper's
Figs. 3-7, Table 1 and one ``index.html`` (docs/report.md).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tracs report", description="tables from TraCS result files")
    sub = parser.add_subparsers(dest="command", required=True)
    table = sub.add_parser("table", help="Table 1: Base vs +TraCS per backbone and mode of mobility")
    table.add_argument("results", nargs="+",
                       help="result.json file(s) or run folder(s) holding one; NAME=PATH sets the backbone name")
    table.add_argument("-o", "--out", required=True, type=Path, help="output folder")
    table.add_argument(
        "--metrics", nargs="+", default=None, help="metric columns (default: bMinADE6 bMinADE1 bMinFDE1)"
    )
    table.add_argument(
        "--point-metrics", action="store_true", help="also the k=1 point metrics minADE1 minFDE1 MR1"
    )
    table.add_argument("--no-balanced", action="store_true", help="omit the class-balanced row")
    table.add_argument("--decimals", type=int, default=4, help="digits of metric values (default 4)")
    table.add_argument("--stem", default="table1", help="file name stem (default table1)")
    curve = sub.add_parser("curve", help="a backbone's training curve from its Lightning CSV log (metrics.csv)")
    curve.add_argument("log", type=Path, help="the CSVLogger's metrics.csv (QCNet: <fit>/qcnet/version_0/metrics.csv)")
    curve.add_argument("-o", "--out", required=True, type=Path, help="the PNG to write")
    curve.add_argument("--title", default="Training curve", help="the figure's title")
    build = sub.add_parser("build", help="Figs. 3-7, Table 1 and index.html of one or more runs")
    build.add_argument("run", help="a TraCS callback output folder or a `tracs demo` run folder (NAME=PATH names it)")
    build.add_argument("--compare", nargs="+", default=[], metavar="RUN_DIR", help="more runs (backbones) beside it")
    build.add_argument("-o", "--out", required=True, type=Path, help="output folder")
    build.add_argument("--trust", nargs="+", default=[], metavar="[NAME=]DIR",
                       help="trust fit folder(s) (Figs. 6-7): NAME=DIR for the run named NAME, plain DIRs go to "
                            "the runs in order (RUN_DIR first, then --compare)")
    build.add_argument("--data-root", nargs="+", default=[], metavar="[NAME=]DIR",
                       help="AV2-layout root(s) of the runs' scenes (Fig. 4): NAME=DIR for one run, plain DIRs "
                            "to the runs in order; one plain DIR serves every run that knows no root of its own")
    build.add_argument("--scenarios", nargs="+", default=None, help="Fig. 4 scenario ids (default: worst Base)")
    build.add_argument("--cases", type=int, default=2, help="Fig. 4: number of worst Base scenarios (default 2)")
    build.add_argument("--frac", type=float, default=0.3, help="Fig. 3: LOWESS span (default 0.3)")
    build.add_argument("--bootstrap", type=int, default=200, help="Fig. 3: bootstrap resamples (default 200)")
    build.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    return parser


def main(argv: list[str] | None = None) -> int:
    from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, Table1Error, write_table1

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    if args.command == "table":
        metrics = tuple(args.metrics) if args.metrics else DEFAULT_METRICS
        if args.point_metrics:
            metrics += tuple(m for m in POINT_METRICS if m not in metrics)
        try:
            paths = write_table1(args.results, args.out, metrics, not args.no_balanced, args.decimals, args.stem)
        except Table1Error as exc:
            print(f"tracs report table: {exc}", file=sys.stderr)
            return 2
        print(paths["markdown"].read_text(encoding="utf-8"))
        for kind, path in paths.items():
            print(f"wrote {kind}: {path}")
    elif args.command == "curve":
        from tracs_plugins.reports.training_curve import TrainingLogError, plot_training_curve

        try:
            print(f"wrote {plot_training_curve(args.log, args.out, args.title)}")
        except TrainingLogError as exc:
            print(f"tracs report curve: {exc}", file=sys.stderr)
            return 2
    elif args.command == "build":
        return _build(args)
    return 0


def _build(args: argparse.Namespace) -> int:
    from tracs_plugins.reports.build import build_report
    from tracs_plugins.reports.run_data import ReportError, load_run

    if not 0.0 < args.frac <= 1.0 or args.bootstrap < 0 or args.cases < 0:
        print("tracs report build: Expected 0 < --frac <= 1, --bootstrap >= 0 and --cases >= 0", file=sys.stderr)
        return 2
    try:
        runs = [load_run(args.run)] + [load_run(r) for r in args.compare]
        assign_folders(runs, args.trust, "trust_dir", "--trust")
        assign_folders(runs, args.data_root, "data_root", "--data-root", share_single=True)
        report = build_report(runs, args.out, args.scenarios, args.cases, frac=args.frac, n_boot=args.bootstrap,
                              seed=args.seed)
    except (ReportError, FileNotFoundError) as exc:
        print(f"tracs report build: {exc}", file=sys.stderr)
        return 2
    for fig in report.figures:
        print(f"wrote {fig['key']}: {fig['png']} (data {fig['csv']})")
    for note in report.notes:
        print(f"note: {note}")
    print(f"report: {report.index}")
    return 0


def assign_folders(runs: list, values: list[str], attr: str, flag: str, share_single: bool = False) -> None:
    """Set ``attr`` of the runs from ``[NAME=]DIR`` values (see the flags' help).

    Raises:
        ReportError: a NAME no run has, more plain values than runs, or a folder that does not exist.
    """
    from tracs_plugins.reports.run_data import ReportError

    by_name = {r.name: r for r in runs}
    plain: list[Path] = []
    named: list[tuple[Any, Path]] = []
    for value in values:
        name, sep, rest = str(value).partition("=")
        if sep and not Path(value).exists():
            if name not in by_name:
                raise ReportError(f"{flag} {value}: no run is named {name!r}; the runs are {list(by_name)}")
            target, folder = by_name[name], Path(rest)
        else:
            target, folder = None, Path(value)
        if not folder.is_dir():
            raise ReportError(f"{flag} {value}: {folder} is not a folder")
        if target is None:
            plain.append(folder)
        else:
            named.append((target, folder))
    if share_single and len(plain) == 1 and len(runs) > 1:
        for run in runs:
            if run is runs[0] or getattr(run, attr) is None:
                setattr(run, attr, plain[0])
    elif len(plain) > len(runs):
        raise ReportError(f"{flag}: {len(plain)} plain folders for {len(runs)} runs; name them NAME=DIR")
    else:
        for run, folder in zip(runs, plain, strict=False):
            setattr(run, attr, folder)
    for run, folder in named:  # NAME=DIR wins over a plain value
        setattr(run, attr, folder)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
