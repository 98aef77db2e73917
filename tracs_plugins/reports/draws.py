"""Evidence over draws: Table 1's relative changes with intervals, inside each draw and across draws.

One draw of a few hundred test scenarios (about 80 per class) cannot separate a per-class
effect from the draw. Two intervals answer two questions:

* **inside a draw** (scenario noise): a paired bootstrap over the draw's test scenarios,
  stratified by focal class (class sizes fixed, so ``balanced`` stays the mean of five
  classes): Base and +TraCS of the same resampled scenarios, so the change's interval is
  that of the paired difference;
* **across draws** (everything: simulated data, backbone fit, trust fit): the mean of the
  draws' relative changes and its 95% Student-t interval over the N draws.

A change is a percentage, ``100 (tracs - base) / base`` of the group's mean metric, as in
Table 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.metrics.change import balanced_mean, relative_change_pct
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["DRAW_METRICS", "GROUPS", "combine_draws", "draw_changes", "draws_table", "plot_class_intervals",
           "plot_draws"]

#: Table 1's metrics that re-weighting can move (the k = 6 distances cannot).
DRAW_METRICS = ("bMinADE1", "bMinFDE1", "minADE1", "minFDE1", "MR1", "bMinADE6")
GROUPS = ("overall", "balanced", *AGENT_CLASSES)


def draw_changes(results: ScenarioResults, metrics: Sequence[str] = DRAW_METRICS, n_boot: int = 2000,
                 seed: int = 0, level: float = 0.95) -> dict[str, dict[str, dict[str, float]]]:
    """``{metric: {group: {change_pct, low, high, n}}}`` of one draw's per-scenario results.

    The bootstrap resamples each class's scenarios with replacement ``n_boot`` times (one
    index matrix per class, all metrics on the same resamples) and takes the percentile
    interval at ``level``.
    """
    names = np.asarray(results["agent_class"]).astype(str)
    rng = np.random.default_rng(seed)
    present = [c for c in AGENT_CLASSES if (names == c).any()]
    rows = {c: np.flatnonzero(names == c) for c in present}
    draws = {c: rng.integers(0, len(r), size=(n_boot, len(r))) for c, r in rows.items()}
    alpha = (1.0 - level) / 2
    out: dict[str, dict[str, dict[str, float]]] = {}
    available = set(results.metric_names)
    for metric in metrics:
        if metric not in available:
            continue
        base_all = np.asarray(results[f"base_{metric}"], dtype=np.float64)
        tracs_all = np.asarray(results[f"tracs_{metric}"], dtype=np.float64)
        point: dict[str, tuple[float, float]] = {}
        boot: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        sums_b, sums_t = np.zeros(n_boot), np.zeros(n_boot)
        for c, r in rows.items():
            b, t = base_all[r], tracs_all[r]
            point[c] = (float(b.mean()), float(t.mean()))
            rb, rt = b[draws[c]].mean(axis=1), t[draws[c]].mean(axis=1)
            boot[c] = (rb, rt)
            sums_b += rb * len(r)
            sums_t += rt * len(r)
        n = sum(len(r) for r in rows.values())
        point["overall"] = (float(base_all.mean()), float(tracs_all.mean()))
        boot["overall"] = (sums_b / n, sums_t / n)
        point["balanced"] = tuple(balanced_mean(point[c][i] for c in present) for i in (0, 1))
        boot["balanced"] = tuple(balanced_mean(boot[c][i] for c in present) for i in (0, 1))
        groups: dict[str, dict[str, float]] = {}
        for g in GROUPS:
            if g not in point:
                continue
            changes = relative_change_pct(*boot[g])
            groups[g] = {"change_pct": relative_change_pct(point[g][0], point[g][1]),
                         "low": float(np.nanquantile(changes, alpha)), "high": float(np.nanquantile(changes, 1 - alpha)),
                         "base": point[g][0], "tracs": point[g][1],
                         "n": float(n if g in ("overall", "balanced") else len(rows[g]))}
        out[metric] = groups
    return out


def combine_draws(per_draw: Sequence[Mapping[str, Mapping[str, Mapping[str, float]]]],
                  level: float = 0.95) -> dict[str, dict[str, dict[str, Any]]]:
    """``{metric: {group: {mean, low, high, n_draws, per_draw}}}``: mean change and its t interval over draws.

    With one draw the interval is NaN (no spread to estimate).
    """
    from scipy import stats

    out: dict[str, dict[str, dict[str, Any]]] = {}
    metrics = [m for m in per_draw[0] if all(m in d for d in per_draw)]
    for metric in metrics:
        out[metric] = {}
        for g in GROUPS:
            values = np.array([d[metric][g]["change_pct"] for d in per_draw if g in d[metric]], dtype=np.float64)
            values = values[np.isfinite(values)]
            if not len(values):
                continue
            mean = float(values.mean())
            if len(values) > 1:
                half = float(stats.t.ppf(0.5 + level / 2, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values)))
            else:
                half = math.nan
            out[metric][g] = {"mean": mean, "low": mean - half, "high": mean + half, "n_draws": len(values),
                              "per_draw": [dict(d[metric][g]) for d in per_draw if g in d[metric]]}
    return out


def _pct(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:+.1f}%"


def draws_table(combined: Mapping[str, Mapping[str, Mapping[str, Any]]], metrics: Sequence[str] = DRAW_METRICS,
                level: float = 0.95) -> str:
    """Markdown: per group and metric, the mean change over draws [its interval], and each draw's change."""
    metrics = [m for m in metrics if m in combined]
    n_draws = max((v["n_draws"] for m in metrics for v in combined[m].values()), default=0)
    lines = [f"Relative change of +TraCS vs Base over {n_draws} draws: mean [{int(level * 100)}% t interval over "
             f"draws]; below, each draw's change [{int(level * 100)}% paired bootstrap interval over its scenarios]",
             "", "| group | " + " | ".join(metrics) + " |", "|" + "---|" * (1 + len(metrics))]
    for g in GROUPS:
        if not any(g in combined[m] for m in metrics):
            continue
        cells = []
        for m in metrics:
            v = combined[m].get(g)
            cells.append("-" if v is None else f"{_pct(v['mean'])} [{_pct(v['low'])}, {_pct(v['high'])}]")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
        per = []
        for m in metrics:
            v = combined[m].get(g)
            per.append("" if v is None else "; ".join(
                f"{_pct(d['change_pct'])} [{_pct(d['low'])}, {_pct(d['high'])}]" for d in v["per_draw"]))
        lines.append("| ↳ per draw | " + " | ".join(per) + " |")
    return "\n".join(lines)


def plot_draws(combined: Mapping[str, Mapping[str, Mapping[str, Any]]], metric: str, path: str | Path) -> Path:
    """Per group: each draw's change with its bootstrap interval, and the mean over draws with its t interval."""
    from tracs_plugins.reports.figures import new_figure, save_png

    groups = [g for g in GROUPS if g in combined.get(metric, {})]
    fig, ax = new_figure(figsize=(8, 4))
    for x, g in enumerate(groups):
        v = combined[metric][g]
        k = len(v["per_draw"])
        offsets = np.linspace(-0.25, 0.1, k) if k > 1 else np.array([-0.1])
        for off, d in zip(offsets, v["per_draw"], strict=True):
            ax.errorbar(x + off, d["change_pct"], yerr=[[d["change_pct"] - d["low"]], [d["high"] - d["change_pct"]]],
                        fmt="o", ms=3, color="tab:gray", lw=0.8, capsize=2)
        if math.isfinite(v["low"]):
            ax.errorbar(x + 0.25, v["mean"], yerr=[[v["mean"] - v["low"]], [v["high"] - v["mean"]]], fmt="D",
                        ms=6, color="tab:blue", lw=1.6, capsize=4)
        else:
            ax.plot(x + 0.25, v["mean"], "D", ms=6, color="tab:blue")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(range(len(groups)), groups)
    ax.set_ylabel(f"{metric}: +TraCS vs Base (%)")
    ax.set_title(f"{metric}: each draw (grey, paired bootstrap 95%) and the mean over draws (blue, t 95%); "
                 "below 0 = better", fontsize=8)
    return save_png(fig, path)


def plot_class_intervals(changes: Mapping[str, Mapping[str, Mapping[str, Mapping[str, float]]]], metric: str,
                         path: str | Path) -> Path:
    """Per group, each run's (backbone's) change of ``metric`` with its paired bootstrap 95% interval.

    ``changes``: ``{run name: draw_changes(its results)}``.
    """
    from tracs_plugins.reports.figures import new_figure, save_png

    names = [n for n in changes if metric in changes[n]]
    groups = [g for g in GROUPS if any(g in changes[n][metric] for n in names)]
    fig, ax = new_figure(figsize=(8, 4))
    width = 0.6 / max(1, len(names))
    for j, name in enumerate(names):
        xs, ys, lo, hi = [], [], [], []
        for x, g in enumerate(groups):
            v = changes[name][metric].get(g)
            if v is None:
                continue
            xs.append(x - 0.3 + width * (j + 0.5))
            ys.append(v["change_pct"])
            lo.append(v["change_pct"] - v["low"])
            hi.append(v["high"] - v["change_pct"])
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=4, capsize=3, lw=1.2, label=name)
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(range(len(groups)), groups)
    ax.set_ylabel(f"{metric}: +TraCS vs Base (%)")
    ax.set_title(f"{metric} per class: change with its 95% paired bootstrap interval over the test scenarios "
                 "(below 0 = better)", fontsize=8)
    if len(names) > 1:
        ax.legend(fontsize=7)
    return save_png(fig, path)
