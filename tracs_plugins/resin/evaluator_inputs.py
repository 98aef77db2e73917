"""What the evaluator does to its inputs and chunks, apart from the circuits.

Split out of :mod:`.evaluator` so that module holds only the :class:`~.evaluator.Evaluator`
(plans, checks, the chunked evaluation): telling torch values apart, torch's intra-op
threads around the worker pool, Density parameter checks, the shape of all given sources,
slicing a chunk of points and the agent-class code of each point. Torch is never imported
here (only looked up in ``sys.modules``).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

from tracs_plugins.sources import DISTRIBUTIONS, Exponential, LogNormal, Normal, Uniform

__all__ = ["GENERAL", "is_torch", "torch_intra_op_threads", "distribution_problem", "common_shape", "slice_points",
           "context_codes"]

GENERAL = -1  # plan key for "no specialisation"


def is_torch(value: Any) -> bool:
    return type(value).__module__.startswith("torch")

@contextmanager
def torch_intra_op_threads(n: int) -> Iterator[None]:
    """Set torch's intra-op threads to ``n`` for the block if torch is imported; restore after."""
    torch = sys.modules.get("torch")
    old = torch.get_num_threads() if torch is not None else n
    if old != n:
        torch.set_num_threads(n)  # type: ignore[union-attr]
    try:
        yield
    finally:
        if old != n:
            torch.set_num_threads(old)  # type: ignore[union-attr]


def distribution_problem(value: Any) -> str | None:
    """What is wrong with a Density value's parameters (min/max reductions), or None."""
    def finite(x: Any) -> bool:
        return bool(np.isfinite(np.min(x)) and np.isfinite(np.max(x)))

    if isinstance(value, Normal):
        if not (finite(value.mean) and np.min(value.std) >= 0):
            return "Normal parameters must be finite with std >= 0"
    elif isinstance(value, LogNormal):
        if not (finite(value.mu) and np.min(value.sigma) >= 0 and np.isfinite(np.max(value.sigma))):
            return "LogNormal parameters must be finite with sigma >= 0"
    elif isinstance(value, Exponential):
        if not (np.min(value.rate) > 0 and np.isfinite(np.max(value.rate))):
            return "Exponential rates must be finite and > 0"
    elif isinstance(value, Uniform):
        if not (finite(value.low) and finite(value.high) and np.min(np.subtract(value.high, value.low)) >= 0):
            return "Uniform bounds must be finite with low <= high"
    return None


def common_shape(sources: Mapping[str, Any]) -> tuple[int, ...] | None:
    """Broadcast shape of every given source value, or None if they do not broadcast."""
    shapes = []
    for value in sources.values():
        x = value[0] if isinstance(value, DISTRIBUTIONS) else value
        shapes.append(tuple(getattr(x, "shape", np.shape(x))))
    try:
        return tuple(np.broadcast_shapes(*shapes)) if shapes else None
    except ValueError:
        return None


def slice_points(value: Any, start: int, stop: int) -> Any:
    if isinstance(value, DISTRIBUTIONS):
        return type(value)(*(slice_points(x, start, stop) for x in value))
    return value[start:stop] if np.ndim(value) else value


def context_codes(chunk: dict[str, Any], ctx_keys: list[str], m: int) -> tuple[Any, tuple[int, ...]]:
    """Agent-class code per point (bit i = context atom i) and the codes present; (GENERAL,) if fractional."""
    if not ctx_keys or len(ctx_keys) > 8:  # more than 8 context atoms: no specialisation
        return None, (GENERAL,)
    scalar = all(np.ndim(chunk[k]) == 0 for k in ctx_keys)
    if scalar:
        code = 0
        for i, key in enumerate(ctx_keys):
            v = float(chunk[key])
            if v not in (0.0, 1.0):
                return None, (GENERAL,)
            code |= int(v) << i
        return None, (code,)
    codes = np.zeros(m, dtype=np.uint8)
    for i, key in enumerate(ctx_keys):
        v = chunk[key]
        if np.ndim(v) == 0:
            if float(v) not in (0.0, 1.0):
                return None, (GENERAL,)
            if float(v) == 1.0:
                codes += np.uint8(1 << i)
            continue
        one = np.equal(v, 1)
        if np.count_nonzero(one) + np.count_nonzero(np.equal(v, 0)) != m:  # some value is fractional
            return None, (GENERAL,)
        codes += one.view(np.uint8) << np.uint8(i)
    counts = np.bincount(codes, minlength=1 << len(ctx_keys))
    present = tuple(int(c) for c in np.flatnonzero(counts))
    return codes, present
