"""Test-split evaluation of a fitted gate: Base, ungated fusion, gated fusion (both policies).

Metrics come from :class:`tracs_plugins.metrics.ForecastMetrics` (AV2 definitions, or the
``paper`` convention when the run config's callback uses it; overall, per class and
class-balanced). Results are written as JSON (everything),
CSV (one row per method x metric x group) and Markdown (the paper's Table 1 layout),
plus per-scenario rows for downstream plots (tail-risk, per-class KDEs).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.files import atomic_write_text
from tracs_plugins.metrics.change import relative_change_pct
from tracs_plugins.trust.config import DEFAULT_THRESHOLDS
from tracs_plugins.trust.csv_io import write_csv, write_sweep_csv
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.gate import TrustGate
from tracs_plugins.trust.inputs import TrustInputs
from tracs_plugins.trust.sweep import (
    SweepResult,
    apply_policy,
    bminade1,
    fused_probabilities,
    threshold_sweep,
)
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["METHODS", "TrustEvaluation", "evaluate_gate", "write_evaluation"]

log = logging.getLogger(__name__)

#: Reported methods, in table order: name -> label.
METHODS: dict[str, str] = {
    "base": "Base",
    "fusion_ungated": "Fusion (ungated, theta=0)",
    "gated_binary": "Gated fusion (binary)",
    "gated_continuous": "Gated fusion (continuous)",
}
GROUPS: tuple[str, ...] = ("overall", *AGENT_CLASSES, "balanced")
HEADLINE: tuple[str, ...] = ("bMinADE6", "bMinADE1", "bMinFDE1")


@dataclass
class TrustEvaluation:
    """Everything reported for one split.

    Attributes:
        theta, policy: the gate's operating point.
        metrics: method -> metric key (e.g. ``"bMinADE1/bus"``) -> value.
        sweep: the same theta sweep on this split (the paper's Fig. 6 is the test version).
        scenarios: per-scenario rows (id, class, w_hat, w per policy, bMinADE1 per method).
        counts: scenarios per class.
        convention: the metric convention of every number (``av2`` or ``paper``).
    """

    theta: float
    policy: str
    metrics: dict[str, dict[str, float]]
    sweep: SweepResult
    scenarios: list[dict[str, Any]]
    counts: dict[str, int]
    extra: dict[str, Any] = field(default_factory=dict)
    convention: str = "av2"

    def to_dict(self) -> dict[str, Any]:
        return {
            "theta": self.theta,
            "policy": self.policy,
            "counts": self.counts,
            "methods": METHODS,
            "metrics": self.metrics,
            "sweep": self.sweep.to_dict(),
            "metric_convention": self.convention,
            **self.extra,
        }


def _metrics(inputs: TrustInputs, probabilities: torch.Tensor, convention: str = "av2") -> dict[str, float]:
    from tracs_plugins.metrics import ForecastMetrics
    from tracs_plugins.metrics.functional import check_convention

    metric = ForecastMetrics(convention=check_convention(convention))
    metric.update(inputs.trajectories.float(), probabilities.float(), inputs.gt.float(), inputs.agent_class,
                  gt_valid=inputs.gt_valid)
    return {k: float(v) for k, v in metric.compute().items()}


def evaluate_gate(gate: TrustGate, inputs: TrustInputs, thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
                  convention: str = "av2") -> TrustEvaluation:
    """Apply ``gate`` (its own theta) to a split and measure every method (metrics under ``convention``)."""
    if gate.use_focal_origin != (inputs.origin is not None):
        raise TrustInputError(
            f"{inputs.source}: the gate was fitted with endpoint displacement "
            f"{'from the last observed position' if gate.use_focal_origin else 'without an origin'}, but these "
            f"inputs {'lack' if gate.use_focal_origin else 'carry'} focal origins; score both splits the same way"
        )
    w_hat = gate.predict(inputs.features().float(), inputs.latents)
    weights = {
        "base": torch.zeros_like(w_hat),
        "fusion_ungated": torch.ones_like(w_hat),
        "gated_binary": apply_policy(w_hat, gate.theta, "binary"),
        "gated_continuous": apply_policy(w_hat, gate.theta, "continuous"),
    }
    probs = {m: fused_probabilities(inputs.p_backbone, inputs.p_tracs, w) for m, w in weights.items()}
    probs["base"] = inputs.p_backbone  # exactly the backbone, not a w = 0 round trip
    metrics = {m: _metrics(inputs, p, convention) for m, p in probs.items()}
    per_scenario = {m: bminade1(inputs.trajectories, p, inputs.gt, inputs.gt_valid, convention)
                    for m, p in probs.items()}
    sweep = threshold_sweep(
        inputs.p_backbone, inputs.p_tracs, inputs.trajectories, inputs.gt, inputs.agent_class, w_hat,
        thresholds, gate.policy, str(gate.info.get("select_by", "overall")), inputs.gt_valid, convention,
    )
    rows = []
    for i, sid in enumerate(inputs.scenario_id):
        row: dict[str, Any] = {
            "scenario_id": sid,
            "agent_class": AGENT_CLASSES[int(inputs.agent_class[i])],
            "w_hat": float(w_hat[i]),
            "w_binary": float(weights["gated_binary"][i]),
            "w_continuous": float(weights["gated_continuous"][i]),
        }
        row.update({f"bMinADE1_{m}": float(v[i]) for m, v in per_scenario.items()})
        rows.append(row)
    counts = {c: int((inputs.agent_class == j).sum()) for j, c in enumerate(AGENT_CLASSES)}
    return TrustEvaluation(gate.theta, gate.policy, metrics, sweep, rows, counts, convention=convention)


def _json_safe(x: Any) -> Any:
    """NaN/inf -> None (strict JSON), recursively."""
    if isinstance(x, float):
        return x if x == x and abs(x) != float("inf") else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def _fmt_change(value: float, base: float) -> str:
    if base == 0 or value != value or base != base:
        return ""
    return f" ({relative_change_pct(base, value):+.2f}%)"


def _markdown(ev: TrustEvaluation, title: str) -> str:
    base = ev.metrics["base"]
    names = [n for n in HEADLINE if any(k.startswith(n + "/") for k in base)]
    others = sorted({k.split("/")[0] for k in base} - set(names))
    lines = [f"# {title}", "", f"theta = {ev.theta:.2f} (chosen on the internal validation fold), "
             f"scenarios per class: " + ", ".join(f"{c} {n}" for c, n in ev.counts.items()), ""]
    for metric in [*names, *others]:
        lines += [f"## {metric} (lower is better)" if not metric.startswith("MR") else f"## {metric}", ""]
        header = "| group | " + " | ".join(METHODS.values()) + " |"
        lines += [header, "|" + "---|" * (len(METHODS) + 1)]
        for group in GROUPS:
            key = f"{metric}/{group}"
            if key not in base:
                continue
            cells = []
            for m in METHODS:
                v = ev.metrics[m].get(key, float("nan"))
                cells.append(f"{v:.4f}" + ("" if m == "base" else _fmt_change(v, base[key])))
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_evaluation(ev: TrustEvaluation, out_dir: str | Path, stem: str = "test", title: str = "Trust gate on the test split") -> list[Path]:
    """Write ``<stem>_results.{json,csv,md}``, ``<stem>_scenarios.csv`` and ``sweep_<stem>.csv``."""
    out_dir = Path(out_dir)
    paths = [out_dir / f"{stem}_results.json", out_dir / f"{stem}_results.csv", out_dir / f"{stem}_results.md",
             out_dir / f"{stem}_scenarios.csv", out_dir / f"sweep_{stem}.csv"]
    atomic_write_text(paths[0], json.dumps(_json_safe(ev.to_dict()), indent=2, sort_keys=True, allow_nan=False))
    base = ev.metrics["base"]
    rows = []
    for m in METHODS:
        for key, v in sorted(ev.metrics[m].items()):
            metric, _, group = key.partition("/")
            rel = (v - base[key]) / abs(base[key]) if base.get(key) else float("nan")
            rows.append({"method": m, "metric": metric, "group": group or "overall", "value": v,
                         "relative_change": rel})
    write_csv(paths[1], ["method", "metric", "group", "value", "relative_change"], rows)
    atomic_write_text(paths[2], _markdown(ev, title))
    write_csv(paths[3], list(ev.scenarios[0]) if ev.scenarios else ["scenario_id"], ev.scenarios)
    write_sweep_csv(ev.sweep, paths[4])
    return paths
