"""The contract between ``BackboneWrapper.test_step`` and ``TraCSCallback``: what a test step returns."""

from __future__ import annotations

from typing import Any

from tracs_plugins.contracts import Forecast, GroundTruth

__all__ = ["unpack_test_output"]


def unpack_test_output(outputs: Any, batch_idx: int) -> tuple[Forecast, GroundTruth | None, Any]:
    """``(forecast, truth, batch)`` of a test step's output (a ``Forecast`` alone, or the wrapper's dict);
    a TypeError saying what to do for anything else."""
    if isinstance(outputs, Forecast):
        return outputs, None, None
    if not isinstance(outputs, dict) or not isinstance(outputs.get("forecast"), Forecast):
        got = type(outputs).__name__ if not isinstance(outputs, dict) else f"dict with keys {sorted(outputs)}"
        raise TypeError(
            f"TraCSCallback: test batch {batch_idx}: expected `test_step` to return "
            f"{{'forecast': Forecast, 'truth': GroundTruth | None, 'batch': dict}} but got {got}; "
            "wrap the backbone in `BackboneWrapper`"
        )
    truth = outputs.get("truth")
    if truth is not None and not isinstance(truth, GroundTruth):
        raise TypeError(f"TraCSCallback: test batch {batch_idx}: `truth` must be a GroundTruth or None")
    return outputs["forecast"], truth, outputs.get("batch")
