"""The scoring pool: a batch split into worker jobs comes back whole, in order, or fails."""

from __future__ import annotations

from concurrent.futures import Future

import numpy as np
import pytest

from tracs_plugins.pipeline.forecast_io import slice_arrays
from tracs_plugins.pipeline.scoring_pool import SymbolicBatch, _gather


def test_split_batch_parts_are_gathered_in_order_or_fail() -> None:
    """A batch scored as several worker jobs comes back as one batch, rows in submission order."""
    def batch(rows: list[float]) -> SymbolicBatch:
        r = np.asarray(rows)
        return SymbolicBatch(np.stack([r, 1 - r], 1), np.stack([r, r], 1), np.stack([r, r], 1))

    parts = [Future(), Future(), Future()]
    out = _gather(parts)
    parts[2].set_result(batch([0.5]))  # later parts may finish first
    parts[0].set_result(batch([0.1, 0.2]))
    assert not out.done()
    parts[1].set_result(batch([0.3]))
    np.testing.assert_array_equal(out.result().symbolic[:, 0], [0.1, 0.2, 0.3, 0.5])
    failing = [Future(), Future()]
    out = _gather(failing)
    failing[0].set_result(batch([0.1]))
    failing[1].set_exception(RuntimeError("worker died"))
    with pytest.raises(RuntimeError, match="worker died"):
        out.result()
    arrays = {"scenario_id": ["a", "b", "c"], "trajectories": np.arange(3), "other_agents": (np.arange(3), np.arange(3))}
    part = slice_arrays(arrays, slice(1, 3))
    assert part["scenario_id"] == ["b", "c"] and part["trajectories"].tolist() == [1, 2]
    assert [a.tolist() for a in part["other_agents"]] == [[1, 2], [1, 2]]
