"""Small tensor helpers shared by the built-in backbones (plain torch, no Lightning).

Batches are the dicts of ``tracs_plugins.lightning.AV2DataModule``: positions of
``agent_positions`` are in the focal agent's frame at the last observed step, ``future``
is global; ``origin`` ``[B, 2]`` and ``rotation`` ``[B, 2, 2]`` map agent -> global.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["MaskedMeanPool", "future_in_agent_frame", "step_velocities", "require_keys", "recent_velocity",
           "ctrv_rollout"]


def require_keys(batch: Mapping[str, Any], keys: tuple[str, ...], who: str) -> None:
    """Fail with the missing batch keys and where batches like this come from."""
    missing = [k for k in keys if k not in batch]
    if missing:
        raise KeyError(
            f"{who}: batch is missing {missing}; expected a batch of "
            "tracs_plugins.lightning.AV2DataModule (or an adapter producing these keys)"
        )


def future_in_agent_frame(batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
    """``future`` ``[B, T, 2]`` (global) in the focal agent frame; NaN stays NaN."""
    origin = batch["origin"].to(batch["future"].dtype)
    rot = batch["rotation"].to(batch["future"].dtype)
    return (batch["future"] - origin[:, None, :]) @ rot


def step_velocities(positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per-step displacement ``[..., H, 2]`` (metres per step), 0 where either end is unobserved."""
    disp = torch.zeros_like(positions)
    disp[..., 1:, :] = positions[..., 1:, :] - positions[..., :-1, :]
    both = torch.zeros_like(valid)
    both[..., 1:] = valid[..., 1:] & valid[..., :-1]
    return disp * both[..., None]


class MaskedMeanPool(nn.Module):
    """Mean of ``tokens`` ``[B, N, D]`` over the True entries of ``mask`` ``[B, N]``.

    A module of its own so a forward hook can capture the scene-averaged latent.
    """

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        w = mask.to(tokens.dtype)[..., None]
        return (tokens * w).sum(1) / w.sum(1).clamp_min(1.0)


def recent_velocity(positions: torch.Tensor, valid: torch.Tensor, window: int, dt: float) -> torch.Tensor:
    """Mean velocity (m/s) over the last ``window`` observed steps ``[..., 2]``; 0 without two observations."""
    disp = step_velocities(positions, valid)[..., -window:, :]
    both = torch.zeros_like(valid)
    both[..., 1:] = valid[..., 1:] & valid[..., :-1]
    w = both[..., -window:].to(positions.dtype)[..., None]
    return (disp * w).sum(-2) / w.sum(-2).clamp_min(1.0) / dt


def ctrv_rollout(start: torch.Tensor, velocity: torch.Tensor, speed_factors: torch.Tensor, yaw_rates: torch.Tensor,
                 num_steps: int, dt: float) -> torch.Tensor:
    """Constant speed, constant turn rate rollouts ``[B, K, T, 2]``.

    ``start`` ``[B, 2]`` and ``velocity`` ``[B, 2]`` (m/s); mode k moves at ``speed_factors[k]``
    times the speed and turns at ``yaw_rates[k]`` rad/s (exact integral; yaw rate 0 is a
    straight line).
    """
    speed = velocity.norm(dim=-1)[:, None, None]  # [B, 1, 1]
    heading0 = torch.atan2(velocity[:, 1], velocity[:, 0])[:, None, None]
    t = torch.arange(1, num_steps + 1, device=velocity.device, dtype=velocity.dtype) * dt  # [T]
    omega = yaw_rates.to(velocity)[None, :, None]  # [1, K, 1]
    small = omega.abs() < 1e-6
    safe = torch.where(small, torch.ones_like(omega), omega)
    dx = torch.where(small, t * torch.cos(heading0), (torch.sin(heading0 + safe * t) - torch.sin(heading0)) / safe)
    dy = torch.where(small, t * torch.sin(heading0), (torch.cos(heading0) - torch.cos(heading0 + safe * t)) / safe)
    scale = speed * speed_factors.to(velocity)[None, :, None]  # [B, K, 1]
    return start[:, None, None, :] + (scale[..., None] * torch.stack([dx, dy], dim=-1))
