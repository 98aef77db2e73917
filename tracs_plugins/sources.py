"""Source values: the form in which StaR Maps hand atom values to the Resin evaluator.

A *source mapping* maps an atom key (``"over(drivable_area)"``, ``"speed"``) to its
values for every point of a batch, all of one common shape:

- ``Probability`` / ``Boolean`` atoms: an array of probabilities in [0, 1];
- ``Density`` atoms: a :class:`Normal` of two arrays (mean, std); std 0 is a point mass;
- ``Number`` atoms: an array of numbers.

Arrays may be numpy arrays or torch tensors (the evaluator keeps the array library
and device of its inputs).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

__all__ = ["Normal", "SourceValues"]


class Normal(NamedTuple):
    """Normal(mean, std) values of a ``Density`` source, element-wise."""

    mean: Any
    std: Any


#: Atom key -> array (Probability, Boolean, Number) or Normal (Density).
SourceValues = Mapping[str, Any]
