"""Collect per-rank objects in distributed runs (the callback's results, the submission arrays)."""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch

__all__ = ["all_gather", "gather_predictions", "gather_to_zero"]

def all_gather(trainer: pl.Trainer, obj: Any) -> list[Any]:
    """``obj`` of every rank (a one-element list outside distributed runs)."""
    if trainer.world_size <= 1 or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return [obj]
    parts: list[Any] = [None] * torch.distributed.get_world_size()
    torch.distributed.all_gather_object(parts, obj)
    return parts


def gather_to_zero(trainer: pl.Trainer, obj: Any) -> list[Any] | None:
    """``obj`` of every rank on rank 0 (None elsewhere): the big submission arrays go to one rank only."""
    if trainer.world_size <= 1 or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return [obj]
    rank = torch.distributed.get_rank()
    parts: list[Any] | None = [None] * torch.distributed.get_world_size() if rank == 0 else None
    torch.distributed.gather_object(obj, parts, dst=0)
    return parts


def gather_predictions(trainer: pl.Trainer, local: list[Any]) -> Any:
    """Every rank's ``(scenario ids, track ids, trajectories, probabilities)`` parts on rank 0, concatenated
    and de-duplicated by (scenario, track) (DistributedSampler pads with repeats); None elsewhere or empty."""
    parts = gather_to_zero(trainer, local)
    if parts is None:
        return None
    flat = [p for rank in parts for p in rank]
    if not flat:
        return None
    sids = [s for p in flat for s in p[0]]
    tids = [t for p in flat for t in p[1]]
    traj = np.concatenate([p[2] for p in flat])
    probs = np.concatenate([p[3] for p in flat])
    seen: dict[tuple[str, str], int] = {}
    for i, key in enumerate(zip(sids, tids, strict=True)):
        seen.setdefault(key, i)
    keep = np.array(sorted(seen.values()), dtype=np.int64)
    return [sids[i] for i in keep], [tids[i] for i in keep], traj[keep], probs[keep]
