"""1-D neighborhood attention in plain PyTorch, compatible with ``natten`` 0.17's module and functions.

Polaris (branch ``wo_mamba``) pins natten 0.17.3, whose wheels need CUDA. natten's rule:
query ``i`` attends to ``kernel_size`` keys of its dilation group (``j ≡ i mod dilation``),
the window centred on ``i`` and shifted inwards at the borders so it always holds
``kernel_size`` keys; the relative-position bias ``rpb[h, 2 * kernel_size - 1]`` is indexed
by the offset in dilated steps, ``(j - i) / dilation + kernel_size - 1`` (what natten's
``get_pb_start(i) + ki`` comes to). Here the window is an index table and keys/values are
gathered with it, so there is no loop over positions.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn.init import trunc_normal_

__all__ = ["NeighborhoodAttention1D", "na1d_av", "na1d_qk", "neighborhood_indices"]


def _one(
    value: int | tuple[int, ...] | list[int] | bool | None, name: str, default: int | bool
) -> int | bool:
    """natten accepts an int or a 1-tuple per argument (``dilation=None`` means 1)."""
    if value is None:
        return default
    if isinstance(value, (tuple, list)):
        if len(value) != 1:
            raise ValueError(f"Expected `{name}` to be a single value or a 1-tuple but got {value!r}")
        value = value[0]
    return value


def _check(length: int, kernel_size: int, dilation: int) -> None:
    if kernel_size <= 1:
        raise ValueError(f"Kernel size must be greater than 1, got {kernel_size}.")
    if kernel_size % 2 == 0:
        raise NotImplementedError(
            f"the CPU neighborhood attention supports odd kernel sizes only, got {kernel_size}"
        )
    if dilation < 1:
        raise ValueError(f"Dilation must be a nonnegative integer, got {dilation}.")
    if kernel_size * dilation > length:
        raise ValueError(
            "Input axes must be greater than or equal to the product of kernel size and dilation. "
            f"Got kernel size {kernel_size}, dilation {dilation}, but dimension size was {length}."
        )


def neighborhood_indices(
    length: int,
    kernel_size: int,
    dilation: int = 1,
    is_causal: bool = False,
    device: torch.device | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """``(keys, rpb_index, valid)``, each ``(length, kernel_size)``: natten's window of every query.

    ``keys[i, k]`` is the k-th key position of query ``i``; ``rpb_index`` its column in
    ``rpb``; ``valid`` is False only for the slots a causal window leaves empty (their
    ``keys`` entry is clamped to a real position so gathering stays in range).
    """
    _check(length, kernel_size, dilation)
    i = torch.arange(length, device=device)
    group, p = i % dilation, i // dilation  # dilation group and position inside it
    group_len = (length - group + dilation - 1) // dilation
    k = torch.arange(kernel_size, device=device)
    if is_causal:
        start = (p - kernel_size + 1).clamp(min=0)
        key_p = start[:, None] + k
        valid = key_p <= p[:, None]
        key_p = torch.minimum(key_p, p[:, None])
    else:
        # equals natten's get_window_start for odd kernel sizes
        start = torch.minimum((p - kernel_size // 2).clamp(min=0), group_len - kernel_size)
        key_p = start[:, None] + k
        valid = torch.ones_like(key_p, dtype=torch.bool)
    keys = key_p * dilation + group[:, None]
    rpb_index = key_p - p[:, None] + kernel_size - 1
    return keys, rpb_index, valid


def na1d_qk(
    query: Tensor,
    key: Tensor,
    kernel_size: int | tuple[int],
    dilation: int | tuple[int] = 1,
    additional_keys: Tensor | None = None,
    is_causal: bool | tuple[bool] | None = False,
    rpb: Tensor | None = None,
) -> Tensor:
    """Attention logits ``(B, H, L, kernel_size)`` from ``query`` / ``key`` ``(B, H, L, head_dim)``.

    ``query`` is expected pre-scaled, as natten's module does; empty causal slots are -inf.
    """
    if additional_keys is not None:
        raise NotImplementedError("`additional_keys` is not supported by the CPU neighborhood attention")
    ks, dil, causal = (
        _one(kernel_size, "kernel_size", 0),
        _one(dilation, "dilation", 1),
        _one(is_causal, "is_causal", False),
    )
    if causal and rpb is not None:
        raise NotImplementedError(
            "Positional biases for causal neighborhood attention is not yet implemented."
        )
    keys, rpb_index, valid = neighborhood_indices(query.shape[2], ks, dil, bool(causal), query.device)
    attn = torch.einsum("bhld,bhlkd->bhlk", query, key[:, :, keys])
    if rpb is not None:
        attn = attn + rpb.to(attn.dtype)[:, rpb_index]
    if causal:
        attn = attn.masked_fill(~valid, float("-inf"))
    return attn


def na1d_av(
    attn: Tensor,
    value: Tensor,
    kernel_size: int | tuple[int],
    dilation: int | tuple[int] = 1,
    additional_values: Tensor | None = None,
    is_causal: bool | tuple[bool] | None = False,
) -> Tensor:
    """Weighted values ``(B, H, L, head_dim)`` from ``attn`` ``(B, H, L, kernel_size)``."""
    if additional_values is not None:
        raise NotImplementedError("`additional_values` is not supported by the CPU neighborhood attention")
    ks, dil, causal = (
        _one(kernel_size, "kernel_size", 0),
        _one(dilation, "dilation", 1),
        _one(is_causal, "is_causal", False),
    )
    keys, _, _ = neighborhood_indices(value.shape[2], ks, dil, bool(causal), value.device)
    return torch.einsum("bhlk,bhlkd->bhld", attn, value[:, :, keys])


class NeighborhoodAttention1D(nn.Module):
    """natten 0.17's ``NeighborhoodAttention1D``: parameters ``qkv``, ``rpb`` (or None), ``proj``.

    Args follow natten 0.17 (``rel_pos_bias`` defaults to False, so there is no ``rpb``
    unless asked for). natten <= 0.15 called the switch ``bias`` (default True); pass
    ``bias=...`` by keyword for that API. ``use_experimental_ops`` is accepted and ignored.

    Example:
        >>> na = NeighborhoodAttention1D(8, num_heads=2, kernel_size=3, rel_pos_bias=True)
        >>> sorted(n for n, _ in na.named_parameters())
        ['proj.bias', 'proj.weight', 'qkv.bias', 'qkv.weight', 'rpb']
        >>> na(torch.zeros(1, 5, 8)).shape
        torch.Size([1, 5, 8])
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        kernel_size: int | tuple[int],
        dilation: int | tuple[int] | None = 1,
        is_causal: bool | tuple[bool] = False,
        rel_pos_bias: bool = False,
        qkv_bias: bool = True,
        qk_scale: float | None = None,
        attn_drop: float = 0.0,
        proj_drop: float = 0.0,
        use_experimental_ops: bool = False,
        *,
        bias: bool | None = None,
    ) -> None:
        super().__init__()
        if bias is not None:
            rel_pos_bias = bias
        ks, dil = int(_one(kernel_size, "kernel_size", 0)), int(_one(dilation, "dilation", 1))
        causal = bool(_one(is_causal, "is_causal", False))
        _check(ks * dil, ks, dil)
        if causal and rel_pos_bias:
            raise NotImplementedError("Causal neighborhood attention is undefined with positional biases.")
        if dim % num_heads:
            raise ValueError(f"Expected `dim` to be divisible by num_heads={num_heads} but got {dim}")
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.scale = qk_scale or self.head_dim**-0.5
        self.kernel_size = (ks,)
        self.dilation = (dil,)
        self.is_causal = (causal,)
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        if rel_pos_bias:
            self.rpb = nn.Parameter(torch.zeros(num_heads, 2 * ks - 1))
            trunc_normal_(self.rpb, std=0.02, mean=0.0, a=-2.0, b=2.0)
        else:
            self.register_parameter("rpb", None)
        self.attn_drop_rate = attn_drop
        self.attn_drop = nn.Dropout(attn_drop)
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(proj_drop)
        self.use_experimental_ops = use_experimental_ops

    def forward(self, x: Tensor) -> Tensor:
        """``x`` ``(B, L, dim)`` -> ``(B, L, dim)``; needs ``L >= kernel_size * dilation``, as natten."""
        if x.dim() != 3:
            raise ValueError(f"NeighborhoodAttention1D expected a rank-3 input tensor; got {x.dim()=}.")
        B, L, C = x.shape
        qkv = self.qkv(x).reshape(B, L, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0] * self.scale, qkv[1], qkv[2]
        attn = na1d_qk(q, k, self.kernel_size, self.dilation, is_causal=self.is_causal, rpb=self.rpb)
        attn = self.attn_drop(attn.softmax(dim=-1))
        out = na1d_av(attn, v, self.kernel_size, self.dilation, is_causal=self.is_causal)
        return self.proj_drop(self.proj(out.permute(0, 2, 1, 3).reshape(B, L, C)))

    def extra_repr(self) -> str:
        return (
            f"head_dim={self.head_dim}, num_heads={self.num_heads}, kernel_size={self.kernel_size}, "
            f"dilation={self.dilation}, is_causal={self.is_causal}, has_bias={self.rpb is not None}"
        )
