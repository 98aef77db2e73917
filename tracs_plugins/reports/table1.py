"""The paper's Table 1: Base vs +TraCS per backbone and mode of mobility, with relative change.

Table 1 reads one schema: run results (:class:`~tracs_plugins.pipeline.run_result.RunResult`),
given as objects or as their file (``result.json``, which every ``tracs test`` run writes
into its output folder). :func:`load_results` takes a result, a ``result.json`` path, a run
folder (the callback's output folder or a ``tracs demo`` run folder, found as the report finds
it: ``result.json``, or for a run written before it the result made from its rows), ``NAME=PATH``
to name the backbone, a mapping ``{name: result or path}``, or a list of these.

Relative change is the result's (``100 (tracs - base) / base``); the paper's colour rule marks
``|change| < 0.05 %`` negligible (grey ``\\dflat``), otherwise an improvement (green
``\\dgood``) or a degradation (red ``\\dbad``); every metric here is lower-is-better.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text
from tracs_plugins.pipeline.run_result import RESULT_FILE, ResultError, RunResult
from tracs_plugins.reports.table1_format import NEGLIGIBLE_PCT, _latex, _markdown, convention_line

__all__ = [
    "DEFAULT_METRICS",
    "POINT_METRICS",
    "NEGLIGIBLE_PCT",
    "ROW_GROUPS",
    "Table1Error",
    "load_results",
    "table1_frame",
    "write_table1",
]

#: The paper's columns.
DEFAULT_METRICS: tuple[str, ...] = ("bMinADE6", "bMinADE1", "bMinFDE1")
#: The k = 1 point metrics the paper mentions but omits (``--point-metrics``).
POINT_METRICS: tuple[str, ...] = ("minADE1", "minFDE1", "MR1")
#: Row groups in the paper's order (class rows alphabetical after Overall), then Balanced.
ROW_GROUPS: tuple[str, ...] = (
    "overall",
    "bus",
    "cyclist",
    "motorcyclist",
    "pedestrian",
    "vehicle",
    "balanced",
)


class Table1Error(TracsError, ValueError):
    """Results that are not run results; the message names them and the fix."""


def _read(path: Path, name: str | None) -> RunResult:
    """A ``result.json``, or the result of a run folder as the report reads it (``reports.run_data.load_run``:
    a callback output or ``tracs demo`` folder; one written before ``result.json`` existed gives its rows')."""
    from tracs_plugins.reports.run_data import ReportError, load_run

    try:
        found = next((p for p in (path, path / RESULT_FILE, path / "test" / "tracs" / RESULT_FILE) if p.is_file()), None)
        if found is not None:
            result: RunResult | None = RunResult.read(found)
        elif path.is_dir():
            result = load_run(path).result
        else:
            raise Table1Error(f"{path}: no run result here (no such file or folder); pass a `tracs test` output "
                              "folder, a `tracs demo` run folder or a result.json")
    except (ResultError, ReportError) as exc:
        raise Table1Error(str(exc)) from exc
    if result is None:
        raise Table1Error(f"{path}: the run has no metrics (a split without ground truth?)")
    return result.renamed(name) if name else result


def _one(item: Any, name: str | None) -> RunResult:
    if isinstance(item, RunResult):
        return item.renamed(name) if name else item
    if isinstance(item, str | Path):
        text = str(item)
        label, sep, rest = text.partition("=")
        if sep and not Path(text).exists():
            name, text = name or label, rest
        return _read(Path(text), name)
    raise Table1Error(f"Expected a RunResult, a result.json or a run folder but got {type(item).__name__}")


def load_results(results: Any) -> list[RunResult]:
    """Run results from any of the forms the module docstring lists, in order."""
    if isinstance(results, Mapping):
        return [_one(value, str(name)) for name, value in results.items()]
    if isinstance(results, RunResult | str | Path):
        return [_one(results, None)]
    if isinstance(results, Sequence):
        return [r for item in results for r in load_results(item)]
    raise Table1Error(f"Expected run results (RunResult, result.json, run folder) but got {type(results).__name__}")


def _status(change: float) -> str:
    if not math.isfinite(change):
        return ""
    if abs(change) < NEGLIGIBLE_PCT:
        return "negligible"
    return "improved" if change < 0 else "degraded"


def table1_frame(
    results: Any, metrics: Sequence[str] = DEFAULT_METRICS, balanced: bool = True
) -> pd.DataFrame:
    """One row per (backbone, mode) with ``n`` and ``<m>_base, <m>_tracs, <m>_delta, <m>_change_pct, <m>_status``."""
    runs = load_results(results)
    if not runs:
        raise Table1Error("no run results given")
    for run in runs:
        unknown = [m for m in metrics if m not in run.metrics]
        if unknown:
            raise Table1Error(f"{run.backbone}: expected metrics among {sorted(run.metrics)} but {unknown} are missing")
    groups = [g for g in ROW_GROUPS if balanced or g != "balanced"]
    out = []
    for run in runs:
        for group in groups:
            row: dict[str, Any] = {"backbone": run.backbone, "mode": group.capitalize(), "n": run.count(group)}
            for m in metrics:
                base, tracs, change = run.value("base", m, group), run.value("tracs", m, group), run.change_pct(m, group)
                row.update({f"{m}_base": base, f"{m}_tracs": tracs, f"{m}_delta": tracs - base,
                            f"{m}_change_pct": change, f"{m}_status": _status(change)})
            out.append(row)
    return pd.DataFrame(out)


def write_table1(
    results: Any,
    out_dir: str | Path,
    metrics: Sequence[str] = DEFAULT_METRICS,
    balanced: bool = True,
    decimals: int = 4,
    stem: str = "table1",
) -> dict[str, Path]:
    """Write ``<stem>.md``, ``<stem>.csv`` and ``<stem>.tex`` atomically; returns their paths.

    Args:
        results: any form :func:`load_results` takes (e.g. ``{"DeMo": run_result}``).
        out_dir: folder for the three files (created).
        metrics: metric columns (default: the paper's; add :data:`POINT_METRICS` for k = 1).
        balanced: add the class-balanced row (mean over the classes present).
        decimals: digits of the metric values (the paper: 4).

    Each result's metric convention is said in the Markdown legend, a LaTeX comment and a
    ``metric_convention`` CSV column.
    """
    runs = load_results(results)
    df = table1_frame(runs, metrics, balanced)
    known = {r.backbone: r.convention for r in runs if r.convention}
    convention: str | Mapping[str, str] | None = known or None
    line = convention_line(convention)
    out_dir = Path(out_dir)
    paths = {
        "markdown": out_dir / f"{stem}.md",
        "csv": out_dir / f"{stem}.csv",
        "latex": out_dir / f"{stem}.tex",
    }
    markdown, latex, csv = _markdown(df, metrics, decimals), _latex(df, metrics, decimals), df
    if line:
        markdown += line + "\n"
        latex = f"% {line}\n" + latex
        per = convention if isinstance(convention, Mapping) else {}
        csv = df.assign(metric_convention=[per.get(b, convention if isinstance(convention, str) else "")
                                           for b in df["backbone"]])
    atomic_write_text(paths["markdown"], markdown)
    atomic_write_text(paths["csv"], csv.to_csv(index=False, float_format="%.10g"))
    atomic_write_text(paths["latex"], latex)
    return paths
