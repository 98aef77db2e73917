"""Every file of one TraCS test run, written atomically into its output folder."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_write_text, recorded_path
from tracs_plugins.pipeline.results import ScenarioResults, write_submission
from tracs_plugins.pipeline.run_result import RESULT_FILE, RunResult
from tracs_plugins.reports.run_plots import write_plots
from tracs_plugins.reports.table1 import DEFAULT_METRICS, write_table1

__all__ = ["Predictions", "RECORDED_PATHS", "write_metrics_csv", "write_run_outputs"]

#: the ``run_info.json`` entries that name files or folders: recorded relative to the output folder
#: (absolute where outside it; ``files.recorded_path``), so the run reads the same from anywhere
RECORDED_PATHS = ("data_root", "trust_checkpoint")

#: ``(scenario ids, track ids, trajectories [N, K, T, 2], fused probabilities [N, K])``.
Predictions = tuple[list[str], list[str], np.ndarray, np.ndarray]


def write_metrics_csv(result: RunResult, path: str | Path) -> Path:
    """The result as a long CSV (``backbone, arm, metric, group, value``; counts and gate rates with an empty arm)."""
    lines = ["backbone,arm,metric,group,value"]
    lines += [f"{r['backbone']},{r['arm']},{r['metric']},{r['group']},{r['value']!r}" for r in result.long_rows()]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)


def write_run_outputs(
    out_dir: str | Path,
    results: ScenarioResults,
    result: RunResult | None,
    info: Mapping[str, Any],
    plots: bool = True,
    predictions: Predictions | None = None,
) -> dict[str, list[Path]]:
    """Write the run's files; returns them by kind (``results``, ``result``, ``table1``, ``plots``, ...).

    ``results.parquet`` (per-scenario rows), ``result.json`` (the :class:`RunResult`) and
    ``metrics.csv`` (the same as a long table), ``table1.{md,csv,tex}`` where the split has metrics,
    ``run_info.json``, ``plots/*.png`` and, given ``predictions``, ``submission.parquet`` in the
    AV2 challenge format.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {"results": [results.write_parquet(out_dir / "results.parquet")]}
    info = {k: recorded_path(v, out_dir) if k in RECORDED_PATHS and v is not None else v for k, v in info.items()}
    atomic_write_text(out_dir / "run_info.json", json.dumps(info, indent=2, sort_keys=True, default=str) + "\n")
    written["info"] = [out_dir / "run_info.json"]
    if result is not None:
        written["result"] = [result.write(out_dir / RESULT_FILE), write_metrics_csv(result, out_dir / "metrics.csv")]
    if result is not None and result.metrics:
        columns = [m for m in DEFAULT_METRICS if m in result.metrics] or list(result.metrics)  # the paper's, if scored
        written["table1"] = list(write_table1(result, out_dir, columns).values())
    if plots:
        written["plots"] = write_plots(results, out_dir / "plots")
    if predictions is not None:
        sids, tids, traj, probs = predictions
        written["submission"] = [write_submission(out_dir / "submission.parquet", sids, tids, traj, probs)]
    return written
