"""``tracs report ...``: tables (and later plots) from result files.

``tracs report table RESULTS... -o DIR`` writes Table 1 as Markdown, CSV and LaTeX.
RESULTS are metrics files of test runs (``metrics.json``/``metrics.csv``/results
parquet) or a JSON naming several; ``NAME=PATH`` names the backbone of a file.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tracs report", description="tables from TraCS result files")
    sub = parser.add_subparsers(dest="command", required=True)
    table = sub.add_parser("table", help="Table 1: Base vs +TraCS per backbone and mode of mobility")
    table.add_argument("results", nargs="+", help="results file(s); NAME=PATH sets the backbone name")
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
            paths = write_table1(
                args.results, args.out, metrics, not args.no_balanced, args.decimals, args.stem
            )
        except Table1Error as exc:
            print(f"tracs report table: {exc}", file=sys.stderr)
            return 2
        print(paths["markdown"].read_text(encoding="utf-8"))
        for kind, path in paths.items():
            print(f"wrote {kind}: {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
