"""The fused Mamba inner functions of ``mamba_ssm.ops.selective_scan_interface``, unfused.

Each takes ``xz`` ``(batch, 2 * d_inner, L)`` (input and gate stacked on channels), runs the
causal conv + SiLU, the ``x_proj`` / ``dt_proj`` projections and the selective scan, as
``mamba_inner_ref`` does; the CUDA versions only fuse these steps.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

from backbones.cpu_ops.conv import causal_conv1d_fn
from backbones.cpu_ops.scan import selective_scan_fn

__all__ = [
    "bimamba_inner_fn",
    "bimamba_inner_ref",
    "mamba_inner_fn",
    "mamba_inner_fn_no_out_proj",
    "mamba_inner_ref",
    "project_ssm_inputs",
]


def project_ssm_inputs(
    x: Tensor,
    conv1d_weight: Tensor,
    conv1d_bias: Tensor | None,
    x_proj_weight: Tensor,
    delta_proj_weight: Tensor,
    d_state: int,
    B_proj_bias: Tensor | None = None,
    C_proj_bias: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(u, delta, B, C)`` of the scan: ``u = silu(conv(x))``, the rest projected from ``u``.

    ``delta`` is ``(batch, d_inner, L)`` without the dt bias (the scan adds it), ``B`` and
    ``C`` are input-dependent ``(batch, d_state, L)``.
    """
    rank = delta_proj_weight.shape[1]
    u = causal_conv1d_fn(x, conv1d_weight, conv1d_bias, "silu")
    x_dbl = F.linear(u.transpose(1, 2), x_proj_weight)  # (b, L, rank + 2 * d_state)
    delta = F.linear(x_dbl[..., :rank], delta_proj_weight).transpose(1, 2)
    B = x_dbl[..., rank : rank + d_state]
    C = x_dbl[..., x_dbl.shape[-1] - d_state :]
    if B_proj_bias is not None:
        B = B + B_proj_bias.to(B.dtype)
    if C_proj_bias is not None:
        C = C + C_proj_bias.to(C.dtype)
    return u, delta, B.transpose(1, 2), C.transpose(1, 2)


def _scan_inputs(
    xz: Tensor,
    conv1d_weight: Tensor,
    conv1d_bias: Tensor | None,
    x_proj_weight: Tensor,
    delta_proj_weight: Tensor,
    A: Tensor,
    B: Tensor | None,
    C: Tensor | None,
    B_proj_bias: Tensor | None,
    C_proj_bias: Tensor | None,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """``(u, z, delta, B, C)``; a given (not None) B or C replaces the projected one."""
    x, z = xz.chunk(2, dim=1)
    u, delta, B_in, C_in = project_ssm_inputs(
        x, conv1d_weight, conv1d_bias, x_proj_weight, delta_proj_weight, A.shape[-1], B_proj_bias, C_proj_bias
    )
    return u, z, delta, B_in if B is None else B, C_in if C is None else C


def mamba_inner_fn_no_out_proj(
    xz: Tensor,
    conv1d_weight: Tensor,
    conv1d_bias: Tensor | None,
    x_proj_weight: Tensor,
    delta_proj_weight: Tensor,
    A: Tensor,
    B: Tensor | None = None,
    C: Tensor | None = None,
    D: Tensor | None = None,
    delta_bias: Tensor | None = None,
    B_proj_bias: Tensor | None = None,
    C_proj_bias: Tensor | None = None,
    delta_softplus: bool = True,
) -> Tensor:
    """Gated scan output ``(batch, d_inner, L)``; B/C None means input-dependent (projected)."""
    u, z, delta, B, C = _scan_inputs(
        xz, conv1d_weight, conv1d_bias, x_proj_weight, delta_proj_weight, A, B, C, B_proj_bias, C_proj_bias
    )
    return selective_scan_fn(u, delta, A, B, C, D, z=z, delta_bias=delta_bias, delta_softplus=delta_softplus)


def mamba_inner_fn(
    xz: Tensor,
    conv1d_weight: Tensor,
    conv1d_bias: Tensor | None,
    x_proj_weight: Tensor,
    delta_proj_weight: Tensor,
    out_proj_weight: Tensor,
    out_proj_bias: Tensor | None,
    A: Tensor,
    B: Tensor | None = None,
    C: Tensor | None = None,
    D: Tensor | None = None,
    delta_bias: Tensor | None = None,
    B_proj_bias: Tensor | None = None,
    C_proj_bias: Tensor | None = None,
    delta_softplus: bool = True,
) -> Tensor:
    """One direction, then ``out_proj``: ``(batch, L, d_model)``."""
    y = mamba_inner_fn_no_out_proj(
        xz,
        conv1d_weight,
        conv1d_bias,
        x_proj_weight,
        delta_proj_weight,
        A,
        B,
        C,
        D,
        delta_bias,
        B_proj_bias,
        C_proj_bias,
        delta_softplus,
    )
    return F.linear(y.transpose(1, 2), out_proj_weight, out_proj_bias)


def bimamba_inner_fn(
    xz: Tensor,
    conv1d_weight: Tensor,
    conv1d_bias: Tensor | None,
    x_proj_weight: Tensor,
    delta_proj_weight: Tensor,
    out_proj_weight: Tensor,
    out_proj_bias: Tensor | None,
    A: Tensor,
    A_b: Tensor,
    B: Tensor | None = None,
    C: Tensor | None = None,
    D: Tensor | None = None,
    delta_bias: Tensor | None = None,
    B_proj_bias: Tensor | None = None,
    C_proj_bias: Tensor | None = None,
    delta_softplus: bool = True,
) -> Tensor:
    """Vim's "v1" bidirectional scan: the backward pass reuses the forward conv and projections.

    Only ``A_b`` is separate; conv output, delta, B, C and z are time-reversed, scanned with
    the same ``D`` and dt bias, flipped back and added before ``out_proj``. As upstream (its CUDA
    ``BiMambaInnerFn`` and ``bimamba_inner_ref`` alike), a given B or C is flipped along its last
    axis, which for a time-invariant ``(d_inner, d_state)`` one is the state axis; no mixer passes one.
    """
    u, z, delta, B, C = _scan_inputs(
        xz, conv1d_weight, conv1d_bias, x_proj_weight, delta_proj_weight, A, B, C, B_proj_bias, C_proj_bias
    )
    y = selective_scan_fn(u, delta, A, B, C, D, z=z, delta_bias=delta_bias, delta_softplus=delta_softplus)

    def rev(t: Tensor) -> Tensor:
        return t.flip([-1])  # upstream's B.flip([-1]), also for a time-invariant (dim, N) B or C

    y_b = selective_scan_fn(
        rev(u),
        rev(delta),
        A_b,
        rev(B),
        rev(C),
        D,
        z=rev(z),
        delta_bias=delta_bias,
        delta_softplus=delta_softplus,
    )
    return F.linear((y + y_b.flip([-1])).transpose(1, 2), out_proj_weight, out_proj_bias)


mamba_inner_ref = mamba_inner_fn
bimamba_inner_ref = bimamba_inner_fn
