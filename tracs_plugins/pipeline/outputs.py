"""Every file of one TraCS test run, written atomically into its output folder."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_write_text
from tracs_plugins.pipeline.results import ScenarioResults, write_metrics_files, write_submission
from tracs_plugins.reports.run_plots import write_plots
from tracs_plugins.reports.table1 import write_table1

__all__ = ["Predictions", "write_run_outputs"]

#: ``(scenario ids, track ids, trajectories [N, K, T, 2], fused probabilities [N, K])``.
Predictions = tuple[list[str], list[str], np.ndarray, np.ndarray]


def write_run_outputs(
    out_dir: str | Path,
    results: ScenarioResults,
    metrics: Mapping[str, float],
    info: Mapping[str, Any],
    backbone: str,
    plots: bool = True,
    predictions: Predictions | None = None,
) -> dict[str, list[Path]]:
    """Write the run's files; returns them by kind (``results``, ``metrics``, ``table1``, ``plots``, ...).

    ``results.parquet`` (per-scenario rows), ``metrics.json``/``metrics.csv``,
    ``table1.{md,csv,tex}`` (when there are metrics), ``run_info.json``, ``plots/*.png``
    and, given ``predictions``, ``submission.parquet`` in the AV2 challenge format.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {"results": [results.write_parquet(out_dir / "results.parquet")]}
    written["metrics"] = write_metrics_files(metrics, out_dir)
    atomic_write_text(out_dir / "run_info.json", json.dumps(dict(info), indent=2, sort_keys=True, default=str) + "\n")
    written["info"] = [out_dir / "run_info.json"]
    if results.metric_names:
        written["table1"] = list(write_table1({backbone: dict(metrics)}, out_dir,
                                              convention=info.get("metric_convention")).values())
    if plots:
        written["plots"] = write_plots(results, out_dir / "plots")
    if predictions is not None:
        sids, tids, traj, probs = predictions
        written["submission"] = [write_submission(out_dir / "submission.parquet", sids, tids, traj, probs)]
    return written
