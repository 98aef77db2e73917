"""The report's colour rule and the per-scenario relative change every figure plots.

Green is better, red is worse, grey is unchanged: a relative change whose magnitude is
below :data:`~tracs_plugins.reports.table1.NEGLIGIBLE_PCT` (0.05 %) is negligible, as
in the paper's Table 1. Every metric is lower-is-better, so a negative change is green.
"""

from __future__ import annotations

import numpy as np

from tracs_plugins.reports.table1 import NEGLIGIBLE_PCT

__all__ = ["BETTER", "WORSE", "UNCHANGED", "LINE_COLOURS", "NEGLIGIBLE_PCT", "change_colour", "relative_change_pct"]

BETTER = "tab:green"
WORSE = "tab:red"
UNCHANGED = "tab:grey"
#: One colour per backbone for lines (none of them green, red or grey, which carry the rule).
LINE_COLOURS: tuple[str, ...] = ("tab:blue", "tab:purple", "tab:orange", "tab:brown", "tab:cyan", "tab:pink")


def change_colour(change_pct: float) -> str:
    """Green for an improvement, red for a regression, grey for ``|change| < 0.05 %`` (or NaN)."""
    if not np.isfinite(change_pct) or abs(change_pct) < NEGLIGIBLE_PCT:
        return UNCHANGED
    return BETTER if change_pct < 0 else WORSE


def relative_change_pct(base: np.ndarray, tracs: np.ndarray) -> np.ndarray:
    """``100 (tracs - base) / base`` per scenario; NaN where the base value is 0 or not finite."""
    base = np.asarray(base, dtype=np.float64)
    tracs = np.asarray(tracs, dtype=np.float64)
    ok = np.isfinite(base) & np.isfinite(tracs) & (base != 0.0)
    out = np.full(base.shape, np.nan)
    out[ok] = 100.0 * (tracs[ok] - base[ok]) / base[ok]
    return out
