"""A backbone's training curve from its Lightning CSV log: losses per step, validation per epoch.

Reads the ``metrics.csv`` of a Lightning ``CSVLogger`` (both ``pytorch_lightning``, which
QCNet's own training uses, and ``lightning``): training losses are the columns with
``loss`` in their name logged per step (``train_*_step``, ``train/...``), the validation
metrics the minADE / minFDE columns logged once per epoch (``val_minFDE``,
``val/minFDE6/overall``, ...). Nothing is assumed about a particular backbone's names.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tracs_plugins.errors import TracsError
from tracs_plugins.reports.figures import new_figure, save_png

__all__ = ["TrainingLogError", "curve_columns", "plot_training_curve"]


class TrainingLogError(TracsError, ValueError):
    """A training log without the columns a curve needs; the message names the file."""


def curve_columns(frame: pd.DataFrame) -> tuple[list[str], list[str]]:
    """``(training loss columns, validation metric columns)`` of a CSV log."""
    train = [c for c in frame.columns if "loss" in c and c.startswith("train") and not c.endswith("_epoch")]
    val = [c for c in frame.columns if c.startswith("val") and ("minFDE" in c or "minADE" in c)
           and not c.endswith("/balanced") and "AHE" not in c and "FHE" not in c]
    return train, val


def plot_training_curve(metrics_csv: str | Path, png: str | Path, title: str = "Training curve") -> Path:
    """Two panels: training losses against the step, validation minADE / minFDE against the epoch."""
    path = Path(metrics_csv)
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise TrainingLogError(f"{path}: not a readable training log ({exc})") from exc
    train, val = curve_columns(frame)
    if not train and not val:
        raise TrainingLogError(f"{path}: no training loss (train*loss*) or validation minADE/minFDE (val*) column")
    fig, (left, right) = new_figure(1, 2, figsize=(11, 4))
    for column in train:
        rows = frame[["step", column]].dropna()
        left.plot(rows["step"], rows[column], lw=0.8, label=column)
    left.set(xlabel="step", ylabel="training loss", title="training losses (per logged step)")
    for column in val:
        rows = frame[["epoch", column]].dropna()
        right.plot(rows["epoch"] + 1, rows[column], marker="o", label=column)
    right.set(xlabel="epoch", ylabel="metres", title="validation (after each epoch)")
    from matplotlib.ticker import MaxNLocator

    right.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in (left, right):
        if ax.lines:
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title, y=1.03)
    return save_png(fig, png)
