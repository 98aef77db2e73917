"""The demo's last stage: the test split's cached predictions re-scored with a second program.

Both programs see the same backbone forecasts and the same gate (fitted on the first
program's scores), so the table shows what the rules alone change (docs/demo.md).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tracs_plugins.files import atomic_write_text
from tracs_plugins.lightning.demo_config import DemoConfig, scoring_settings
from tracs_plugins.lightning.demo_report import compare_table
from tracs_plugins.lightning.demo_state import DemoState

__all__ = ["compare_metrics", "stage_compare"]


def compare_metrics(inputs: Any, w_gated: Any, convention: str) -> dict[str, dict[str, float]]:
    """Base, ungated (w = 1) and gated fusion metrics of one program's ``TrustInputs``."""
    import torch

    from tracs_plugins.metrics import ForecastMetrics
    from tracs_plugins.trust.sweep import fused_probabilities

    probs = {
        "base": inputs.p_backbone,
        "ungated": fused_probabilities(inputs.p_backbone, inputs.p_tracs, torch.ones_like(w_gated)),
        "gated": fused_probabilities(inputs.p_backbone, inputs.p_tracs, w_gated),
    }
    out = {}
    for arm, p in probs.items():
        metric = ForecastMetrics(convention=convention, on_unnormalized="renormalize")
        metric.update(inputs.trajectories.double(), p.double(), inputs.gt.double(), inputs.agent_class,
                      gt_valid=inputs.gt_valid)
        out[arm] = {k: float(v) for k, v in metric.compute().items()}
    return out


def stage_compare(cfg: DemoConfig, run_dir: Path, state: DemoState) -> dict[str, Any]:
    """The test split's cached predictions re-scored with ``cfg.compare.rules`` beside the test program."""
    from tracs_plugins.jobs.trust_runs import load_split
    from tracs_plugins.trust.gate import TrustGate
    from tracs_plugins.trust.sweep import apply_policy

    if not cfg.compare.enabled:
        return {"skipped": True}
    pred, root = state.done("predict"), state.done("data")["root"]
    gate = TrustGate.from_checkpoint(state.done("trust")["checkpoint"])
    programs = {"paper": list(cfg.test.callback.rules), cfg.compare.label: list(cfg.compare.rules)}
    results: dict[str, Any] = {"metric_convention": cfg.compare.metric_convention, "theta": gate.theta,
                               "labels": list(programs), "programs": programs, "metrics": {}, "gate_rate": {}}
    for label, rules in programs.items():
        inputs = load_split(pred["test_cache"], root, "test", None, cfg.trust, scoring=scoring_settings(cfg, rules))
        w_hat = gate.predict(inputs.features().float(), inputs.latents)
        w = apply_policy(w_hat, gate.theta, gate.policy).double()
        results["metrics"][label] = compare_metrics(inputs, w, cfg.compare.metric_convention)
        results["gate_rate"][label] = float((w > 0).double().mean())
    out = run_dir / "compare" / "compare.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(results, indent=2, sort_keys=True) + "\n")
    atomic_write_text(out.with_suffix(".md"), compare_table(results) + "\n")
    return {"output": str(out)}
