"""Input checks shared by the metrics and the scoring functions.

Every message follows one pattern, "Expected `name` to be ... but got ...", and says
which rows are wrong, so a bad batch from a backbone adapter is found at once.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal

import numpy as np
import torch

__all__ = [
    "OnUnnormalized",
    "as_tensor",
    "check_finite",
    "check_probabilities",
    "check_shape",
]

#: What to do with probability rows that do not sum to 1.
OnUnnormalized = Literal["raise", "renormalize"]

_MAX_LISTED = 5


def as_tensor(x: Any, name: str) -> tuple[torch.Tensor, bool]:
    """``x`` as a floating tensor and whether it came in as numpy (to convert back)."""
    if isinstance(x, torch.Tensor):
        t = x
        was_numpy = False
    elif isinstance(x, np.ndarray | np.generic | list | tuple | float | int):
        t = torch.as_tensor(np.asarray(x))
        was_numpy = True
    else:
        raise TypeError(f"Expected `{name}` to be a torch.Tensor or numpy array but got {type(x).__name__}")
    if not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    return t, was_numpy


def _rows(mask: torch.Tensor) -> str:
    """A short text listing the first offending batch rows."""
    idx = torch.nonzero(mask.reshape(mask.shape[0], -1).any(dim=-1)).flatten().tolist()
    more = f" (and {len(idx) - _MAX_LISTED} more)" if len(idx) > _MAX_LISTED else ""
    return f"rows {idx[:_MAX_LISTED]}{more}"


def check_shape(t: torch.Tensor, name: str, ndim: int, layout: str) -> None:
    """Raise unless ``t`` has ``ndim`` dimensions (``layout`` names them for the message)."""
    if t.ndim != ndim:
        raise ValueError(f"Expected `{name}` to be of shape {layout} but got shape {tuple(t.shape)}")


def check_finite(t: torch.Tensor, name: str) -> None:
    """Raise if ``t`` holds NaN or infinite values, naming the batch rows.

    Fast path: the sum of finite values is finite unless it overflows, and any NaN or
    inf makes it non-finite; only then is the element-wise check (with rows) run.
    """
    if t.numel() == 0 or bool(torch.isfinite(t.sum())):
        return
    bad = ~torch.isfinite(t)
    if bool(bad.any()):
        raise ValueError(
            f"Expected `{name}` to be finite but got NaN/inf values in {_rows(bad)}; "
            "check the backbone output or the ground truth for these scenarios"
        )


def check_probabilities(
    p: torch.Tensor,
    name: str = "probabilities",
    *,
    on_unnormalized: OnUnnormalized = "raise",
    atol: float = 1e-4,
) -> torch.Tensor:
    """Check ``[B, K]`` probabilities: finite, in [0, 1], rows summing to 1 within ``atol``.

    Rows that miss the sum raise, or with ``on_unnormalized="renormalize"`` are divided
    by their sum with a warning. Rows within ``atol`` are returned unchanged, so results
    stay bit-comparable with AV2's own functions (which do not renormalise by default).
    """
    if on_unnormalized not in ("raise", "renormalize"):
        raise ValueError(
            f"Expected `on_unnormalized` to be one of ['raise', 'renormalize'] but got {on_unnormalized!r}"
        )
    check_finite(p, name)
    negative = p < 0
    if bool(negative.any()):
        raise ValueError(f"Expected `{name}` to be non-negative but got negative values in {_rows(negative)}")
    sums = p.sum(dim=-1)
    off = (sums - 1).abs() > atol
    if bool(off.any()):
        if on_unnormalized == "raise" or bool((sums[off] <= 0).any()):
            shown = sums[off][:_MAX_LISTED].tolist()
            raise ValueError(
                f"Expected `{name}` to sum to 1 over the last dimension (atol={atol}) but got sums "
                f"{[round(s, 6) for s in shown]} in {_rows(off)}; pass on_unnormalized='renormalize' "
                "to divide by the sum, or apply softmax to logits first"
            )
        warnings.warn(
            f"`{name}` rows do not sum to 1 in {_rows(off)}; renormalising them", UserWarning, stacklevel=3
        )
        p = torch.where(off.unsqueeze(-1), p / sums.unsqueeze(-1), p)
    above = p > 1 + atol
    if bool(above.any()):
        raise ValueError(f"Expected `{name}` to be at most 1 but got larger values in {_rows(above)}")
    return p
