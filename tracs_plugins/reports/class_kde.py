"""Fig. 5: per mode of mobility, KDEs of the per-scenario relative change of bMinADE1 where the gate fired.

Inputs per (backbone, class): the scenarios with ``w_gate > 0`` and their relative change
``100 (tracs - base) / base`` (percent). The density is scipy's ``gaussian_kde`` (Scott's
bandwidth) on a grid spanning the data plus three bandwidths; the improvement mass is the
KDE's integral below ``-0.05 %``, the regression mass above ``+0.05 %``, the rest unchanged.
A class with fewer than two gated scenarios, or no spread, gets no KDE (its values are drawn
as a rug and listed in the data file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from tracs_plugins.reports.figures import new_figure, save_png
from tracs_plugins.reports.run_data import ReportRun
from tracs_plugins.reports.style import (
    BETTER,
    NEGLIGIBLE_PCT,
    UNCHANGED,
    WORSE,
    change_colour,
    relative_change_pct,
)
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["gated_changes", "class_kde", "plot_class_kde"]

GRID_POINTS = 256


def gated_changes(run: ReportRun, metric: str = "bMinADE1") -> pd.DataFrame:
    """``backbone, scenario_id, agent_class, change_pct`` of the scenarios where the gate fired."""
    r = run.results
    cols = ["backbone", "scenario_id", "agent_class", "change_pct"]
    if f"base_{metric}" not in r.columns:
        return pd.DataFrame(columns=cols)
    change = relative_change_pct(r[f"base_{metric}"], r[f"tracs_{metric}"])
    keep = (r["gate"].astype(np.float64) > 0) & np.isfinite(change)
    return pd.DataFrame({"backbone": run.name, "scenario_id": r["scenario_id"].astype(str)[keep],
                         "agent_class": r["agent_class"].astype(str)[keep], "change_pct": change[keep]})[cols]


def class_kde(inputs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(density rows ``backbone, agent_class, x, density``; summary per panel with n, median and masses)."""
    from scipy.stats import gaussian_kde

    dens, summary = [], []
    for (name, cls), g in inputs.groupby(["backbone", "agent_class"], sort=False):
        x = g["change_pct"].to_numpy(dtype=np.float64)
        row = {"backbone": name, "agent_class": cls, "n": len(x), "median_pct": float(np.median(x)),
               "kde": False, "improved_mass": np.nan, "regressed_mass": np.nan, "unchanged_mass": np.nan}
        if len(x) >= 2 and np.ptp(x) > 0:
            kde = gaussian_kde(x)
            bw = float(np.sqrt(kde.covariance[0, 0]))
            grid = np.linspace(x.min() - 3 * bw, x.max() + 3 * bw, GRID_POINTS)
            dens.append(pd.DataFrame({"backbone": name, "agent_class": cls, "x": grid, "density": kde(grid)}))
            improved = kde.integrate_box_1d(-np.inf, -NEGLIGIBLE_PCT)
            regressed = kde.integrate_box_1d(NEGLIGIBLE_PCT, np.inf)
            row.update(kde=True, bandwidth=bw, improved_mass=improved, regressed_mass=regressed,
                       unchanged_mass=1.0 - improved - regressed)
        summary.append(row)
    density = pd.concat(dens, ignore_index=True) if dens else pd.DataFrame(
        columns=["backbone", "agent_class", "x", "density"])
    cols = ["backbone", "agent_class", "n", "median_pct", "kde", "bandwidth", "improved_mass", "regressed_mass",
            "unchanged_mass"]
    return density, pd.DataFrame(summary, columns=cols)


def plot_class_kde(inputs: pd.DataFrame, density: pd.DataFrame, summary: pd.DataFrame, path: str | Path,
                   names: list[str], metric: str = "bMinADE1") -> Path:
    """Rows: backbones; columns: classes with gated scenarios; shaded improvement / regression mass."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    classes = [c for c in AGENT_CLASSES if c in set(inputs["agent_class"])] or ["(none)"]
    names = names or ["(no run)"]
    fig, axes = new_figure(len(names), len(classes), figsize=(3.4 * len(classes), 3.4 * len(names)),
                           squeeze=False)
    for i, name in enumerate(names):
        for j, cls in enumerate(classes):
            ax = axes[i][j]
            x = inputs.loc[(inputs["backbone"] == name) & (inputs["agent_class"] == cls), "change_pct"].to_numpy()
            d = density[(density["backbone"] == name) & (density["agent_class"] == cls)]
            s = summary[(summary["backbone"] == name) & (summary["agent_class"] == cls)]
            ax.set_title(f"{name} - {cls} (n = {len(x)})", fontsize=9)
            ax.set_xlabel(f"relative change of {metric} [%]", fontsize=8)
            ax.set_ylabel("density [1/%]", fontsize=8)
            handles = []
            if len(d):
                gx, gy = d["x"].to_numpy(), d["density"].to_numpy()
                r = s.iloc[0]
                ax.fill_between(gx, 0, gy, where=gx <= -NEGLIGIBLE_PCT, color=BETTER, alpha=0.4, lw=0)
                ax.fill_between(gx, 0, gy, where=gx >= NEGLIGIBLE_PCT, color=WORSE, alpha=0.4, lw=0)
                ax.fill_between(gx, 0, gy, where=np.abs(gx) <= NEGLIGIBLE_PCT, color=UNCHANGED, alpha=0.6, lw=0)
                ax.plot(gx, gy, color="black", lw=1.2)
                handles += [Line2D([], [], color="black", lw=1.2, label="KDE (Scott bandwidth)"),
                            Patch(color=BETTER, alpha=0.4, label=f"improved mass {r['improved_mass']:.0%}"),
                            Patch(color=WORSE, alpha=0.4, label=f"regressed mass {r['regressed_mass']:.0%}"),
                            Patch(color=UNCHANGED, alpha=0.6,
                                  label=f"unchanged (|Δ| < {NEGLIGIBLE_PCT} %) {r['unchanged_mass']:.0%}")]
            elif len(x):
                handles.append(Line2D([], [], color="none", label="no KDE: < 2 values or no spread"))
            else:
                handles.append(Line2D([], [], color="none", label="gate never fired"))
            if len(x):
                ax.scatter(x, np.zeros_like(x), marker="|", s=80, c=[change_colour(v) for v in x], zorder=3)
                med = float(np.median(x))
                ax.axvline(med, color="black", ls="--", lw=0.9)
                handles.append(Line2D([], [], color="black", ls="--", lw=0.9, label=f"median {med:+.2f} %"))
                handles.append(Line2D([], [], color="black", marker="|", ls="none", label="scenarios (rug)"))
            ax.axvline(0.0, color=UNCHANGED, lw=0.8)
            ax.tick_params(labelsize=7)
            ax.legend(handles=handles, fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.28),
                      frameon=False, ncol=1)
    fig.suptitle(f"Fig. 5 - relative change of {metric} per mode of mobility where the gate fired (w_gate = 1)",
                 fontsize=11)
    fig.tight_layout()
    return save_png(fig, path)
