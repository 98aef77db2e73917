"""Grouping of per-scenario values: overall, per class and class-balanced means.

Shared by :func:`class_summary` (functional) and :class:`ForecastMetrics` (sums and counts),
so both use one definition of "balanced": the mean over the classes present.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from tracs_plugins.metrics.checks import as_tensor
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["check_classes", "class_indices", "class_summary"]


def class_indices(agent_class: Any, classes: Sequence[str], device: torch.device) -> torch.Tensor:
    """Position of each scenario's class in ``classes`` ``[B]`` (-1 where not among them).

    ``agent_class`` holds indices into :data:`AGENT_CLASSES` (the Forecast contract; -1
    for other AV2 types) or class names.
    """
    lookup = torch.full((len(AGENT_CLASSES),), -1, dtype=torch.long)
    for j, name in enumerate(classes):
        lookup[AGENT_CLASSES.index(name)] = j
    if isinstance(agent_class, torch.Tensor):
        idx = agent_class.detach().to("cpu").long().flatten()
        if bool(((idx < -1) | (idx >= len(AGENT_CLASSES))).any()):
            raise ValueError(
                f"Expected `agent_class` to index {list(AGENT_CLASSES)} (or -1) but got values "
                f"{sorted(set(idx.tolist()))}"
            )
    else:
        names = list(agent_class)
        unknown = sorted({str(n) for n in names if n not in AGENT_CLASSES})
        if unknown:
            raise ValueError(f"Expected `agent_class` names in {list(AGENT_CLASSES)} but got {unknown}")
        idx = torch.tensor([AGENT_CLASSES.index(n) for n in names], dtype=torch.long)
    out = torch.where(idx >= 0, lookup[idx.clamp(min=0)], torch.full_like(idx, -1))
    return out.to(device)


def check_classes(classes: Sequence[str]) -> tuple[str, ...]:
    """``classes`` as a tuple of known, distinct class names (raises otherwise)."""
    classes = tuple(classes)
    unknown = [c for c in classes if c not in AGENT_CLASSES]
    if unknown or len(set(classes)) != len(classes) or not classes:
        raise ValueError(
            f"Expected `classes` to be distinct names from {list(AGENT_CLASSES)} but got {list(classes)}"
        )
    return classes


def _group_sums(
    values: torch.Tensor, cls: torch.Tensor, num_classes: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sufficient statistics of ``values [B, M]``: per-class sums ``[M, C]``, counts ``[C]``,
    overall sums ``[M]`` and count ``[]``."""
    in_class = cls >= 0
    onehot = torch.zeros(values.shape[0], num_classes, dtype=values.dtype, device=values.device)
    onehot[in_class, cls[in_class]] = 1.0
    return (
        values.T @ onehot,
        onehot.sum(dim=0),
        values.sum(dim=0),
        torch.tensor(float(values.shape[0]), dtype=values.dtype, device=values.device),
    )


def _summary_compute(
    sums: torch.Tensor,
    counts: torch.Tensor,
    overall_sums: torch.Tensor,
    overall_count: torch.Tensor,
    names: Sequence[str],
    classes: Sequence[str],
) -> dict[str, torch.Tensor]:
    """Means per group from sums ``[M, C]``: keys ``"<name>/<group>"`` for overall, each class, balanced.

    A class with no scenario gives NaN and is left out of the balanced mean (the mean
    over the classes present); with no class present the balanced value is NaN.
    """
    nan = torch.tensor(float("nan"), dtype=sums.dtype, device=sums.device)
    per_class = torch.where(counts > 0, sums / counts.clamp(min=1), nan)  # [M, C]
    present = counts > 0
    out: dict[str, torch.Tensor] = {}
    for i, name in enumerate(names):
        out[f"{name}/overall"] = overall_sums[i] / overall_count if overall_count > 0 else nan
        for j, c in enumerate(classes):
            out[f"{name}/{c}"] = per_class[i, j]
        out[f"{name}/balanced"] = per_class[i, present].mean() if bool(present.any()) else nan
    return out


def class_summary(
    per_scenario: Mapping[str, Any],
    agent_class: Any,
    classes: Sequence[str] = AGENT_CLASSES,
    mask: Any | None = None,
) -> dict[str, torch.Tensor]:
    """Overall, per-class and class-balanced means of per-scenario values.

    Args:
        per_scenario: ``{name: [B]}``, e.g. :func:`forecast_metrics` output.
        agent_class: ``[B]`` indices into :data:`AGENT_CLASSES` (-1: overall only) or names.
        classes: classes to report (and to balance over).
        mask: optional ``[B]`` bool, scenarios to include.

    Returns ``{"<name>/<group>": scalar}`` with groups ``overall``, each class and ``balanced``.
    """
    classes = check_classes(classes)
    names = list(per_scenario)
    if not names:
        raise ValueError("Expected `per_scenario` to hold at least one metric but got an empty mapping")
    values = torch.stack([as_tensor(per_scenario[n], n)[0].flatten() for n in names], dim=-1)
    cls = class_indices(agent_class, classes, values.device)
    if cls.shape[0] != values.shape[0]:
        raise ValueError(f"Expected `agent_class` to have {values.shape[0]} entries but got {cls.shape[0]}")
    if mask is not None:
        keep = torch.as_tensor(mask, device=values.device).bool().flatten()
        values, cls = values[keep], cls[keep]
    return _summary_compute(*_group_sums(values.double(), cls, len(classes)), names, classes)
