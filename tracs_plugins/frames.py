"""The focal agent's frame and the global (city) frame, for batched tensors or arrays.

Model-facing tensors are in the focal agent's frame at the last observed step (origin =
focal position, x axis = focal heading); ``rotation`` maps local to global, so
``global = local @ rotation.T + origin``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["to_global", "to_local"]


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
