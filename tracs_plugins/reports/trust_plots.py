"""Trust-gate figures (paper Figs. 5-6 of appendix B): learning curves and the threshold sweep.

Both take plain data (rows / :class:`~tracs_plugins.trust.sweep.SweepResult`), draw
with matplotlib's Agg backend and save a PNG atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tracs_plugins.reports.figures import new_figure, save_png

__all__ = ["plot_learning_curves", "plot_threshold_sweep"]


def plot_learning_curves(
    curves: Sequence[dict[str, float]], best_epoch: int, path: str | Path, title: str = "Trust head"
) -> Path:
    """Train and validation BCE per epoch; a dashed line marks the restored best epoch."""
    fig, ax = new_figure(figsize=(6.0, 3.6))
    for key, label, style in (("train_loss", "training fold", "-"), ("val_loss", "internal validation fold", "-")):
        pts = [(r["epoch"], r[key]) for r in curves if key in r]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=label)
    ax.axvline(best_epoch, color="k", linestyle="--", linewidth=1, label=f"best epoch ({best_epoch})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("BCE loss [nats]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)
    return save_png(fig, path)


def plot_threshold_sweep(sweep: Any, path: str | Path, title: str = "Gating-threshold sweep",
                         theta: float | None = None) -> Path:
    """Change in overall and class-balanced bMinADE1 against theta, both policies.

    Negative (green region) is an improvement over the backbone; the vertical line
    marks ``theta`` (default: the sweep's selected one).
    """
    from matplotlib.patches import Patch

    fig, ax = new_figure(figsize=(6.4, 3.8))
    colours = {"overall": "tab:blue", "balanced": "tab:orange"}
    styles = {"binary": "-", "continuous": ":"}
    lo, hi = 0.0, 0.0
    for policy, style in styles.items():
        rows = sorted(sweep.table(policy), key=lambda r: r["theta"])
        if not rows:
            continue
        thetas = [r["theta"] for r in rows]
        for group, colour in colours.items():
            values = [r[f"delta_{group}"] for r in rows]
            lo, hi = min(lo, *values), max(hi, *values)
            ax.plot(thetas, values, style, color=colour, marker="o" if policy == "binary" else None,
                    markersize=3, label=f"{group} ({policy})")
    pad = 0.05 * (hi - lo or 1.0)
    ax.axhspan(lo - pad, 0.0, color="tab:green", alpha=0.08)
    ax.axhspan(0.0, hi + pad, color="tab:red", alpha=0.08)
    ax.axhline(0.0, color="k", linewidth=0.8)
    chosen = sweep.theta if theta is None else theta
    ax.axvline(chosen, color="k", linestyle="--", linewidth=1, label=f"selected theta = {chosen:.2f}")
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(r"gate threshold $\theta$")
    ax.set_ylabel(r"$\Delta$ bMinADE$_1$ [m] (lower is better)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(color="tab:green", alpha=0.2), Patch(color="tab:red", alpha=0.2)]
    labels += ["improvement over the backbone (< 0)", "regression (> 0)"]
    ax.legend(handles, labels, fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    return save_png(fig, path)
