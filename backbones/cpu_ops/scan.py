"""Mamba's selective scan (S6) in plain PyTorch, with ``mamba_ssm.selective_scan_fn``'s signature.

The recurrence is ``h_t = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t`` and
``y_t = <C_t, h_t> + D * u_t``, optionally gated by ``silu(z_t)``. Why a loop over time:
the closed form ``h_t = sum_s exp(S_t - S_s) b_s`` (``S`` the running sum of ``delta * A``)
either overflows (``exp(-S_s)`` once ``S`` passes ~-88 in float32, a few steps with
large ``delta``) or, in log space, loses accuracy where the signed terms cancel; the stable
quadratic form needs ``state x T^2`` memory per channel. A loop of one fused multiply-add
and one read-out per step, with the exponentials and inputs precomputed a few steps at a
time, is exact and fast enough for the 50-110 step sequences of the forecasting backbones
(a 1600-sequence, 50-step, d_inner 256 scan: about 1.5 s of one core).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["selective_scan_fn", "selective_scan_ref"]

# The loop streams (batch, dim, state) tensors; keeping them cache-sized (not DRAM-sized) is what
# makes it fast on CPU: sequences are scanned in blocks of at most _BLOCK_ELEMENTS state entries,
# and the step factors are precomputed for at most _CHUNK_ELEMENTS entries (a few steps) at a time.
_BLOCK_ELEMENTS = 1 << 18
_CHUNK_ELEMENTS = 1 << 20


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """float32 for half/bfloat16/float32 (as the CUDA kernels accumulate), float64 kept as is."""
    return torch.promote_types(dtype, torch.float32)


def _time_major(M: Tensor, dim: int, name: str) -> Tensor:
    """B or C as ``(L or 1, batch or 1, dim or 1, N)``: contiguous per-step slices for the loop.

    Accepts the layouts of ``selective_scan_ref``: ``(dim, N)`` (time-invariant),
    ``(batch, N, L)`` (input-dependent, shared by all channels) or ``(batch, G, N, L)``
    (``G`` groups of ``dim // G`` channels).
    """
    if M.is_complex():
        raise NotImplementedError(f"complex `{name}` is not supported by the CPU selective scan")
    if M.dim() == 2:
        return M[None, None]
    if M.dim() == 3:
        return M.permute(2, 0, 1)[:, :, None, :].contiguous()
    if M.dim() == 4:
        groups = M.shape[1]
        if dim % groups:
            raise ValueError(f"Expected `{name}`'s group count to divide dim={dim} but got {groups}")
        return M.repeat_interleave(dim // groups, dim=1).permute(3, 0, 1, 2).contiguous()
    raise ValueError(f"Expected `{name}` to have 2, 3 or 4 dimensions but got shape {tuple(M.shape)}")


def _steps(M: Tensor, s: int, e: int) -> Tensor:
    """Time steps ``s:e`` of a time-major B or C (a time-invariant one has a single step)."""
    return M[s:e] if M.shape[0] > 1 else M


def _read_out(h: Tensor, C_t: Tensor) -> Tensor:
    """``y[b, d] = sum_n h[b, d, n] * C_t[.., n]``; a batched matmul when C is shared by all channels."""
    if C_t.shape[-2] == 1 and C_t.shape[0] == h.shape[0]:
        return torch.matmul(h, C_t.transpose(-1, -2)).squeeze(-1)
    return torch.linalg.vecdot(h, C_t)


def _rows(M: Tensor, r0: int, r1: int) -> Tensor:
    """Sequences ``r0:r1`` of a time-major B or C (one shared by the batch stays whole)."""
    return M[:, r0:r1] if M.shape[1] > 1 else M


def _scan_block(u: Tensor, delta: Tensor, A: Tensor, B_tm: Tensor, C_tm: Tensor) -> tuple[Tensor, Tensor]:
    """The recurrence for a block of sequences: ``(y (rows, dim, L), last state (rows, dim, N))``."""
    rows, dim, length = u.shape
    u_tm = u.permute(2, 0, 1).contiguous()  # (L, rows, dim)
    delta_tm = delta.permute(2, 0, 1).contiguous()
    chunk = max(1, min(length, _CHUNK_ELEMENTS // max(1, rows * dim * A.shape[1])))
    h = u.new_zeros(rows, dim, A.shape[1])
    ys = []
    for s in range(0, length, chunk):
        e = min(length, s + chunk)
        d_c = delta_tm[s:e, :, :, None]
        decay = torch.exp(d_c * A)  # (t, rows, dim, N), contiguous per step
        drive = (d_c * u_tm[s:e, :, :, None]) * _steps(B_tm, s, e)
        C_c = _steps(C_tm, s, e)
        for t in range(e - s):
            h = torch.addcmul(drive[t], decay[t], h)
            ys.append(_read_out(h, C_c[t if C_c.shape[0] > 1 else 0]))
    y = torch.stack(ys, dim=2) if ys else u.new_zeros(rows, dim, 0)
    return y, h


def selective_scan_fn(
    u: Tensor,
    delta: Tensor,
    A: Tensor,
    B: Tensor,
    C: Tensor,
    D: Tensor | None = None,
    z: Tensor | None = None,
    delta_bias: Tensor | None = None,
    delta_softplus: bool = False,
    return_last_state: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """Selective scan; the semantics of ``mamba_ssm``'s ``selective_scan_ref``.

    Args:
        u: input ``(batch, dim, L)``.
        delta: step sizes ``(batch, dim, L)``, before ``delta_bias`` and softplus.
        A: state matrix ``(dim, N)`` (real).
        B, C: ``(dim, N)``, ``(batch, N, L)`` or ``(batch, G, N, L)``.
        D: skip ``(dim,)``; z: gate ``(batch, dim, L)``; delta_bias: ``(dim,)``.
        delta_softplus: apply softplus to ``delta + delta_bias``.
        return_last_state: also return ``h_L`` ``(batch, dim, N)``.

    Returns:
        ``y`` ``(batch, dim, L)`` in ``u``'s dtype (and the last state, in the compute dtype).
    """
    if A.is_complex():
        raise NotImplementedError("complex `A` is not supported by the CPU selective scan")
    dtype_in = u.dtype
    ct = compute_dtype(dtype_in)
    u = u.to(ct)
    delta = delta.to(ct)
    if delta_bias is not None:
        delta = delta + delta_bias[..., None].to(ct)
    if delta_softplus:
        delta = F.softplus(delta)
    batch, dim, length = u.shape
    n_state = A.shape[1]
    A = A.to(ct)
    B_tm = _time_major(B.to(ct), dim, "B")
    C_tm = _time_major(C.to(ct), dim, "C")
    rows = max(1, _BLOCK_ELEMENTS // max(1, dim * n_state))
    ys, hs = [u.new_zeros(0, dim, length)], [u.new_zeros(0, dim, n_state)]
    for r0 in range(0, batch, rows):
        r1 = min(batch, r0 + rows)
        y_blk, h_blk = _scan_block(u[r0:r1], delta[r0:r1], A, _rows(B_tm, r0, r1), _rows(C_tm, r0, r1))
        ys.append(y_blk)
        hs.append(h_blk)
    y, h = (torch.cat(ys[1:]), torch.cat(hs[1:])) if batch else (ys[0], hs[0])
    if D is not None:
        y = y + u * D.to(ct)[:, None]
    if z is not None:
        y = y * F.silu(z.to(ct))
    out = y.to(dtype_in)
    return (out, h) if return_last_state else out


selective_scan_ref = selective_scan_fn
