"""Pictures of one TraCS test run, from its per-scenario rows (matplotlib, Agg, PNG).

- ``delta_by_class.png``: per-scenario change of bMinADE1 (+TraCS minus Base) per focal
  class, over the scenarios where the gate fired (w > 0), as in the paper's Fig. 5
  (histograms here; the KDE version belongs to the reports).
- ``tail_risk.png``: mean change of bMinADE1 per backbone-error percentile bin (Fig. 3's
  view: TraCS as a tail-risk treatment).

Both follow the report's colour rule (green better, red worse, grey unchanged at
``|change| < 0.05 %``) and have a title and a legend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.reports.figures import new_figure, save_png
from tracs_plugins.reports.style import (
    BETTER,
    NEGLIGIBLE_PCT,
    UNCHANGED,
    WORSE,
    change_colour,
    relative_change_pct,
)
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["plot_delta_by_class", "plot_tail_risk", "write_plots"]

_METRIC = "bMinADE1"


def plot_delta_by_class(results: ScenarioResults, path: Path, metric: str = _METRIC) -> Path | None:
    """Histogram of the per-scenario change per class where the gate fired; None without metrics.

    Bars are stacked by the colour rule of the per-scenario relative change: green better,
    red worse, grey unchanged (``|change| < 0.05 %``).
    """
    from matplotlib.patches import Patch

    if f"base_{metric}" not in results.columns:
        return None
    base = results[f"base_{metric}"].astype(np.float64)
    delta = results[f"tracs_{metric}"].astype(np.float64) - base
    change = relative_change_pct(base, base + delta)
    fired = results["gate"].astype(np.float64) > 0
    cls = results["agent_class"].astype(str)
    classes = [c for c in AGENT_CLASSES if bool((cls == c).any())]
    fig, axes = new_figure(1, max(1, len(classes)), figsize=(3.8 * max(1, len(classes)), 3.4), squeeze=False)
    for ax, c in zip(axes[0], classes, strict=False):
        sel = (cls == c) & fired
        d, rel = delta[sel], change[sel]
        if d.size:
            lim = max(float(np.abs(d).max()), 1e-3)
            bins = np.linspace(-lim, lim, 31)
            flat = ~(np.abs(rel) >= NEGLIGIBLE_PCT)  # NaN (base 0) counts as unchanged
            ax.hist([d[(d < 0) & ~flat], d[flat], d[(d > 0) & ~flat]], bins=bins, stacked=True,
                    color=[BETTER, UNCHANGED, WORSE], alpha=0.85)
        ax.axvline(0.0, color="black", lw=0.8)
        ax.set_title(f"{c} (n={d.size})", fontsize=9)
        ax.set_xlabel(f"Δ {metric} [m] (+TraCS - Base)", fontsize=9)
    axes[0][0].set_ylabel("scenarios where the gate fired")
    handles = [Patch(color=BETTER, alpha=0.85, label="better (Δ < 0)"),
               Patch(color=UNCHANGED, alpha=0.85, label=f"unchanged (|change| < {NEGLIGIBLE_PCT} %)"),
               Patch(color=WORSE, alpha=0.85, label="worse (Δ > 0)")]
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.92))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"Per-scenario change of {metric} per class where the gate fired (w > 0)", fontsize=10)
    return save_png(fig, path, dpi=120)


def plot_tail_risk(results: ScenarioResults, path: Path, metric: str = _METRIC, bins: int = 10) -> Path | None:
    """Mean change per percentile bin of the backbone's own error; None without metrics.

    A bar is grey when the bin's mean change is below 0.05 % of its mean Base value.
    """
    from matplotlib.patches import Patch

    if f"base_{metric}" not in results.columns or len(results) < 2:
        return None
    base = results[f"base_{metric}"].astype(np.float64)
    delta = results[f"tracs_{metric}"].astype(np.float64) - base
    rank = np.argsort(np.argsort(base, kind="stable"), kind="stable")
    percentile = 100.0 * (rank + 0.5) / len(base)
    edges = np.linspace(0.0, 100.0, bins + 1)
    which = np.clip(np.digitize(percentile, edges) - 1, 0, bins - 1)
    counts = np.bincount(which, minlength=bins)
    means = np.bincount(which, weights=delta, minlength=bins) / np.maximum(counts, 1)
    base_means = np.bincount(which, weights=base, minlength=bins) / np.maximum(counts, 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig, ax = new_figure(figsize=(5.4, 3.4))
    colours = [change_colour(c) for c in relative_change_pct(base_means, base_means + means)]
    ax.bar(centres, means, width=100.0 / bins * 0.9, color=colours)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel(f"backbone-error percentile (Base {metric}) [%]")
    ax.set_ylabel(f"mean Δ {metric} [m] (+TraCS - Base)")
    ax.set_title(f"Mean change of {metric} per backbone-error percentile bin", fontsize=10)
    ax.legend(handles=[Patch(color=BETTER, label="better"), Patch(color=WORSE, label="worse"),
                       Patch(color=UNCHANGED, label=f"unchanged (|change| < {NEGLIGIBLE_PCT} %)")],
              fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3, frameon=False)
    return save_png(fig, path, dpi=120)


def write_plots(results: ScenarioResults, out_dir: Path) -> list[Path]:
    """All pictures that the rows allow (none on splits without ground truth)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    made = [plot_delta_by_class(results, out_dir / "delta_by_class.png"), plot_tail_risk(results, out_dir / "tail_risk.png")]
    return [p for p in made if p is not None]
