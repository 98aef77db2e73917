"""Matplotlib set-up shared by every figure the project draws: Agg backend, atomic PNG (and data CSV) files."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from tracs_plugins.files import atomic_write_bytes, atomic_write_text

__all__ = ["new_figure", "save_csv", "save_png"]


def new_figure(*grid: int, **subplots: Any) -> tuple[Any, Any]:
    """``plt.subplots(*grid, **subplots)`` on the non-interactive Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(*grid, **subplots)


def save_png(fig: Any, path: str | Path, dpi: int = 150) -> Path:
    """Write ``fig`` as a PNG atomically (no half-written picture if the run is killed) and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


def save_csv(frame: Any, path: str | Path) -> Path:
    """Write a DataFrame (a figure's data) as CSV atomically, without the index."""
    atomic_write_text(path, frame.to_csv(index=False))
    return Path(path)
