"""``ForecastMetrics``: AV2 metrics at several k, overall / per class / class-balanced.

The state is sums and counts per class (``dist_reduce_fx="sum"``), so the result is
exact under DDP and over any split into batches: no per-scenario lists are kept.
De-duplicating DistributedSampler padding is the caller's job; ``update`` takes a
``mask`` for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torchmetrics import Metric

from tracs_plugins.contracts import GroundTruth
from tracs_plugins.metrics.checks import OnUnnormalized
from tracs_plugins.metrics.functional import (
    METRIC_NAMES,
    MISS_THRESHOLD_M,
    MetricConvention,
    _check_inputs,
    _forecast_update,
    check_convention,
    metric_key,
)
from tracs_plugins.metrics.summary import _group_sums, _summary_compute, check_classes, class_indices
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["ForecastMetrics"]


class ForecastMetrics(Metric):
    """minADE, minFDE, MR, brier-minADE, brier-minFDE at each k in ``ks``.

    ``compute()`` returns scalars keyed ``"<metric><k>/<group>"``, metric one of
    ``minADE minFDE MR bMinADE bMinFDE``, group ``overall``, a class name or
    ``balanced`` (mean over the classes present; absent classes give NaN).

    Args:
        ks: the k values (AV2 reports 1 and 6); each needs ``K >= k`` modes.
        classes: classes reported and balanced over (names from ``AGENT_CLASSES``).
        miss_threshold: metres for MR.
        on_unnormalized: probability rows not summing to 1: ``"raise"`` or ``"renormalize"``.
        convention: ``"av2"`` (official, default) or ``"paper"`` (the TraCS authors' evaluation
            script: independent minima over the candidates, brier terms at the ADE-/FDE-best
            mode); kept in :attr:`convention` so every report can say which one it used.

    Example:
        >>> import torch
        >>> m = ForecastMetrics(ks=(1,))
        >>> traj = torch.zeros(2, 1, 4, 2)
        >>> m.update(traj, torch.ones(2, 1), torch.ones(2, 4, 2), torch.tensor([0, 4]))
        >>> round(float(m.compute()["minFDE1/pedestrian"]), 4)
        1.4142
    """

    higher_is_better = False
    is_differentiable = False
    full_state_update = False

    sums: torch.Tensor
    counts: torch.Tensor
    overall_sums: torch.Tensor
    overall_count: torch.Tensor

    def __init__(
        self,
        ks: Sequence[int] = (1, 6),
        classes: Sequence[str] = AGENT_CLASSES,
        miss_threshold: float = MISS_THRESHOLD_M,
        on_unnormalized: OnUnnormalized = "raise",
        convention: MetricConvention = "av2",
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.convention = check_convention(convention)
        ks = tuple(ks)
        if (
            not ks
            or any(not isinstance(k, int) or isinstance(k, bool) or k < 1 for k in ks)
            or len(set(ks)) != len(ks)
        ):
            raise ValueError(f"Expected `ks` to be distinct positive ints but got {list(ks)}")
        if on_unnormalized not in ("raise", "renormalize"):
            raise ValueError(
                f"Expected `on_unnormalized` to be one of ['raise', 'renormalize'] but got {on_unnormalized!r}"
            )
        if not miss_threshold > 0:
            raise ValueError(f"Expected `miss_threshold` to be positive but got {miss_threshold}")
        self.ks = ks
        self.classes = check_classes(classes)
        self.miss_threshold = float(miss_threshold)
        self.on_unnormalized = on_unnormalized
        m, c = len(ks) * len(METRIC_NAMES), len(self.classes)
        self.add_state("sums", torch.zeros(m, c, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("counts", torch.zeros(c, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("overall_sums", torch.zeros(m, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("overall_count", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    @property
    def keys(self) -> list[str]:
        """All keys ``compute()`` returns, in a fixed order."""
        groups = ["overall", *self.classes, "balanced"]
        return [metric_key(n, k, g) for k in self.ks for n in METRIC_NAMES for g in groups]

    def update(
        self,
        trajectories: torch.Tensor,
        probabilities: torch.Tensor,
        gt: torch.Tensor | GroundTruth,
        agent_class: torch.Tensor | Sequence[str],
        mask: torch.Tensor | None = None,
        gt_valid: torch.Tensor | None = None,
    ) -> None:
        """Add a batch: ``[B,K,T,2]``, ``[B,K]``, ``[B,T,2]`` (or a GroundTruth), ``[B]`` classes.

        ``mask`` ``[B]`` bool keeps only some scenarios (e.g. not yet seen ids under DDP);
        ``gt_valid`` ``[B,T]`` (taken from a GroundTruth when given one).
        """
        if isinstance(gt, GroundTruth):
            gt, gt_valid = gt.positions, gt.valid if gt_valid is None else gt_valid
        if mask is not None:
            keep = torch.as_tensor(mask, device=trajectories.device).bool().flatten()
            if keep.shape[0] != trajectories.shape[0]:
                raise ValueError(
                    f"Expected `mask` to have {trajectories.shape[0]} entries (batch size) but got {keep.shape[0]}"
                )
            trajectories, probabilities, gt = trajectories[keep], probabilities[keep], gt[keep]
            gt_valid = None if gt_valid is None else gt_valid[keep]
            if isinstance(agent_class, torch.Tensor):
                agent_class = agent_class.to(keep.device)[keep]
            else:
                agent_class = [a for a, kp in zip(agent_class, keep.tolist(), strict=True) if kp]
        cls = class_indices(agent_class, self.classes, self.sums.device)
        if cls.shape[0] != trajectories.shape[0]:
            raise ValueError(
                f"Expected `agent_class` to have {trajectories.shape[0]} entries (batch size) but got {cls.shape[0]}"
            )
        if trajectories.shape[0] == 0:
            return
        traj, prob, gt_t, valid = _check_inputs(
            trajectories, probabilities, gt, max(self.ks), gt_valid, self.on_unnormalized
        )
        per_k = _forecast_update(traj, prob, gt_t, valid, self.ks, self.miss_threshold, self.convention)[0]
        values = torch.cat(per_k, dim=-1).to(device=self.sums.device, dtype=torch.float64)
        sums, counts, overall_sums, overall_count = _group_sums(values, cls, len(self.classes))
        self.sums += sums
        self.counts += counts
        self.overall_sums += overall_sums
        self.overall_count += overall_count

    def compute(self) -> dict[str, torch.Tensor]:
        """Means per group (float64 scalars) for every key in :attr:`keys`."""
        names = [metric_key(n, k, "").rstrip("/") for k in self.ks for n in METRIC_NAMES]
        return _summary_compute(
            self.sums, self.counts, self.overall_sums, self.overall_count, names, self.classes
        )

    @property
    def num_scenarios(self) -> int:
        """How many scenarios have been accumulated (after masking)."""
        return int(self.overall_count.item())
