"""Source values: the form in which StaR Maps hand atom values to the Resin evaluator.

A *source mapping* maps an atom key (``"over(drivable_area)"``, ``"speed"``) to its
values for every point of a batch, all of one common shape:

- ``Probability`` / ``Boolean`` atoms: an array of probabilities in [0, 1];
- ``Density`` atoms: a distribution of arrays, element-wise: :class:`Normal` (mean, std),
  :class:`LogNormal` (mu, sigma of the log), :class:`Exponential` (rate) or
  :class:`Uniform` (low, high); a zero spread (std 0, sigma 0, low == high) is a point mass;
- ``Number`` atoms: an array of numbers;
- ``Categorical`` sources ``{a, b, c}``: one array of probabilities per category atom
  (``"a"``, ``"b"``, ``"c"``), summing to 1 at every point.

Arrays may be numpy arrays or torch tensors (the evaluator keeps the array library
and device of its inputs). Each distribution's :meth:`cdf` works on either, and on
torch it is differentiable in the parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

__all__ = ["Normal", "LogNormal", "Exponential", "Uniform", "DISTRIBUTIONS", "SourceValues", "is_distribution"]

_SQRT1_2 = 1.0 / math.sqrt(2.0)


def _lib(*xs: Any) -> Any:
    """torch if any argument is a tensor, else numpy (torch is never imported here)."""
    for x in xs:
        if type(x).__module__.startswith("torch"):
            import torch

            return torch
    import numpy as np

    return np


def _ndtr(lib: Any, z: Any) -> Any:
    if lib.__name__ == "torch":
        return 0.5 * lib.erfc(-z * _SQRT1_2)
    from scipy.special import ndtr

    return ndtr(z)


def _step(lib: Any, point: Any, t: float, inclusive: bool) -> Any:
    """P(X < t) (or <= t) of a point mass at ``point``."""
    hit = (point <= t) if inclusive else (point < t)
    return hit.to(point.dtype if point.is_floating_point() else lib.float64) if lib.__name__ == "torch" \
        else lib.asarray(hit, dtype=float)


def _where(lib: Any, cond: Any, a: Any, b: Any) -> Any:
    return lib.where(cond, a, b)


def _as(lib: Any, x: Any) -> Any:
    if lib.__name__ == "torch":
        return x if isinstance(x, lib.Tensor) else lib.as_tensor(x, dtype=lib.float64)
    return lib.asarray(x, dtype=float)


class Normal(NamedTuple):
    """Normal(mean, std) values of a ``Density`` source, element-wise; std 0 is a point mass."""

    mean: Any
    std: Any

    def cdf(self, t: float, inclusive: bool = False) -> Any:
        """P(X < t) (``inclusive``: P(X <= t)); they differ only for a point mass at t."""
        lib = _lib(self.mean, self.std)
        mean, std = _as(lib, self.mean), _as(lib, self.std)
        positive = std > 0
        safe = _where(lib, positive, std, lib.ones_like(std))
        return _where(lib, positive, _ndtr(lib, (t - mean) / safe), _step(lib, mean + 0 * std, t, inclusive))


class LogNormal(NamedTuple):
    """X = exp(N(mu, sigma)) element-wise (pyresin's ``"lognormal"``: log-space mean and std)."""

    mu: Any
    sigma: Any

    def cdf(self, t: float, inclusive: bool = False) -> Any:
        lib = _lib(self.mu, self.sigma)
        mu, sigma = _as(lib, self.mu), _as(lib, self.sigma)
        if t <= 0:
            return lib.zeros_like(mu + sigma)
        positive = sigma > 0
        safe = _where(lib, positive, sigma, lib.ones_like(sigma))
        # sigma 0: the point exp(mu), compared with t itself (not mu with log t: they can round apart)
        return _where(lib, positive, _ndtr(lib, (math.log(t) - mu) / safe),
                      _step(lib, lib.exp(mu) + 0 * sigma, t, inclusive))


class Exponential(NamedTuple):
    """Exponential(rate) element-wise, rate > 0: P(X < t) = 1 - exp(-rate t) for t > 0."""

    rate: Any

    def cdf(self, t: float, inclusive: bool = False) -> Any:
        lib = _lib(self.rate)
        rate = _as(lib, self.rate)
        if t <= 0:
            return lib.zeros_like(rate)
        return -lib.expm1(-rate * t)


class Uniform(NamedTuple):
    """Uniform(low, high) element-wise; low == high is a point mass."""

    low: Any
    high: Any

    def cdf(self, t: float, inclusive: bool = False) -> Any:
        lib = _lib(self.low, self.high)
        low, high = _as(lib, self.low), _as(lib, self.high)
        width = high - low
        positive = width > 0
        safe = _where(lib, positive, width, lib.ones_like(width))
        ramp = lib.clip((t - low) / safe, 0.0, 1.0)
        return _where(lib, positive, ramp, _step(lib, low + 0 * high, t, inclusive))


#: The distributions a ``Density`` source accepts.
DISTRIBUTIONS: tuple[type, ...] = (Normal, LogNormal, Exponential, Uniform)


def is_distribution(value: Any) -> bool:
    """Whether ``value`` is one of :data:`DISTRIBUTIONS` (a Density source's value)."""
    return isinstance(value, DISTRIBUTIONS)


#: Atom key -> array (Probability, Boolean, Number, one category) or a distribution (Density).
SourceValues = Mapping[str, Any]
