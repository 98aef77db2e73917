"""The report's colour rule (the relative change it colours is :mod:`tracs_plugins.metrics.change`'s).

Green is better, red is worse, grey is unchanged: a relative change whose magnitude is
below :data:`~tracs_plugins.reports.table1.NEGLIGIBLE_PCT` (0.05 %) is negligible, as
in the paper's Table 1. Every metric is lower-is-better, so a negative change is green.
"""

from __future__ import annotations

import numpy as np

from tracs_plugins.metrics.change import relative_change_pct
from tracs_plugins.reports.table1_format import NEGLIGIBLE_PCT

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
