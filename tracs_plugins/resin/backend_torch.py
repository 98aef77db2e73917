"""Torch backend: executes a :class:`Tape` out of place, so autograd flows through every
source probability and Normal parameter, on whatever device the inputs live on.

Only imported when an input is a torch tensor: ``import tracs_plugins.resin`` stays torch-free.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch

from tracs_plugins.sources import Normal, is_distribution

from .backend_numpy import refuse_non_normal
from .circuit import Tape

__all__ = ["run_tape"]

_SQRT1_2 = 1.0 / math.sqrt(2.0)


def _cdf(value: Normal, threshold: float, inclusive: bool) -> torch.Tensor:
    mean, std = value.mean, value.std
    positive = std > 0
    # std == 0 is a point mass: the step function, and no 0/0 (NaN gradients) on that branch.
    z = (threshold - mean) / torch.where(positive, std, torch.ones_like(std))
    phi = 0.5 * torch.erfc(-z * _SQRT1_2)
    step = (mean <= threshold) if inclusive else (mean < threshold)
    return torch.where(positive, phi, step.to(phi.dtype))


def _moments(value: Any, key: str) -> tuple[torch.Tensor, torch.Tensor]:
    if isinstance(value, Normal):
        return value.mean, value.std
    refuse_non_normal(value, key)
    value = torch.as_tensor(value)
    return value.to(torch.float64) if not value.is_floating_point() else value, torch.zeros_like(
        value, dtype=value.dtype if value.is_floating_point() else torch.float64)


def run_tape(tape: Tape, env: Mapping[str, Any], dtype: torch.dtype) -> list[Any]:
    """Run ``tape`` on whole tensors (broadcasting as torch does); returns the output values."""
    slots: list[Any] = [None] * tape.n_registers
    slots.extend(env[key] for key in tape.inputs)
    slots.extend(tape.constants)
    for ins in tape.code:
        if ins.op == "pair":
            _, key, other, inclusive = ins.leaf  # type: ignore[misc]
            (ma, sa), (mb, sb) = _moments(env[key], key), _moments(env[other], other)
            # P(a < b) = P(a - b < 0) for independent Normals (a Number is a point mass)
            slots[ins.out] = _cdf(Normal(ma - mb, torch.sqrt(sa * sa + sb * sb)), 0.0, inclusive)
        elif ins.op == "cum":
            _, key, threshold, inclusive = ins.leaf  # type: ignore[misc]
            value = env[key]
            if isinstance(value, Normal):
                slots[ins.out] = _cdf(value, threshold, inclusive)
            elif is_distribution(value):
                slots[ins.out] = value.cdf(threshold, inclusive).to(dtype)
            else:
                slots[ins.out] = ((value <= threshold) if inclusive else (value < threshold)).to(dtype)
        elif ins.op == "mul":
            slots[ins.out] = slots[ins.a] * slots[ins.b]
        elif ins.op == "add":
            slots[ins.out] = slots[ins.a] + slots[ins.b]
        else:
            slots[ins.out] = slots[ins.a] - slots[ins.b]
    return [slots[o] for o in tape.outputs]
