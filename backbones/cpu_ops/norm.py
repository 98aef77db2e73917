"""Residual-add + LayerNorm / RMSNorm with ``mamba_ssm.ops.triton.layernorm``'s signatures.

The Triton kernel adds the residual and normalises in float32, writes the sum (the next
block's residual) in the residual's dtype, or float32 with ``residual_in_fp32``, and the
output in the input's dtype; these functions do the same in plain PyTorch.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from backbones.cpu_ops.scan import compute_dtype

__all__ = ["RMSNorm", "layer_norm_fn", "rms_norm_fn"]


def layer_norm_fn(
    x: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    residual: Tensor | None = None,
    eps: float = 1e-6,
    prenorm: bool = False,
    residual_in_fp32: bool = False,
    is_rms_norm: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """``norm(x + residual) * weight + bias`` over the last axis.

    Returns:
        The normalised tensor (``x``'s dtype); with ``prenorm`` also ``x + residual``, in
        ``residual``'s dtype if given, else float32 if ``residual_in_fp32`` (float64 stays
        float64), else ``x``'s dtype.
    """
    ct = compute_dtype(x.dtype)
    s = x.to(ct)
    if residual is not None:
        if residual.shape != x.shape:
            raise ValueError(f"Expected `residual` of shape {tuple(x.shape)} but got {tuple(residual.shape)}")
        s = s + residual.to(ct)
        residual_dtype = residual.dtype
    else:
        residual_dtype = compute_dtype(x.dtype) if residual_in_fp32 else x.dtype
    if is_rms_norm:
        x_hat = s * torch.rsqrt(s.square().mean(dim=-1, keepdim=True) + eps)
    else:
        centred = s - s.mean(dim=-1, keepdim=True)
        x_hat = centred * torch.rsqrt(centred.square().mean(dim=-1, keepdim=True) + eps)
    y = x_hat * weight.to(ct)
    if bias is not None:
        y = y + bias.to(ct)
    y = y.to(x.dtype)
    return (y, s.to(residual_dtype)) if prenorm else y


def rms_norm_fn(
    x: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    residual: Tensor | None = None,
    prenorm: bool = False,
    residual_in_fp32: bool = False,
    eps: float = 1e-6,
) -> Tensor | tuple[Tensor, Tensor]:
    """:func:`layer_norm_fn` with ``is_rms_norm=True`` (note the different argument order)."""
    return layer_norm_fn(
        x,
        weight,
        bias,
        residual=residual,
        eps=eps,
        prenorm=prenorm,
        residual_in_fp32=residual_in_fp32,
        is_rms_norm=True,
    )


class RMSNorm(nn.Module):
    """RMSNorm with a ``weight`` parameter and ``bias = None``, as ``mamba_ssm``'s (checkpoint-compatible).

    Example:
        >>> norm = RMSNorm(4)
        >>> sorted(norm.state_dict())
        ['weight']
    """

    def __init__(
        self,
        hidden_size: int,
        eps: float = 1e-5,
        device: torch.device | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.empty(hidden_size, device=device, dtype=dtype))
        self.register_parameter("bias", None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        nn.init.ones_(self.weight)

    def forward(
        self, x: Tensor, residual: Tensor | None = None, prenorm: bool = False, residual_in_fp32: bool = False
    ) -> Tensor | tuple[Tensor, Tensor]:
        return rms_norm_fn(
            x,
            self.weight,
            self.bias,
            residual=residual,
            eps=self.eps,
            prenorm=prenorm,
            residual_in_fp32=residual_in_fp32,
        )
