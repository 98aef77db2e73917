"""Supervision targets w* (paper appendix B.4): the fusion weight minimising expected ADE.

For each scenario, ``w* = argmin_{w in grid} sum_k p_fused_k(w) ADE_k`` on a uniform
grid of 1000 values over [0, 1]. The fused distributions of all grid points are
computed at once, ``[B, G, K]``, in scenario chunks that bound memory; the fusion is
the project's eq. 4 (:func:`tracs_plugins.scoring.fuse_logits`), so targets and the
gate use exactly the same pool. Ties (e.g. uninformative TraCS scores, where every w gives
the same expected ADE, or a backbone so confident that fusion cannot move it) resolve
to the smallest w, i.e. towards not fusing; costs within a relative 1e-9 of the
minimum count as ties, so float rounding does not decide them.
"""

from __future__ import annotations

import torch

from tracs_plugins.trust.features import TrustInputError

__all__ = ["DEFAULT_GRID_SIZE", "TIE_TOLERANCE", "weight_grid", "candidate_ade", "expected_ade", "optimal_weights"]

#: The paper's grid size.
DEFAULT_GRID_SIZE = 1000
#: Expected ADEs within this relative distance of the minimum count as ties.
TIE_TOLERANCE = 1e-9


def weight_grid(grid_size: int = DEFAULT_GRID_SIZE, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``grid_size`` uniformly spaced weights over [0, 1], both ends included."""
    if grid_size < 2:
        raise TrustInputError(f"Expected `grid_size` >= 2 but got {grid_size}")
    return torch.linspace(0.0, 1.0, grid_size, dtype=dtype)


def candidate_ade(trajectories: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """``[B, K]`` average displacement error of every candidate over the valid future steps."""
    if trajectories.ndim != 4 or gt.ndim != 3 or trajectories.shape[2:] != gt.shape[1:]:
        raise TrustInputError(
            f"Expected `trajectories` [B, K, T, 2] and `gt` [B, T, 2] with the same T but got "
            f"{tuple(trajectories.shape)} and {tuple(gt.shape)}"
        )
    dtype = torch.promote_types(trajectories.dtype, torch.float32)
    err = torch.linalg.vector_norm(trajectories.to(dtype) - gt.to(dtype).unsqueeze(1), dim=-1)  # [B, K, T]
    if valid is None:
        return err.mean(-1)
    valid = valid.to(err.device).bool()
    count = valid.sum(-1)
    if (count == 0).any():
        rows = (count == 0).nonzero().flatten()[:5].tolist()
        raise TrustInputError(f"ground truth has no valid future step in rows {rows}; drop those scenarios")
    return (err * valid.unsqueeze(1)).sum(-1) / count.unsqueeze(1).to(err.dtype)


def _pool_terms(p_backbone: torch.Tensor, p_tracs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 4's logits are ``a + w * c``: ``a = log p_nn`` and ``c = log p_sym - log(1/K)``.

    Both come from the project's :func:`~tracs_plugins.scoring.fuse_logits` (its input
    checks and floors included), evaluated once per scenario at w = 0 and w = 1; the
    grid then only needs this linear form, not B x G calls of the pool.
    """
    from tracs_plugins.scoring import fuse_logits

    a = fuse_logits(p_backbone, p_tracs, 0.0)
    c = fuse_logits(p_backbone, p_tracs, 1.0) - a
    return a, torch.nan_to_num(c, nan=0.0)  # modes with p_nn = 0: -inf - -inf; they stay at -inf via a


def expected_ade(
    p_backbone: torch.Tensor, p_tracs: torch.Tensor, ade: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """``[B, G]`` expected ADE under the fused distribution for each of ``G`` weights."""
    a, c = _pool_terms(p_backbone, p_tracs)
    return _expected_from_terms(a, c, ade, weights)


def _expected_from_terms(a: torch.Tensor, c: torch.Tensor, ade: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """:func:`expected_ade` from the pool's linear terms (see :func:`_pool_terms`)."""
    # [B, K, G] layout: the grid is the contiguous axis, so every op below vectorises
    logits = torch.addcmul(a.unsqueeze(-1), c.unsqueeze(-1), weights.to(a).view(1, 1, -1))
    logits -= logits.amax(1, keepdim=True)
    weight = logits.exp_()  # unnormalised fused probabilities
    num = torch.bmm(ade.to(weight).unsqueeze(1), weight).squeeze(1)  # sum_k p_k(w) ADE_k, unnormalised
    return num / weight.sum(1)


def optimal_weights(
    p_backbone: torch.Tensor,
    p_tracs: torch.Tensor,
    trajectories: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    grid_size: int = DEFAULT_GRID_SIZE,
    chunk_size: int = 128,
) -> torch.Tensor:
    """Per-scenario targets ``w*[B]`` in [0, 1] (float32) from a ``grid_size`` grid.

    Computed in float64 so that near-ties between grid points are decided by the
    objective, not by rounding. ``chunk_size`` scenarios are processed at a time
    (``chunk_size * grid_size * K`` doubles of memory).
    """
    if p_backbone.shape != p_tracs.shape or p_backbone.shape != trajectories.shape[:2]:
        raise TrustInputError(
            f"Expected `p_backbone`, `p_tracs` [B, K] matching `trajectories` {tuple(trajectories.shape[:2])} "
            f"but got {tuple(p_backbone.shape)} and {tuple(p_tracs.shape)}"
        )
    ade = candidate_ade(trajectories.double(), gt.double(), valid)
    grid = weight_grid(grid_size, torch.float64).to(ade.device)
    pb = p_backbone.double().to(ade.device)
    pt = p_tracs.double().to(ade.device)
    a, c = _pool_terms(pb, pt)  # input checks once, on [B, K]
    out = torch.empty(pb.shape[0], dtype=torch.float64, device=ade.device)
    for start in range(0, pb.shape[0], chunk_size):
        sl = slice(start, start + chunk_size)
        cost = _expected_from_terms(a[sl], c[sl], ade[sl], grid)
        # ties (within float64 noise of the minimum) go to the smallest w
        best = cost.amin(-1, keepdim=True)
        near = cost <= best + TIE_TOLERANCE * best.abs().clamp_min(1.0)
        out[sl] = grid[near.to(torch.int8).argmax(-1)]  # first True
    return out.float()
