"""The two numbers every table and figure derives from a Base / +TraCS pair, defined once.

*Relative change* is ``100 (tracs - base) / base`` percent (every metric here is
lower-is-better, so negative is an improvement); it is NaN where the base value is 0 or
either value is not finite. *Balanced* is the mean over the classes with a value (a class
without scenarios is NaN and left out); NaN when no class has one. The metric classes'
own balanced mean (:mod:`tracs_plugins.metrics.summary`) is the same definition on sums.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["balanced_mean", "relative_change_pct"]


def relative_change_pct(base: Any, tracs: Any) -> Any:
    """``100 (tracs - base) / base``; a float for scalars, an array for arrays (NaN where undefined)."""
    b = np.asarray(base, dtype=np.float64)
    t = np.asarray(tracs, dtype=np.float64)
    b, t = np.broadcast_arrays(b, t)
    ok = np.isfinite(b) & np.isfinite(t) & (b != 0.0)
    out = np.full(b.shape, np.nan)
    out[ok] = 100.0 * (t[ok] - b[ok]) / b[ok]
    return float(out) if out.ndim == 0 else out


def balanced_mean(per_class: Iterable[Any]) -> Any:
    """Mean over the classes with a finite value; NaN where none has one.

    Each class gives a number or an array (e.g. bootstrap replicates); arrays are averaged
    element-wise, so the result has their shape (a float for numbers).
    """
    stacked = np.asarray([np.asarray(v, dtype=np.float64) for v in per_class], dtype=np.float64)
    if stacked.size == 0:
        return float("nan")
    finite = np.isfinite(stacked)
    count = finite.sum(axis=0)
    total = np.where(finite, stacked, 0.0).sum(axis=0)
    out = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return float(out) if np.ndim(out) == 0 else out
