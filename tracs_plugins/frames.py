"""The focal agent's frame and the global (city) frame, for batched tensors or arrays.

Model-facing tensors are in the focal agent's frame at the last observed step (origin =
focal position, x axis = focal heading); ``rotation`` maps local to global, so
``global = local @ rotation.T + origin``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["heading_frame_to_global", "rotation_of", "to_global", "to_local"]


def to_local(points: np.ndarray, origin: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Global ``[..., 2]`` -> agent frame (``rotation`` maps local to global)."""
    return (points - origin) @ rotation


def to_global(points: Any, origin: Any, rotation: Any) -> Any:
    """Agent frame -> global for batched tensors or arrays.

    ``points`` ``[B, ..., 2]``, ``origin`` ``[B, 2]``, ``rotation`` ``[B, 2, 2]``.
    """
    b = points.shape[0]
    flat = points.reshape(b, -1, 2)
    if isinstance(points, torch.Tensor):
        out = flat @ rotation.to(flat.dtype).transpose(-1, -2) + origin.to(flat.dtype)[:, None, :]
    else:
        out = flat @ np.swapaxes(rotation, -1, -2) + origin[:, None, :]
    return out.reshape(points.shape)


def rotation_of(theta: torch.Tensor) -> torch.Tensor:
    """``R(θ) = [[cos, -sin], [sin, cos]]`` ``[B, 2, 2]`` for headings ``[B]``: local x axis along θ."""
    cos, sin = theta.cos(), theta.sin()
    return torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)


def heading_frame_to_global(points: torch.Tensor, origin: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """``[B, ..., 2]`` in a frame at ``origin`` ``[B, 2]`` with x along ``theta`` ``[B]`` -> global, in float64.

    The frame every upstream backbone predicts in (QCNet per agent, DeMo and Polaris per
    focal agent): ``local = (g - o) @ R(θ)``, so ``g = local @ R(θ)^T + o``, which is what
    their submission code writes (``traj @ [[c, s], [-s, c]] + o``). float64 throughout:
    city coordinates are ~1e4 m, where float32 steps are ~1e-3 m.
    """
    b = points.shape[0]
    return to_global(points.double(), origin.double().reshape(b, 2), rotation_of(theta.double().reshape(b)))
