"""The Mamba mixer of ``mamba_ssm.modules.mamba_simple`` with the same constructor and parameter names.

DeMo and Polaris install VideoMamba's fork of ``mamba_ssm`` (a ``bimamba: bool`` argument,
default True); Vision Mamba's fork (``bimamba_type`` "none"/"v1"/"v2", ``if_divide_out``,
``init_layer_scale``) is accepted too, so a checkpoint of either loads with ``strict=True``.
The forward is the math of ``mamba_inner_ref`` / ``selective_scan_ref``.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from backbones.cpu_ops.inner import bimamba_inner_fn, mamba_inner_fn, mamba_inner_fn_no_out_proj
from backbones.cpu_ops.scan import compute_dtype

__all__ = ["Mamba"]

BIMAMBA_TYPES = ("none", "v1", "v2")


def _f32(t: Tensor) -> Tensor:
    """Upstream's ``.float()`` for A, D and the dt bias, without downcasting float64 models."""
    return t.to(compute_dtype(t.dtype))


def _s4d_real_log(d_inner: int, d_state: int, device: torch.device | str | None) -> Tensor:
    """``log(A)`` of the S4D-real initialisation ``A[d, n] = n + 1``, kept in float32."""
    a = torch.arange(1, d_state + 1, dtype=torch.float32, device=device)
    return torch.log(a).repeat(d_inner, 1).contiguous()


class Mamba(nn.Module):
    """Selective state-space mixer ``(batch, L, d_model) -> (batch, L, d_model)``.

    Args (as upstream): d_model, d_state, d_conv, expand, dt_rank ("auto" = ceil(d_model / 16)),
        dt_min / dt_max / dt_init / dt_scale / dt_init_floor (dt initialisation), conv_bias,
        bias (of in_proj / out_proj), use_fast_path, layer_idx, device, dtype.
        bimamba: VideoMamba's switch; True means Vim's "v2" (a second, time-reversed branch
            with its own ``conv1d_b``, ``x_proj_b``, ``dt_proj_b``, ``A_b_log``, ``D_b``).
        bimamba_type: Vim's switch; when given it overrides ``bimamba``. "v1" adds only
            ``A_b_log`` and reuses the forward branch's conv and projections.
        if_divide_out: halve the sum of the two "v2" directions; init_layer_scale: adds ``gamma``.

    As upstream, the bidirectional branch runs only on the fused path: with
    ``use_fast_path=False`` the forward is the single forward direction.

    Example:
        >>> m = Mamba(16, bimamba=False)
        >>> m(torch.zeros(2, 5, 16)).shape
        torch.Size([2, 5, 16])
    """

    def __init__(
        self,
        d_model: int,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        dt_rank: int | str = "auto",
        dt_min: float = 0.001,
        dt_max: float = 0.1,
        dt_init: str = "random",
        dt_scale: float = 1.0,
        dt_init_floor: float = 1e-4,
        conv_bias: bool = True,
        bias: bool = False,
        use_fast_path: bool = True,
        layer_idx: int | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        bimamba: bool = True,
        bimamba_type: str | None = None,
        if_divide_out: bool = False,
        init_layer_scale: float | None = None,
    ) -> None:
        super().__init__()
        if bimamba_type is None:
            bimamba_type = "v2" if bimamba else "none"
        if bimamba_type not in BIMAMBA_TYPES:
            raise ValueError(
                f"Expected `bimamba_type` to be one of {list(BIMAMBA_TYPES)} but got {bimamba_type!r}"
            )
        if dt_init not in ("constant", "random"):
            raise NotImplementedError(
                f"Expected `dt_init` to be one of ['constant', 'random'] but got {dt_init!r}"
            )
        factory: dict[str, Any] = {"device": device, "dtype": dtype}
        self.d_model = d_model
        self.d_state = d_state
        self.d_conv = d_conv
        self.expand = expand
        self.d_inner = int(expand * d_model)
        self.dt_rank = math.ceil(d_model / 16) if dt_rank == "auto" else int(dt_rank)
        self.use_fast_path = use_fast_path
        self.layer_idx = layer_idx
        self.bimamba_type = bimamba_type
        self.bimamba = bimamba_type != "none"
        self.if_divide_out = if_divide_out
        self.init_layer_scale = init_layer_scale
        self.activation = "silu"
        self.act = nn.SiLU()
        if init_layer_scale is not None:
            self.gamma = nn.Parameter(init_layer_scale * torch.ones(d_model))

        self.in_proj = nn.Linear(d_model, self.d_inner * 2, bias=bias, **factory)
        self.conv1d = self._conv(conv_bias, factory)
        self.x_proj = nn.Linear(self.d_inner, self.dt_rank + d_state * 2, bias=False, **factory)
        self.dt_proj = nn.Linear(self.dt_rank, self.d_inner, bias=True, **factory)
        self._init_dt_proj(dt_init, dt_scale, dt_min, dt_max, dt_init_floor, factory)

        self.A_log = nn.Parameter(_s4d_real_log(self.d_inner, d_state, device))
        self.A_log._no_weight_decay = True
        self.D = nn.Parameter(torch.ones(self.d_inner, device=device))
        self.D._no_weight_decay = True

        if bimamba_type in ("v1", "v2"):
            self.A_b_log = nn.Parameter(_s4d_real_log(self.d_inner, d_state, device))
            self.A_b_log._no_weight_decay = True
        if bimamba_type == "v2":
            # upstream gives the backward branch default nn.Linear / nn.Conv1d initialisation
            self.conv1d_b = self._conv(conv_bias, factory)
            self.x_proj_b = nn.Linear(self.d_inner, self.dt_rank + d_state * 2, bias=False, **factory)
            self.dt_proj_b = nn.Linear(self.dt_rank, self.d_inner, bias=True, **factory)
            self.D_b = nn.Parameter(torch.ones(self.d_inner, device=device))
            self.D_b._no_weight_decay = True

        self.out_proj = nn.Linear(self.d_inner, d_model, bias=bias, **factory)

    def _conv(self, conv_bias: bool, factory: dict[str, Any]) -> nn.Conv1d:
        return nn.Conv1d(
            self.d_inner,
            self.d_inner,
            kernel_size=self.d_conv,
            groups=self.d_inner,
            padding=self.d_conv - 1,
            bias=conv_bias,
            **factory,
        )

    def _init_dt_proj(
        self,
        dt_init: str,
        dt_scale: float,
        dt_min: float,
        dt_max: float,
        floor: float,
        factory: dict[str, Any],
    ) -> None:
        """Weights around ``dt_rank ** -0.5``; bias: ``softplus(bias)`` log-uniform in [dt_min, dt_max]."""
        std = self.dt_rank**-0.5 * dt_scale
        if dt_init == "constant":
            nn.init.constant_(self.dt_proj.weight, std)
        else:
            nn.init.uniform_(self.dt_proj.weight, -std, std)
        dt = torch.exp(
            torch.rand(self.d_inner, **factory) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min)
        ).clamp(min=floor)
        with torch.no_grad():
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))  # inverse softplus
        self.dt_proj.bias._no_reinit = True  # upstream init_weights() skips zeroing this bias

    def forward(self, hidden_states: Tensor, inference_params: Any = None, T: int = 1) -> Tensor:
        """``hidden_states`` ``(batch, L, d_model)``; ``T`` (VideoMamba's signature) is unused."""
        if inference_params is not None:
            raise NotImplementedError(
                "the CPU Mamba does not implement incremental decoding (inference_params)"
            )
        xz = F.linear(hidden_states, self.in_proj.weight, self.in_proj.bias).transpose(1, 2)
        A = -torch.exp(_f32(self.A_log))
        fwd = (self.conv1d.weight, self.conv1d.bias, self.x_proj.weight, self.dt_proj.weight)
        if self.use_fast_path and self.bimamba_type == "v1":
            out = bimamba_inner_fn(
                xz,
                *fwd,
                self.out_proj.weight,
                self.out_proj.bias,
                A,
                -torch.exp(_f32(self.A_b_log)),
                None,
                None,
                _f32(self.D),
                delta_bias=_f32(self.dt_proj.bias),
                delta_softplus=True,
            )
        elif self.use_fast_path and self.bimamba_type == "v2":
            y = mamba_inner_fn_no_out_proj(
                xz, *fwd, A, None, None, _f32(self.D), delta_bias=_f32(self.dt_proj.bias), delta_softplus=True
            )
            y_b = mamba_inner_fn_no_out_proj(
                xz.flip([-1]),
                self.conv1d_b.weight,
                self.conv1d_b.bias,
                self.x_proj_b.weight,
                self.dt_proj_b.weight,
                -torch.exp(_f32(self.A_b_log)),
                None,
                None,
                _f32(self.D_b),
                delta_bias=_f32(self.dt_proj_b.bias),
                delta_softplus=True,
            )
            y = y + y_b.flip([-1])
            if self.if_divide_out:
                y = y / 2
            out = F.linear(y.transpose(1, 2), self.out_proj.weight, self.out_proj.bias)
        else:
            out = mamba_inner_fn(
                xz,
                *fwd,
                self.out_proj.weight,
                self.out_proj.bias,
                A,
                None,
                None,
                _f32(self.D),
                delta_bias=_f32(self.dt_proj.bias),
                delta_softplus=True,
            )
        if self.init_layer_scale is not None:
            out = out * self.gamma
        return out
