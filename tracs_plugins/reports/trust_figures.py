"""Figs. 6-7 of a trust fit's folder (``tracs trust fit --out DIR``), drawn by :mod:`trust_plots`.

Fig. 6 (the paper's learning curves): training and validation BCE per epoch from the fit's
Lightning CSV log ``logs/fit/metrics.csv``, best epoch from ``summary.json``. Fig. 7 (the
gating-threshold sweep on the test split): ``sweep_test.csv`` with the validation-selected
theta from ``summary.json``. The data of each figure is written beside it as CSV.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pandas as pd

from tracs_plugins.reports.figures import save_csv
from tracs_plugins.reports.trust_plots import plot_learning_curves, plot_threshold_sweep

__all__ = ["read_curves", "trust_figures"]


def read_curves(metrics_csv: Path) -> list[dict[str, float]]:
    """Per-epoch ``epoch, train_loss, val_loss`` rows merged from Lightning's CSV log (rows without an epoch skipped)."""
    by_epoch: dict[int, dict[str, float]] = {}
    with open(metrics_csv, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            if not row.get("epoch"):
                continue
            e = int(float(row["epoch"]))
            entry = by_epoch.setdefault(e, {"epoch": float(e)})
            entry.update({k: float(row[k]) for k in ("train_loss", "val_loss") if row.get(k) not in (None, "")})
    return [by_epoch[e] for e in sorted(by_epoch)]


def trust_figures(trust_dir: Path, out: Path, name: str) -> list[dict[str, object]]:
    """Figs. 6 and 7 of one trust run as ``{"key", "title", "png", "csv", "caption"}`` entries (what exists)."""
    from tracs_plugins.trust.sweep import SweepResult

    summary_file = trust_dir / "summary.json"
    summary = json.loads(summary_file.read_text(encoding="utf-8")) if summary_file.is_file() else {}
    slug = "".join(c if c.isalnum() else "_" for c in name)
    made: list[dict[str, object]] = []
    log = trust_dir / "logs" / "fit" / "metrics.csv"
    if log.is_file() and "best_epoch" in summary:
        curves = read_curves(log)
        png = plot_learning_curves(curves, int(summary["best_epoch"]), out / f"fig6_learning_curves_{slug}.png",
                                   title=f"Fig. 6 - trust head learning curves ({name})")
        data = out / f"fig6_learning_curves_{slug}.csv"
        save_csv(pd.DataFrame(curves).assign(best_epoch=int(summary["best_epoch"])), data)
        made.append({"key": f"fig6_{slug}", "title": f"Fig. 6 - learning curves ({name})", "png": png, "csv": data,
                     "caption": "Training and validation BCE of the trust head per epoch; the dashed line marks "
                                "the best validation epoch, whose weights are restored."})
    sweep_csv = trust_dir / "sweep_test.csv"
    if sweep_csv.is_file() and "theta" in summary:
        rows = pd.read_csv(sweep_csv).to_dict("records")
        sweep = SweepResult(float("nan"), float("nan"), rows, float(summary["theta"]),
                            str(summary.get("policy", "binary")))
        png = plot_threshold_sweep(sweep, out / f"fig7_threshold_sweep_{slug}.png",
                                   f"Fig. 7 - gating-threshold sweep on the test split ({name})")
        data = out / f"fig7_threshold_sweep_{slug}.csv"
        save_csv(pd.DataFrame(rows).assign(selected_theta=float(summary["theta"])), data)
        made.append({"key": f"fig7_{slug}", "title": f"Fig. 7 - threshold sweep ({name})", "png": png, "csv": data,
                     "caption": "Change in overall and class-balanced bMinADE1 against the gate threshold theta "
                                "(both policies); the dashed line is the theta chosen on validation."})
    return made
