"""Collect per-rank objects in distributed runs (the callback's results, the submission arrays)."""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl
import torch

__all__ = ["all_gather", "gather_to_zero"]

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
