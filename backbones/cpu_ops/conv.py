"""Depthwise causal 1-D convolution with the signatures of the ``causal_conv1d`` package.

Mamba runs a short (width 4) per-channel convolution that only looks back in time; on CPU a
grouped ``F.conv1d`` with left padding computes it exactly, so no custom kernel is needed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["causal_conv1d_fn", "causal_conv1d_ref", "causal_conv1d_update", "causal_conv1d_update_ref"]

_ACTIVATIONS = (None, "silu", "swish")


def _check_activation(activation: str | None) -> None:
    if activation not in _ACTIVATIONS:
        raise NotImplementedError(
            f"Expected `activation` to be one of {list(_ACTIVATIONS)} but got {activation!r}"
        )


def _as_2d(weight: Tensor) -> Tensor:
    """``(dim, width)``; also accepts the ``(dim, 1, width)`` layout of ``nn.Conv1d.weight``."""
    return weight.squeeze(1) if weight.dim() == 3 else weight


def causal_conv1d_fn(
    x: Tensor, weight: Tensor, bias: Tensor | None = None, activation: str | None = None
) -> Tensor:
    """``out[b, d, t] = act(bias[d] + sum_k weight[d, k] * x[b, d, t - (width - 1) + k])``, zeros before t=0.

    Args:
        x: ``(batch, dim, seqlen)``.
        weight: ``(dim, width)`` (or ``(dim, 1, width)``).
        bias: ``(dim,)`` or None.
        activation: None, ``"silu"`` or ``"swish"`` (the same function).
    """
    _check_activation(activation)
    weight = _as_2d(weight)
    dim, width = weight.shape
    out = F.conv1d(F.pad(x.to(weight.dtype), (width - 1, 0)), weight.unsqueeze(1), bias, groups=dim)
    out = out if activation is None else F.silu(out)
    return out.to(x.dtype)


causal_conv1d_ref = causal_conv1d_fn


def causal_conv1d_update(
    x: Tensor, conv_state: Tensor, weight: Tensor, bias: Tensor | None = None, activation: str | None = None
) -> Tensor:
    """One decoding step: shift ``x`` (batch, dim) into ``conv_state`` (batch, dim, width) in place."""
    _check_activation(activation)
    weight = _as_2d(weight)
    conv_state.copy_(torch.roll(conv_state, shifts=-1, dims=-1))
    conv_state[:, :, -1] = x
    out = (conv_state * weight).sum(dim=-1)
    if bias is not None:
        out = out + bias
    out = out if activation is None else F.silu(out)
    return out.to(x.dtype)


causal_conv1d_update_ref = causal_conv1d_update
