"""AV2 forecasting metrics per scenario, as plain functions (torch or numpy in).

Conventions (ARCHITECTURE.md section 7, the official AV1/AV2 definition, QCNet):

1. The k candidates are the k most probable modes (stable descending sort: equal
   probabilities keep their original order, lower index first).
2. Among them the *best* mode is the one with the smallest endpoint error (FDE);
   ties go to the first candidate in that order (``argmin`` semantics), i.e. the
   more probable mode, then the lower index.
3. ``minADE`` is the best mode's ADE (not an independent min over modes), ``minFDE``
   its FDE, ``MR`` whether its FDE exceeds ``miss_threshold`` (2 m, strict ``>``),
   and the Brier variants add ``(1 - p_best)^2`` of that same mode.

With ``k = 1`` the best mode is simply the most probable one.

The ``paper`` convention (``convention="paper"``) is what the TraCS authors' evaluation
script computes (docs/scoring.md): among the same k candidates, ``minADE`` and ``minFDE``
are *independent* minima over the modes, ``brier_minADE`` adds ``(1 - p)^2`` of the
ADE-best mode, ``brier_minFDE`` and ``MR`` use the FDE-best mode, ties go to the lower
mode index (numpy ``argmin``); ``k = 1`` is the most probable mode, as in ``av2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import torch

from tracs_plugins.metrics.checks import (
    OnUnnormalized,
    as_tensor,
    check_finite,
    check_probabilities,
    check_shape,
)
from tracs_plugins.metrics.summary import (  # re-exported: part of the functional API
    check_classes,
    class_indices,
    class_summary,
)

__all__ = [
    "METRIC_CONVENTIONS",
    "MetricConvention",
    "check_convention",
    "METRIC_NAMES",
    "MISS_THRESHOLD_M",
    "metric_key",
    "best_mode",
    "forecast_metrics",
    "class_summary",
    "class_indices",
    "check_classes",
]

#: Per-scenario metric names returned by :func:`forecast_metrics`, in state order.
METRIC_NAMES: tuple[str, ...] = ("minADE", "minFDE", "MR", "brier_minADE", "brier_minFDE")

#: AV2 miss threshold on the endpoint error, metres.
MISS_THRESHOLD_M = 2.0

#: How the metrics pick their mode: ``"av2"`` (official, the default) or ``"paper"`` (the TraCS
#: authors' evaluation script: independent minima, brier terms at the ADE-/FDE-best mode).
MetricConvention = Literal["av2", "paper"]
METRIC_CONVENTIONS: tuple[str, ...] = ("av2", "paper")


def check_convention(convention: Any) -> MetricConvention:
    """``convention`` if it is one of :data:`METRIC_CONVENTIONS`, else a ValueError naming them."""
    if convention not in METRIC_CONVENTIONS:
        raise ValueError(
            f"Expected `convention` to be one of {list(METRIC_CONVENTIONS)} but got {convention!r}"
        )
    return convention

_SHORT = {
    "minADE": "minADE",
    "minFDE": "minFDE",
    "MR": "MR",
    "brier_minADE": "bMinADE",
    "brier_minFDE": "bMinFDE",
}


def metric_key(name: str, k: int, group: str) -> str:
    """The reported key, e.g. ``metric_key("brier_minADE", 6, "bus") == "bMinADE6/bus"``."""
    return f"{_SHORT[name]}{k}/{group}"


def _check_inputs(
    trajectories: Any,
    probabilities: Any,
    gt: Any,
    k: int,
    gt_valid: Any | None,
    on_unnormalized: OnUnnormalized,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Validated ``traj [B,K,T,2]``, ``prob [B,K]``, ``gt [B,T,2]`` (0 where invalid), ``valid [B,T]``
    (None when every step is valid: the fast path)."""
    traj, _ = as_tensor(trajectories, "trajectories")
    prob, _ = as_tensor(probabilities, "probabilities")
    gt_t, _ = as_tensor(gt, "gt")
    check_shape(traj, "trajectories", 4, "[B, K, T, 2]")
    if traj.shape[-1] != 2:
        raise ValueError(
            f"Expected `trajectories` to be of shape [B, K, T, 2] but got shape {tuple(traj.shape)}"
        )
    b, num_modes, t = traj.shape[:3]
    if tuple(prob.shape) != (b, num_modes):
        raise ValueError(
            f"Expected `probabilities` to be of shape [B, K]={[b, num_modes]} but got shape {tuple(prob.shape)}"
        )
    if tuple(gt_t.shape) != (b, t, 2):
        raise ValueError(
            f"Expected `gt` to be of shape [B, T, 2]={[b, t, 2]} but got shape {tuple(gt_t.shape)}"
        )
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f"Expected `k` to be a positive int but got {k!r}")
    if num_modes < k:
        raise ValueError(f"Expected `trajectories` to have at least k={k} modes but got K={num_modes}")
    dtype = torch.promote_types(torch.promote_types(traj.dtype, prob.dtype), gt_t.dtype)
    traj = traj.to(dtype)
    device = traj.device
    prob = prob.to(device=device, dtype=dtype)
    gt_t = gt_t.to(device=device, dtype=dtype)
    valid = None
    if gt_valid is not None:
        valid = torch.as_tensor(gt_valid, device=device).bool()
        if tuple(valid.shape) != (b, t):
            raise ValueError(
                f"Expected `gt_valid` to be of shape [B, T]={[b, t]} but got shape {tuple(valid.shape)}"
            )
        none = ~valid.any(dim=-1)
        if bool(none.any()):
            rows = torch.nonzero(none).flatten()[:5].tolist()
            raise ValueError(
                f"Expected `gt_valid` to mark at least one future step per scenario but got none in rows {rows}; "
                "drop those scenarios (e.g. with the metric's `mask`)"
            )
        if bool(valid.all()):
            valid = None
        else:
            gt_t = torch.where(valid.unsqueeze(-1), gt_t, torch.zeros((), dtype=dtype, device=device))
    check_finite(traj, "trajectories")
    check_finite(gt_t, "gt")
    prob = check_probabilities(prob, "probabilities", on_unnormalized=on_unnormalized)
    return traj, prob, gt_t, valid


def _mode_errors(
    traj: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """ADE and FDE ``[B, K]`` of every mode (computed once, shared by all k).

    The distance is ``sqrt(dx^2 + dy^2)``, the same arithmetic as av2's ``np.linalg.norm``.
    """
    dx = traj[..., 0] - gt[:, None, :, 0]
    dy = traj[..., 1] - gt[:, None, :, 1]
    err = dx.square_().add_(dy.square_()).sqrt_()  # [B, K, T], in place: fewer temporaries
    if valid is None:
        return err.mean(dim=-1), err[..., -1]
    v = valid.unsqueeze(1).to(err.dtype)
    ade = (err * v).sum(dim=-1) / v.sum(dim=-1)
    steps = torch.arange(err.shape[-1], device=err.device)
    last = torch.where(valid, steps, torch.full_like(steps, -1)).amax(dim=-1)  # last valid step [B]
    fde = err.gather(-1, last[:, None, None].expand(err.shape[0], err.shape[1], 1)).squeeze(-1)
    return ade, fde


def _select(
    ade: torch.Tensor,
    fde: torch.Tensor,
    prob: torch.Tensor,
    k: int,
    miss_threshold: float,
    convention: MetricConvention = "av2",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-scenario values ``[B, len(METRIC_NAMES)]`` at ``k`` and best-mode indices ``[B]`` (into K).

    The index is the FDE-best candidate (both conventions); ``paper`` takes ADE values at
    the ADE-best candidate.
    """
    order = torch.sort(prob, dim=-1, descending=True, stable=True).indices[:, :k]  # k most probable
    if convention == "paper":
        if k >= prob.shape[-1]:
            ade_c, fde_c = ade, fde
        else:  # non-candidates can never be the minimum
            cand = torch.zeros_like(prob, dtype=torch.bool).scatter_(-1, order, True)
            inf = torch.full((), float("inf"), dtype=ade.dtype, device=ade.device)
            ade_c, fde_c = torch.where(cand, ade, inf), torch.where(cand, fde, inf)
        best_ade = ade_c.argmin(dim=-1, keepdim=True)  # first minimum: the lower mode index
        best = fde_c.argmin(dim=-1, keepdim=True)
    else:
        best = order.gather(-1, fde.gather(-1, order).argmin(dim=-1, keepdim=True))  # first min in that order
        best_ade = best
    min_ade = ade.gather(-1, best_ade).squeeze(-1)
    min_fde = fde.gather(-1, best).squeeze(-1)
    brier_fde = (1.0 - prob.gather(-1, best).squeeze(-1)).square()
    brier_ade = brier_fde if best_ade is best else (1.0 - prob.gather(-1, best_ade).squeeze(-1)).square()
    missed = (min_fde > miss_threshold).to(min_fde.dtype)
    values = torch.stack([min_ade, min_fde, missed, min_ade + brier_ade, min_fde + brier_fde], dim=-1)
    return values, best.squeeze(-1)


def _forecast_update(
    traj: torch.Tensor,
    prob: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None,
    ks: Sequence[int],
    miss_threshold: float,
    convention: MetricConvention = "av2",
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Per-scenario values ``[B, len(METRIC_NAMES)]`` and best-mode indices ``[B]`` for each k."""
    ade, fde = _mode_errors(traj, gt, valid)
    out = [_select(ade, fde, prob, k, miss_threshold, convention) for k in ks]
    return [v for v, _ in out], [i for _, i in out]


def best_mode(
    trajectories: Any,
    probabilities: Any,
    gt: Any,
    k: int,
    *,
    gt_valid: Any | None = None,
    on_unnormalized: OnUnnormalized = "raise",
    convention: MetricConvention = "av2",
) -> torch.Tensor:
    """Index into K ``[B]`` of the mode the metrics at ``k`` evaluate (see module docstring).

    Under ``convention="paper"`` this is the FDE-best candidate (minFDE, brier-minFDE, MR);
    minADE and brier-minADE use the ADE-best one.
    """
    convention = check_convention(convention)
    traj, prob, gt_t, valid = _check_inputs(trajectories, probabilities, gt, k, gt_valid, on_unnormalized)
    return _forecast_update(traj, prob, gt_t, valid, (k,), MISS_THRESHOLD_M, convention)[1][0]


def forecast_metrics(
    trajectories: Any,
    probabilities: Any,
    gt: Any,
    k: int,
    *,
    gt_valid: Any | None = None,
    miss_threshold: float = MISS_THRESHOLD_M,
    on_unnormalized: OnUnnormalized = "raise",
    convention: MetricConvention = "av2",
) -> dict[str, torch.Tensor]:
    """Per-scenario AV2 metrics at ``k``: ``{name: Tensor[B]}`` for each of :data:`METRIC_NAMES`.

    Args:
        trajectories: ``[B, K, T, 2]`` candidates (same frame as ``gt``).
        probabilities: ``[B, K]`` mode probabilities summing to 1.
        gt: ``[B, T, 2]`` ground-truth future.
        k: number of most probable modes considered (AV2: 1 and 6).
        gt_valid: optional ``[B, T]`` bool: ADE averages valid steps, FDE uses the last
            valid one (AV2 focal agents are fully observed: leave it None).
        miss_threshold: MR counts ``FDE > miss_threshold`` metres.
        on_unnormalized: probability rows not summing to 1: ``"raise"`` or ``"renormalize"``.
        convention: ``"av2"`` (official: every metric at the FDE-best candidate) or ``"paper"``
            (the TraCS authors' script: independent minima, brier at the ADE-/FDE-best mode).

    Example:
        >>> import torch
        >>> traj = torch.zeros(1, 2, 3, 2); traj[0, 1] += 3.0
        >>> out = forecast_metrics(traj, torch.tensor([[0.25, 0.75]]), torch.zeros(1, 3, 2), k=2)
        >>> [round(float(out[n][0]), 4) for n in ("minFDE", "brier_minFDE", "MR")]
        [0.0, 0.5625, 0.0]
    """
    convention = check_convention(convention)
    traj, prob, gt_t, valid = _check_inputs(trajectories, probabilities, gt, k, gt_valid, on_unnormalized)
    values = _forecast_update(traj, prob, gt_t, valid, (k,), miss_threshold, convention)[0][0]
    return {name: values[:, i] for i, name in enumerate(METRIC_NAMES)}
