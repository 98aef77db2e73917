"""Fig. 3: TraCS as a tail-risk treatment (LOWESS of the relative change against the backbone-error percentile).

Per backbone and scenario: the relative change of bMinADE1, ``100 (tracs - base) / base``
(percent), against the scenario's backbone-error percentile, ``100 (rank - 0.5) / n`` of
its Base bMinADE1 (average ranks for ties). The curve is statsmodels' LOWESS (local
linear, ``it = 0``: no robustifying iterations, so it estimates the conditional *mean*
and keeps the tail), evaluated on a fixed percentile grid; the band is the 2.5-97.5 %
range of the same LOWESS over bootstrap resamples of the scenarios.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from tracs_plugins.reports.figures import new_figure, save_png
from tracs_plugins.reports.run_data import ReportRun
from tracs_plugins.reports.style import (
    BETTER,
    LINE_COLOURS,
    NEGLIGIBLE_PCT,
    UNCHANGED,
    WORSE,
    relative_change_pct,
)

__all__ = ["tail_risk_points", "tail_risk_curve", "plot_tail_risk_lowess"]

#: The percentile grid the curve and band are evaluated on.
GRID = np.linspace(0.0, 100.0, 101)


def tail_risk_points(run: ReportRun, metric: str = "bMinADE1") -> pd.DataFrame:
    """Per scenario: ``backbone, scenario_id, agent_class, base, tracs, change_pct, percentile, gate_fired``."""
    from scipy.stats import rankdata

    r = run.results
    if f"base_{metric}" not in r.columns:
        return pd.DataFrame(columns=["backbone", "scenario_id", "agent_class", "base", "tracs", "change_pct",
                                     "percentile", "gate_fired"])
    base = r[f"base_{metric}"].astype(np.float64)
    tracs = r[f"tracs_{metric}"].astype(np.float64)
    change = relative_change_pct(base, tracs)
    ok = np.isfinite(change)
    n = int(ok.sum())
    percentile = np.full(len(base), np.nan)
    percentile[ok] = 100.0 * (rankdata(base[ok], method="average") - 0.5) / max(n, 1)
    df = pd.DataFrame({
        "backbone": run.name, "scenario_id": r["scenario_id"].astype(str), "agent_class": r["agent_class"].astype(str),
        "base": base, "tracs": tracs, "change_pct": change, "percentile": percentile,
        "gate_fired": r["gate"].astype(np.float64) > 0,
    })
    return df[ok].reset_index(drop=True)


def _lowess(y: np.ndarray, x: np.ndarray, frac: float, grid: np.ndarray) -> np.ndarray:
    from statsmodels.nonparametric.smoothers_lowess import lowess

    return np.asarray(lowess(y, x, frac=frac, it=0, delta=0.0, xvals=grid), dtype=np.float64)


def tail_risk_curve(
    points: pd.DataFrame, frac: float = 0.3, n_boot: int = 200, seed: int = 0, grid: np.ndarray = GRID
) -> pd.DataFrame:
    """Per backbone and grid percentile: ``mean`` (LOWESS), ``band_lo``/``band_hi`` (bootstrap 95 %).

    Also ``frac``, ``n`` (scenarios) and ``gate_share`` (share with w > 0) per backbone.
    """
    rows = []
    for name, g in points.groupby("backbone", sort=False):
        x, y = g["percentile"].to_numpy(), g["change_pct"].to_numpy()
        if len(x) < 3:
            continue
        mean = _lowess(y, x, frac, grid)
        rng = np.random.default_rng(seed)
        boots = np.full((n_boot, len(grid)), np.nan)
        for b in range(n_boot):
            idx = rng.integers(0, len(x), len(x))
            if np.unique(x[idx]).size >= 3:
                with np.errstate(all="ignore"):
                    boots[b] = _lowess(y[idx], x[idx], frac, grid)
        with np.errstate(all="ignore"):
            lo, hi = np.nanpercentile(boots, [2.5, 97.5], axis=0) if np.isfinite(boots).any() else (mean, mean)
        rows.append(pd.DataFrame({
            "backbone": name, "percentile": grid, "mean": mean, "band_lo": lo, "band_hi": hi, "frac": frac,
            "n_boot": n_boot, "n": len(x), "gate_share": float(g["gate_fired"].mean()),
        }))
    cols = ["backbone", "percentile", "mean", "band_lo", "band_hi", "frac", "n_boot", "n", "gate_share"]
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=cols)


def plot_tail_risk_lowess(curve: pd.DataFrame, path: str | Path, metric: str = "bMinADE1") -> Path:
    """One panel per backbone: LOWESS mean, bootstrap band, green/red fill by the sign of the mean."""
    from matplotlib.patches import Patch

    names: Sequence[str] = list(dict.fromkeys(curve["backbone"])) or ["(no scenarios)"]
    fig, axes = new_figure(1, len(names), figsize=(4.6 * len(names), 3.8), squeeze=False, sharey=True)
    handles: dict[str, object] = {}
    for i, (ax, name) in enumerate(zip(axes[0], names, strict=True)):
        g = curve[curve["backbone"] == name]
        colour = LINE_COLOURS[i % len(LINE_COLOURS)]
        ax.axhspan(-NEGLIGIBLE_PCT, NEGLIGIBLE_PCT, color=UNCHANGED, alpha=0.35, lw=0)
        ax.axhline(0.0, color="black", lw=0.6)
        if len(g):
            x, m = g["percentile"].to_numpy(), g["mean"].to_numpy()
            ax.fill_between(x, 0.0, m, where=m <= -NEGLIGIBLE_PCT, color=BETTER, alpha=0.35, interpolate=True, lw=0)
            ax.fill_between(x, 0.0, m, where=m >= NEGLIGIBLE_PCT, color=WORSE, alpha=0.35, interpolate=True, lw=0)
            ax.fill_between(x, g["band_lo"], g["band_hi"], facecolor="none", edgecolor=colour, hatch="////",
                            lw=0, alpha=0.6)
            (line,) = ax.plot(x, m, color=colour, lw=2.0)
            handles[f"{name}: LOWESS mean (frac = {g['frac'].iloc[0]:g})"] = line
            handles[f"{name}: 95 % bootstrap band ({int(g['n_boot'].iloc[0])} resamples)"] = Patch(
                facecolor="none", edgecolor=colour, hatch="////")
            ax.set_title(f"{name}: n = {int(g['n'].iloc[0])}, gate fired in {g['gate_share'].iloc[0]:.1%}",
                         fontsize=10)
        else:
            ax.set_title(f"{name}: too few scenarios for LOWESS", fontsize=10)
        ax.set_xlim(0, 100)
        ax.set_xlabel(f"backbone-error percentile (Base {metric}) [%]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"relative change of {metric} [%]\n(lower is better)")
    handles["improvement (smoothed mean < 0)"] = Patch(color=BETTER, alpha=0.35)
    handles["regression (smoothed mean > 0)"] = Patch(color=WORSE, alpha=0.35)
    handles[f"unchanged (|change| < {NEGLIGIBLE_PCT} %)"] = Patch(color=UNCHANGED, alpha=0.35)
    fig.suptitle(f"Fig. 3 - TraCS as a tail-risk treatment: relative change of {metric} by backbone-error "
                 "percentile", fontsize=11)
    fig.legend(list(handles.values()), list(handles), loc="upper center", bbox_to_anchor=(0.5, 0.0),
               ncol=min(3, len(handles)), fontsize=8, frameon=False)
    return save_png(fig, path)
