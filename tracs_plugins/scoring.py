"""Point probabilities -> trajectory scores -> fused mode probabilities (eqs. 3 and 4).

Equation 3 (geometric mean, normalised over the K modes)::

    p_sym[k] ∝ exp( mean_t log P(C | x_t) )

Equation 4 (log-linear opinion pool, symbolic term centred on the uniform baseline)::

    p_fused[k] ∝ exp( log p_neural[k] + w · (log p_sym[k] - log(1/K)) )

Both are computed in log space with ``logsumexp`` so no intermediate under- or
overflows; both take numpy arrays (returned as numpy) or torch tensors (returned on
the same device, differentiable in their float inputs and in ``w``).

The paper writes eq. 3 with ``1/N Σ_n``; the sum runs over the T states of the
trajectory (N is the StaR Map sample count elsewhere), so here it is the mean over T.

>>> import numpy as np
>>> scores = trajectory_scores(np.array([[[1.0, 1.0], [0.5, 0.5]]]))
>>> np.round(scores, 4).tolist()
[[0.6667, 0.3333]]
>>> fuse(np.array([[0.5, 0.5]]), scores, w=0.0).tolist()
[[0.5, 0.5]]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from tracs_plugins.metrics.checks import (
    OnUnnormalized,
    as_tensor,
    check_finite,
    check_probabilities,
    check_shape,
)

__all__ = ["DEFAULT_EPS", "trajectory_compliance", "trajectory_log_scores", "trajectory_scores", "fuse_logits", "fuse", "scores_one_row"]

#: Clamp of P(C) before the log in eq. 3: a fully violated state contributes log(1e-6) ≈ -13.8.
DEFAULT_EPS = 1e-6

#: Floor on p_symbolic inside eq. 4, far below any eq. 3 output (≥ DEFAULT_EPS / K), so
#: an exact 0 from elsewhere gives a large finite penalty instead of -inf / NaN.
_FUSE_FLOOR = 1e-30

_MIN, _MAX, _SUM = np.minimum.reduce, np.maximum.reduce, np.add.reduce


def _back(t: torch.Tensor, was_numpy: bool) -> Any:
    return t.detach().cpu().numpy() if was_numpy else t


def _mean_log(point_probability: Any, eps: float, valid: Any | None) -> tuple[torch.Tensor, bool]:
    """``mean_t log max(P, eps)`` ``[B, K]`` (over the valid states), eq. 3 before its normalisation."""
    if not 0.0 < eps < 1.0:
        raise ValueError(f"Expected `eps` to be in (0, 1) but got {eps}")
    p, was_numpy = as_tensor(point_probability, "point_probability")
    check_shape(p, "point_probability", 3, "[B, K, T]")
    lo, hi = (float(v) for v in torch.aminmax(p.detach())) if p.numel() else (0.0, 0.0)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        check_finite(p, "point_probability")
    if lo < -1e-6 or hi > 1 + 1e-6:
        raise ValueError(
            f"Expected `point_probability` to be in [0, 1] but got values in [{lo:.6g}, {hi:.6g}]"
        )
    log_p = p.clamp(min=eps, max=1.0).log_()  # clamp copies, so the in-place log is safe
    if valid is None:
        mean_log = log_p.mean(dim=-1)
    else:
        v, _ = as_tensor(valid, "valid")
        v = v.to(device=p.device, dtype=p.dtype)
        if v.ndim == 2:
            v = v.unsqueeze(1)
        v = v.expand_as(p)
        counts = v.sum(dim=-1)
        if bool((counts == 0).any()):
            raise ValueError("Expected `valid` to mark at least one state per mode but got a mode with none")
        mean_log = (log_p * v).sum(dim=-1) / counts
    return mean_log, was_numpy


def trajectory_log_scores(point_probability: Any, eps: float = DEFAULT_EPS, valid: Any | None = None) -> Any:
    """Normalised log symbolic scores ``log p_sym`` ``[B, K]`` from P(C) ``[B, K, T]``.

    Args:
        point_probability: P(C | x_t) per state, in [0, 1] (values up to 1e-6 outside are clipped).
        eps: clamp ``P >= eps`` before the log (``0 < eps < 1``); sets how hard one
            violating state pulls the geometric mean down.
        valid: optional ``[B, K, T]`` (or ``[B, T]``) bool; the mean runs over valid
            states only (each mode needs at least one).
    """
    mean_log, was_numpy = _mean_log(point_probability, eps, valid)
    log_scores = mean_log - torch.logsumexp(mean_log, dim=-1, keepdim=True)
    return _back(log_scores, was_numpy)


def trajectory_compliance(point_probability: Any, eps: float = DEFAULT_EPS, valid: Any | None = None) -> Any:
    """Eq. 3 before the normalisation over modes, ``exp(mean_t log max(P, eps))`` ``[B, K]``.

    The geometric mean of a trajectory's P(C) on its own (a trajectory whose states all have
    P = 0.5 scores 0.5): how compliant one candidate is, not how it ranks against the others
    (``tracs rules audit`` judges recorded futures by it). Arguments as :func:`trajectory_log_scores`.
    """
    mean_log, was_numpy = _mean_log(point_probability, eps, valid)
    return _back(mean_log.exp(), was_numpy)


def trajectory_scores(point_probability: Any, eps: float = DEFAULT_EPS, valid: Any | None = None) -> Any:
    """Symbolic mode probabilities ``p_sym`` ``[B, K]`` (eq. 3), rows summing to 1.

    See :func:`trajectory_log_scores` for the arguments.
    """
    log_scores = trajectory_log_scores(point_probability, eps=eps, valid=valid)
    return np.exp(log_scores) if isinstance(log_scores, np.ndarray) else log_scores.exp()


def _weight(w: Any, batch: int, like: torch.Tensor) -> torch.Tensor:
    """``w`` as a ``[B, 1]`` tensor (scalar or per-scenario ``[B]``)."""
    wt = w if isinstance(w, torch.Tensor) else torch.as_tensor(np.asarray(w, dtype=np.float64))
    wt = wt.to(device=like.device, dtype=like.dtype)
    if wt.ndim == 0:
        wt = wt.expand(batch)
    if wt.ndim == 2 and wt.shape[-1] == 1:
        wt = wt[:, 0]
    if wt.ndim != 1 or wt.shape[0] != batch:
        raise ValueError(
            f"Expected `w` to be a scalar or of shape [B]=[{batch}] but got shape {tuple(wt.shape)}"
        )
    check_finite(wt, "w")
    return wt.unsqueeze(-1)


def fuse_logits(
    p_neural: Any,
    p_symbolic: Any,
    w: Any,
    *,
    on_unnormalized: OnUnnormalized = "raise",
) -> Any:
    """Unnormalised log-pool ``log p_neural + w (log p_sym - log(1/K))`` ``[B, K]`` (eq. 4).

    The centring term ``w·log K`` is the same for every mode of a row, so it cancels in
    the normalisation of :func:`fuse`; it is kept here so these logits are the paper's.
    Modes with ``p_neural = 0`` get ``-inf`` (the pool never revives a mode the backbone
    ruled out); ``p_symbolic`` is floored at 1e-30 so a symbolic 0 is a large finite penalty.
    """
    pn, was_numpy = as_tensor(p_neural, "p_neural")
    ps, _ = as_tensor(p_symbolic, "p_symbolic")
    check_shape(pn, "p_neural", 2, "[B, K]")
    if tuple(ps.shape) != tuple(pn.shape):
        raise ValueError(
            f"Expected `p_symbolic` to be of shape {tuple(pn.shape)} like `p_neural` but got {tuple(ps.shape)}"
        )
    ps = ps.to(device=pn.device, dtype=torch.promote_types(pn.dtype, ps.dtype))
    pn = pn.to(ps.dtype)
    pn = check_probabilities(pn, "p_neural", on_unnormalized=on_unnormalized)
    ps = check_probabilities(ps, "p_symbolic", on_unnormalized=on_unnormalized)
    batch, k = pn.shape
    wt = _weight(w, batch, pn)
    centred = ps.clamp(min=_FUSE_FLOOR).log() - math.log(1.0 / k)
    # w * centred is finite everywhere; log(0) = -inf only enters through p_neural.
    logits = pn.log() + wt * centred
    return _back(logits, was_numpy)


def fuse(
    p_neural: Any,
    p_symbolic: Any,
    w: Any,
    *,
    on_unnormalized: OnUnnormalized = "raise",
) -> Any:
    """Fused mode probabilities ``[B, K]`` (eq. 4), rows summing to 1.

    Args:
        p_neural: backbone mode probabilities ``[B, K]``.
        p_symbolic: TraCS scores ``[B, K]`` (e.g. from :func:`trajectory_scores`).
        w: fusion weight, a scalar or one per scenario ``[B]`` (the trust gate gives 0/1).
        on_unnormalized: rows not summing to 1: ``"raise"`` or ``"renormalize"`` (warns).

    ``w = 0`` returns ``p_neural`` (up to rounding) and uniform ``p_symbolic`` returns it
    for every ``w``. K is taken from the data.
    """
    logits = fuse_logits(p_neural, p_symbolic, w, on_unnormalized=on_unnormalized)
    if isinstance(logits, np.ndarray):
        t = torch.from_numpy(logits)
        return torch.softmax(t, dim=-1).numpy()
    return torch.softmax(logits, dim=-1)


def scores_one_row(
    point: np.ndarray, p_neural: np.ndarray, weight: float | None, eps: float
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Eq. 3 (and eq. 4 with a weight ``w``) for one scenario's ``[K, T]`` P(C), in NumPy.

    For per-frame callers (:class:`~tracs_plugins.stream.ComplianceStream`): the formulas of
    :func:`trajectory_scores` and :func:`fuse` on one row, without their tensor checks (a few
    hundred microseconds on ``[1, 6]``, more than the arithmetic). Inputs those checks would
    reject or renormalise (P(C) outside [0, 1] or not finite; mode probabilities not summing
    to 1) go through the checked functions, for their errors and warnings. Same numbers up
    to rounding (~1e-16). Returns ``[K]`` tensors: the TraCS scores and the fused
    probabilities (None without a weight).
    """
    k, t = point.shape
    if not (k and t and _MIN(point, axis=None) >= -1e-6 and _MAX(point, axis=None) <= 1 + 1e-6):  # NaN fails too
        symbolic = trajectory_scores(torch.from_numpy(point)[None], eps=eps)[0]
        ps = symbolic.numpy()
    else:
        log_p = np.maximum(point, eps)
        np.minimum(log_p, 1.0, out=log_p)
        np.log(log_p, out=log_p)
        mean_log = _SUM(log_p, axis=1)
        mean_log /= t
        top = _MAX(mean_log)
        shifted = mean_log - top
        ps = np.exp(shifted - np.log(_SUM(np.exp(shifted))))
        symbolic = torch.from_numpy(ps)
    if weight is None:
        return symbolic, None
    pn = p_neural
    if not (len(pn) == k and abs(_SUM(pn) - 1.0) <= 1e-4 and _MIN(pn) >= 0 and _MAX(pn) <= 1 + 1e-4):
        wt = torch.as_tensor(weight, dtype=torch.float64).expand(1)
        return symbolic, fuse(torch.from_numpy(np.array(pn))[None], symbolic[None], wt,
                              on_unnormalized="renormalize")[0]
    if not math.isfinite(weight):
        raise ValueError(f"Expected `w` to be finite but got {weight}")
    if _MIN(pn) > 0:
        log_pn = np.log(pn)
    else:  # the pool never revives a mode the backbone ruled out: log 0 = -inf
        with np.errstate(divide="ignore"):
            log_pn = np.log(pn)
    logits = np.maximum(ps, _FUSE_FLOOR)
    np.log(logits, out=logits)
    logits -= math.log(1.0 / k)
    logits *= weight
    logits += log_pn
    logits -= _MAX(logits)
    np.exp(logits, out=logits)
    logits /= _SUM(logits)
    return symbolic, torch.from_numpy(logits)
