"""CSV files of the trust fit and its evaluation (written atomically, fixed decimals)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from tracs_plugins.files import atomic_write_text
from tracs_plugins.trust.sweep import SweepResult

__all__ = ["write_csv", "write_sweep_csv"]


def write_csv(path: str | Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    """Atomically write ``rows`` (floats with 6 decimals) under a header of ``columns``."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for r in rows:
        writer.writerow([f"{r[c]:.6f}" if isinstance(r[c], float) else r[c] for c in columns])
    atomic_write_text(path, buffer.getvalue())


def write_sweep_csv(sweep: SweepResult, path: str | Path) -> None:
    """One row per (policy, theta) of a threshold sweep."""
    cols = ["policy", "theta", "overall", "balanced", "delta_overall", "delta_balanced", "gated_fraction"]
    write_csv(path, cols, sweep.rows)
