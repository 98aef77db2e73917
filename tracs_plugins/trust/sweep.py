"""Gate policies and the threshold sweep (appendix B.6).

Binary policy: ``w = 1[w_hat >= theta]``; continuous policy: ``w = w_hat * 1[w_hat >= theta]``.
The sweep evaluates bMinADE1 (overall and class-balanced) of the fused distribution for
every theta and both policies, using the project's metrics
(:func:`tracs_plugins.metrics.forecast_metrics`, AV2's definitions or the ``paper``
convention, as the callback that applies the gate) and fusion (:func:`tracs_plugins.scoring.fuse`).
theta is chosen by minimising bMinADE1 (lower is better); ties go to the smallest theta.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from tracs_plugins.trust.config import DEFAULT_THRESHOLDS, POLICIES, SELECT_BY
from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["apply_policy", "fused_probabilities", "class_balanced", "bminade1", "SweepResult", "threshold_sweep"]


def apply_policy(w_hat: torch.Tensor, theta: float, policy: str = "binary") -> torch.Tensor:
    """Per-scenario fusion weight ``w[B]`` from trust scores and a threshold."""
    if policy not in POLICIES:
        raise ValueError(f"Expected `policy` to be one of {list(POLICIES)} but got {policy!r}")
    on = (w_hat >= theta).to(w_hat.dtype)
    return on if policy == "binary" else w_hat * on


def fused_probabilities(p_backbone: torch.Tensor, p_tracs: torch.Tensor, w: torch.Tensor | float) -> torch.Tensor:
    """Eq. 4 with a per-scenario weight (``w = 0`` returns the backbone's distribution)."""
    from tracs_plugins.scoring import fuse

    if not isinstance(w, torch.Tensor):
        w = torch.full((p_backbone.shape[0],), float(w), dtype=p_backbone.dtype)
    return fuse(p_backbone, p_tracs, w.to(p_backbone))


def class_balanced(values: torch.Tensor, agent_class: torch.Tensor) -> float:
    """Mean over the classes present of each class's mean (each stratum weighs the same)."""
    means = [values[agent_class == c].mean() for c in range(len(AGENT_CLASSES)) if bool((agent_class == c).any())]
    return float(torch.stack(means).mean()) if means else float("nan")


def bminade1(
    trajectories: torch.Tensor,
    probabilities: torch.Tensor,
    gt: torch.Tensor,
    gt_valid: torch.Tensor | None = None,
    convention: str = "av2",
) -> torch.Tensor:
    """Per-scenario brier-minADE at k = 1 ``[B]`` (the project's definition under ``convention``)."""
    from tracs_plugins.metrics import forecast_metrics
    from tracs_plugins.metrics.functional import check_convention

    return forecast_metrics(trajectories, probabilities, gt, 1, gt_valid=gt_valid,
                            convention=check_convention(convention))["brier_minADE"]


@dataclass
class SweepResult:
    """The sweep table and the chosen operating point.

    Attributes:
        base_overall, base_balanced: bMinADE1 of the backbone alone.
        rows: one dict per (policy, theta): ``policy, theta, overall, balanced,
            delta_overall, delta_balanced, gated_fraction``.
        theta: the selected threshold (for ``policy`` and ``select_by``).
    """

    base_overall: float
    base_balanced: float
    rows: list[dict[str, Any]] = field(default_factory=list)
    theta: float = 0.0
    policy: str = "binary"
    select_by: str = "overall"

    def table(self, policy: str) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["policy"] == policy]

    def best(self, policy: str, select_by: str) -> dict[str, Any]:
        """The row minimising bMinADE1 (first, i.e. smallest theta, on ties)."""
        rows = self.table(policy)
        return min(rows, key=lambda r: (r[select_by], r["theta"]))

    def to_dict(self) -> dict[str, Any]:
        return {
            "base_overall": self.base_overall,
            "base_balanced": self.base_balanced,
            "theta": self.theta,
            "policy": self.policy,
            "select_by": self.select_by,
            "rows": self.rows,
        }


def threshold_sweep(
    p_backbone: torch.Tensor,
    p_tracs: torch.Tensor,
    trajectories: torch.Tensor,
    gt: torch.Tensor,
    agent_class: torch.Tensor,
    w_hat: torch.Tensor,
    thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
    policy: str = "binary",
    select_by: str = "overall",
    gt_valid: torch.Tensor | None = None,
    convention: str = "av2",
) -> SweepResult:
    """Sweep theta for both policies; pick theta for ``policy`` by ``select_by`` bMinADE1 (under ``convention``)."""
    if select_by not in SELECT_BY:
        raise ValueError(f"Expected `select_by` to be one of {list(SELECT_BY)} but got {select_by!r}")
    b = p_backbone.shape[0]
    if w_hat.shape != (b,) or agent_class.shape[0] != b:
        raise TrustInputError(
            f"Expected `w_hat` [{b}] and `agent_class` [{b}] but got {list(w_hat.shape)} and {list(agent_class.shape)}"
        )
    agent_class = agent_class.long()
    base = bminade1(trajectories, p_backbone, gt, gt_valid, convention)
    result = SweepResult(float(base.mean()), class_balanced(base, agent_class), policy=policy, select_by=select_by)
    for pol in POLICIES:
        for theta in thresholds:
            w = apply_policy(w_hat, theta, pol)
            values = bminade1(trajectories, fused_probabilities(p_backbone, p_tracs, w), gt, gt_valid, convention)
            overall, balanced = float(values.mean()), class_balanced(values, agent_class)
            result.rows.append(
                {
                    "policy": pol,
                    "theta": float(theta),
                    "overall": overall,
                    "balanced": balanced,
                    "delta_overall": overall - result.base_overall,
                    "delta_balanced": balanced - result.base_balanced,
                    "gated_fraction": float((w > 0).float().mean()),
                }
            )
    result.theta = float(result.best(policy, select_by)["theta"])
    return result
