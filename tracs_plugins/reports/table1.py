"""The paper's Table 1: Base vs +TraCS per backbone and mode of mobility, with relative change.

Results schema (what :func:`load_results` reads; the TraCS callback writes the first
form as ``metrics.json`` / ``metrics.csv`` of every test run):

1. Flat metrics of one run: ``{"<arm>/<metric>/<group>": value}`` with arm ``base`` or
   ``tracs``, metric e.g. ``bMinADE1``, group ``overall``, a class name or ``balanced``;
   optional ``"count/<group>"``. Other keys (``delta_pct/...``, ``gate_rate/...``) are ignored.
2. Several backbones: ``{"<backbone>": <flat metrics or path to a metrics file>}``
   (optionally under a top-level ``"backbones"`` key; paths relative to the JSON file).
   Per backbone, ``{"base": {...}, "tracs": {...}}`` of two ``ForecastMetrics.compute()``
   results (keys ``"<metric>/<group>"``, tensor values) works as well.
3. A long table (CSV, parquet or JSON records) with columns ``arm, metric, group,
   value`` and optionally ``backbone`` (the callback's ``metrics.csv`` is this).
4. The callback's per-scenario results parquet (``agent_class``, ``base_<metric>``,
   ``tracs_<metric>`` columns): aggregated here with the metrics' class summary.

Relative change is ``100 (tracs - base) / base``; the paper's colour rule marks
``|change| < 0.05 %`` negligible (grey ``\\dflat``), otherwise an improvement (green
``\\dgood``) or a degradation (red ``\\dbad``); every metric here is lower-is-better.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text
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
_ARMS = ("base", "tracs")
_COLUMNS = ["backbone", "arm", "metric", "group", "value"]


class Table1Error(TracsError, ValueError):
    """A results file or mapping that does not fit the schema; the message names it."""


def _flatten_arms(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """``{"base": {...}, "tracs": {...}}`` (e.g. two ``ForecastMetrics.compute()``) -> flat keys."""
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        if key in _ARMS and isinstance(value, Mapping):
            flat.update({f"{key}/{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    return flat


def _flat_to_rows(flat: Mapping[str, Any], backbone: str, source: str) -> list[dict[str, Any]]:
    rows = []
    for key, value in _flatten_arms(flat).items():
        value = float(value) if hasattr(value, "item") else value  # torch / numpy scalars
        parts = str(key).split("/")
        if len(parts) == 3 and parts[0] in _ARMS:
            rows.append(dict(zip(_COLUMNS, [backbone, *parts, value], strict=True)))
        elif len(parts) == 2 and parts[0] == "count":
            rows.append(dict(zip(_COLUMNS, [backbone, "", "count", parts[1], value], strict=True)))
    if not rows:
        raise Table1Error(
            f"{source}: no '<arm>/<metric>/<group>' keys (arm 'base' or 'tracs') for backbone {backbone!r}; "
            "expected the TraCS callback's metrics.json or {'base': {...}, 'tracs': {...}} of "
            "ForecastMetrics.compute() results"
        )
    return rows


def _aggregate_scenarios(df: pd.DataFrame, backbone: str, source: str) -> list[dict[str, Any]]:
    """Per-scenario rows (the callback's results parquet) -> group means."""
    import torch

    from tracs_plugins.metrics.functional import class_summary
    from tracs_plugins.vocabulary import AGENT_CLASSES

    metrics = [c[5:] for c in df.columns if c.startswith("base_") and f"tracs_{c[5:]}" in df.columns]
    if not metrics:
        raise Table1Error(f"{source}: per-scenario results without base_<metric>/tracs_<metric> columns")
    names = df["agent_class"].astype(str).tolist()
    cls = torch.tensor([AGENT_CLASSES.index(n) if n in AGENT_CLASSES else -1 for n in names])
    flat: dict[str, float] = {"count/overall": float(len(df))}
    flat.update({f"count/{c}": float(names.count(c)) for c in AGENT_CLASSES})
    for arm in _ARMS:
        per = {m: torch.tensor(df[f"{arm}_{m}"].to_numpy(dtype=np.float64)) for m in metrics}
        flat.update({f"{arm}/{k}": float(v) for k, v in class_summary(per, cls).items()})
    return _flat_to_rows(flat, backbone, source)


def _frame_rows(df: pd.DataFrame, backbone: str | None, source: str) -> list[dict[str, Any]]:
    if "agent_class" in df.columns and any(c.startswith("base_") for c in df.columns):
        return _aggregate_scenarios(df, backbone or "model", source)
    missing = [c for c in ("arm", "metric", "group", "value") if c not in df.columns]
    if missing:
        raise Table1Error(
            f"{source}: missing columns {missing}; expected arm, metric, group, value [, backbone]"
        )
    df = df.copy()
    if "backbone" not in df.columns or backbone is not None:
        df["backbone"] = backbone or "model"
    df["arm"] = df["arm"].fillna("").astype(str)
    df.loc[df["metric"] == "count", "arm"] = ""
    return df[_COLUMNS].to_dict("records")


def _load_path(path: Path, backbone: str | None) -> list[dict[str, Any]]:
    if not path.is_file():
        raise Table1Error(f"{path}: no such results file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            return _frame_rows(
                pd.read_csv(path, keep_default_na=False, na_values=["", "nan", "NaN"]), backbone, str(path)
            )
        if suffix == ".parquet":
            return _frame_rows(pd.read_parquet(path), backbone, str(path))
        if suffix != ".json":
            raise Table1Error(f"{path}: unsupported results format {suffix!r}; use .json, .csv or .parquet")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        if isinstance(exc, Table1Error):
            raise
        raise Table1Error(f"{path}: cannot read results ({type(exc).__name__}: {exc})") from exc
    if isinstance(data, list):
        return _frame_rows(pd.DataFrame(data), backbone, str(path))
    if not isinstance(data, dict):
        raise Table1Error(f"{path}: expected a JSON object or list of records but got {type(data).__name__}")
    return _mapping_rows(data, backbone, str(path), path.parent)


def _mapping_rows(
    data: Mapping[str, Any], backbone: str | None, source: str, base: Path
) -> list[dict[str, Any]]:
    if "backbones" in data and isinstance(data["backbones"], Mapping):
        data = data["backbones"]
    one_run = set(data) <= set(_ARMS) and all(isinstance(v, Mapping) for v in data.values())
    if one_run or any("/" in str(k) for k in data):  # metrics of one run (flat or by arm)
        return _flat_to_rows(data, backbone or "model", source)
    rows: list[dict[str, Any]] = []
    for name, value in data.items():
        if isinstance(value, Mapping):
            rows += _flat_to_rows(value, str(name), f"{source}[{name!r}]")
        elif isinstance(value, str | Path):
            p = Path(value)
            rows += _load_path(p if p.is_absolute() else base / p, str(name))
        else:
            raise Table1Error(
                f"{source}[{name!r}]: expected flat metrics or a path but got {type(value).__name__}"
            )
    return rows


def load_results(results: Any, backbone: str | None = None) -> pd.DataFrame:
    """Results in any schema form (path, ``name=path`` text, mapping, DataFrame, or a list of
    those) as a long frame ``backbone, arm, metric, group, value``."""
    if isinstance(results, pd.DataFrame):
        rows = _frame_rows(results, backbone, "DataFrame")
    elif isinstance(results, Mapping):
        rows = _mapping_rows(results, backbone, "results", Path.cwd())
    elif isinstance(results, str | Path):
        text = str(results)
        name, sep, rest = text.partition("=")
        if sep and not Path(text).exists():
            rows = _load_path(Path(rest), name)
        else:
            rows = _load_path(Path(text), backbone)
    elif isinstance(results, Sequence):
        frames = [load_results(r, backbone) for r in results]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=_COLUMNS)
    else:
        raise Table1Error(
            f"Expected results as a path, mapping or DataFrame but got {type(results).__name__}"
        )
    df = pd.DataFrame(rows, columns=_COLUMNS)
    df["value"] = pd.to_numeric(df["value"], errors="coerce")
    return df


def _status(change: float) -> str:
    if not math.isfinite(change):
        return ""
    if abs(change) < NEGLIGIBLE_PCT:
        return "negligible"
    return "improved" if change < 0 else "degraded"


def _with_balanced(long: pd.DataFrame) -> pd.DataFrame:
    """Add a ``balanced`` value where the results lack one: the mean over the classes
    with a finite value (the same definition :mod:`tracs_plugins.metrics` uses)."""
    from tracs_plugins.vocabulary import AGENT_CLASSES

    arms = long[long["arm"].isin(_ARMS)]
    have = set(map(tuple, arms.loc[arms["group"] == "balanced", ["backbone", "arm", "metric"]].to_numpy()))
    per_class = arms[arms["group"].isin(AGENT_CLASSES) & np.isfinite(arms["value"].astype(float))]
    extra = [
        {"backbone": b, "arm": a, "metric": m, "group": "balanced", "value": float(g["value"].mean())}
        for (b, a, m), g in per_class.groupby(["backbone", "arm", "metric"], sort=False)
        if (b, a, m) not in have
    ]
    return pd.concat([long, pd.DataFrame(extra, columns=_COLUMNS)], ignore_index=True) if extra else long


def table1_frame(
    results: Any, metrics: Sequence[str] = DEFAULT_METRICS, balanced: bool = True
) -> pd.DataFrame:
    """One row per (backbone, mode) with ``<m>_base, <m>_tracs, <m>_delta, <m>_change_pct, <m>_status``."""
    long = (
        results
        if isinstance(results, pd.DataFrame) and list(results.columns) == _COLUMNS
        else load_results(results)
    )
    long = long.drop_duplicates(["backbone", "arm", "metric", "group"], keep="last")
    available = sorted(set(long.loc[long["arm"].isin(_ARMS), "metric"]))
    unknown = [m for m in metrics if m not in available]
    if unknown:
        raise Table1Error(f"Expected metrics among {available} in the results but {unknown} are missing")
    groups = [g for g in ROW_GROUPS if balanced or g != "balanced"]
    index = _with_balanced(long).set_index(["backbone", "arm", "metric", "group"])["value"]
    out = []
    for backbone in dict.fromkeys(long["backbone"]):
        for group in groups:
            row: dict[str, Any] = {"backbone": backbone, "mode": group.capitalize()}
            row["n"] = index.get((backbone, "", "count", group), np.nan)
            for m in metrics:
                base = float(index.get((backbone, "base", m, group), np.nan))
                tracs = float(index.get((backbone, "tracs", m, group), np.nan))
                change = (
                    100.0 * (tracs - base) / base if base not in (0.0,) and math.isfinite(base) else math.nan
                )
                row.update(
                    {
                        f"{m}_base": base,
                        f"{m}_tracs": tracs,
                        f"{m}_delta": tracs - base,
                        f"{m}_change_pct": change,
                        f"{m}_status": _status(change),
                    }
                )
            out.append(row)
    return pd.DataFrame(out)


def write_table1(
    results: Any,
    out_dir: str | Path,
    metrics: Sequence[str] = DEFAULT_METRICS,
    balanced: bool = True,
    decimals: int = 4,
    stem: str = "table1",
    convention: str | Mapping[str, str] | None = None,
) -> dict[str, Path]:
    """Write ``<stem>.md``, ``<stem>.csv`` and ``<stem>.tex`` atomically; returns their paths.

    Args:
        results: any form :func:`load_results` takes (e.g. ``{"DeMo": metrics_dict}``).
        out_dir: folder for the three files (created).
        metrics: metric columns (default: the paper's; add :data:`POINT_METRICS` for k = 1).
        balanced: add the class-balanced row (mean over the classes present).
        decimals: digits of the metric values (the paper: 4).
        convention: the metric convention (``"av2"``/``"paper"``), or one per backbone: said in
            the Markdown legend, a LaTeX comment and a ``metric_convention`` CSV column.
    """
    df = table1_frame(results, metrics, balanced)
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
