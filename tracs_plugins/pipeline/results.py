"""Per-scenario TraCS results: one row per focal agent, merged across ranks (aggregated by
:class:`~tracs_plugins.pipeline.run_result.RunResult`).

The callback keeps its results as rows (not as running metric sums) because under DDP
``DistributedSampler`` pads the split with duplicate scenarios: rows can be gathered,
de-duplicated by scenario id and only then reduced, so a 2-process run gives exactly
the numbers of a 1-process run. The same rows are the per-scenario parquet file.

Columns of :class:`ScenarioResults`:

- ``scenario_id``, ``track_id``, ``agent_class`` (class name): one value per row;
- ``p_base``, ``p_symbolic``, ``p_fused``: ``[N, K]`` mode probabilities;
- ``min_point_probability``: ``[N, K]`` the least compliant state's P(C) per mode;
- ``trust`` (the trust head's score, NaN with a fixed ``w``) and ``gate`` (the ``w``
  passed to the fusion);
- ``base_<metric>`` / ``tracs_<metric>`` per-scenario metric values, e.g.
  ``base_bMinADE1``, ``tracs_minFDE6`` (absent on splits without ground truth).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_replace_from, atomic_write_bytes

__all__ = ["ScenarioResults", "write_submission"]


@dataclass
class ScenarioResults:
    """Column-oriented per-scenario results (see the module docstring for the columns)."""

    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        lengths = {name: len(col) for name, col in self.columns.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"Expected every column to have the same length but got {lengths}")

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def metric_names(self) -> list[str]:
        """Metric names present in both arms (``bMinADE1``, ...), in column order."""
        base = [c[len("base_") :] for c in self.columns if c.startswith("base_")]
        return [m for m in base if f"tracs_{m}" in self.columns]

    @classmethod
    def concat(cls, parts: Sequence[ScenarioResults]) -> ScenarioResults:
        """Rows of all ``parts`` in order; parts must share their columns (empty parts are skipped)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls()
        names = list(parts[0].columns)
        for i, part in enumerate(parts[1:], start=1):
            if list(part.columns) != names:
                raise ValueError(
                    f"Expected part {i} to have columns {names} but got {list(part.columns)}; "
                    "were the parts produced with different settings (ks, ground truth)?"
                )
        return cls({n: np.concatenate([p.columns[n] for p in parts], axis=0) for n in names})

    def take(self, index: np.ndarray) -> ScenarioResults:
        return ScenarioResults({n: c[index] for n, c in self.columns.items()})

    def deduplicated(self) -> ScenarioResults:
        """The first row of every (scenario_id, track_id): drops DistributedSampler's padding."""
        if not len(self):
            return self
        keys = np.char.add(np.char.add(self["scenario_id"].astype(str), "\x1f"), self["track_id"].astype(str))
        _, first = np.unique(keys, return_index=True)
        return self.take(np.sort(first))

    def sorted(self) -> ScenarioResults:
        """Rows ordered by scenario id, so files do not depend on batch or rank order."""
        if not len(self):
            return self
        order = np.lexsort((self["track_id"].astype(str), self["scenario_id"].astype(str)))
        return self.take(order)

    # -- parquet ---------------------------------------------------------------------------
    def to_arrow(self) -> Any:
        import pyarrow as pa

        arrays, names = [], []
        for name, col in self.columns.items():
            if col.ndim == 2:
                flat = pa.array(np.ascontiguousarray(col, dtype=np.float64).reshape(-1))
                arrays.append(pa.FixedSizeListArray.from_arrays(flat, col.shape[1]))
            elif col.dtype.kind in "OUS":
                arrays.append(pa.array(col.astype(str).tolist(), type=pa.string()))
            else:
                arrays.append(pa.array(col))
            names.append(name)
        return pa.Table.from_arrays(arrays, names=names)

    def write_parquet(self, path: str | Path) -> Path:
        """Write atomically (a reader sees the old file or the new one, never half)."""
        import pyarrow.parquet as pq

        buffer = io.BytesIO()
        pq.write_table(self.to_arrow(), buffer)
        atomic_write_bytes(path, buffer.getvalue())
        return Path(path)

    @classmethod
    def read_parquet(cls, path: str | Path) -> ScenarioResults:
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowInvalid) as exc:
            raise ValueError(f"{path}: not a readable results parquet ({exc}); re-run `tracs test`") from exc
        columns: dict[str, np.ndarray] = {}
        for name in table.column_names:
            col = table.column(name).combine_chunks()
            if pa.types.is_fixed_size_list(col.type):
                width = col.type.list_size
                columns[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(-1, width)
            elif pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
                columns[name] = np.asarray(col.to_pylist(), dtype=object)
            else:
                columns[name] = col.to_numpy(zero_copy_only=False)
        return cls(columns)


def write_submission(
    path: str | Path,
    scenario_id: Sequence[str],
    track_id: Sequence[str],
    trajectories: np.ndarray,
    probabilities: np.ndarray,
) -> Path:
    """An AV2 challenge submission parquet (av2's ``ChallengeSubmission``) of the given predictions.

    ``trajectories`` is ``[N, K, 60, 2]``; ``probabilities`` ``[N, K]`` (renormalised
    in float64 so av2's sum check holds after float32 storage). Written atomically.
    """
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    probs = np.asarray(probabilities, dtype=np.float64)
    probs = probs / probs.sum(axis=1, keepdims=True)
    traj = np.asarray(trajectories, dtype=np.float64)
    predictions = {
        str(s): (probs[i], {str(t): traj[i]}) for i, (s, t) in enumerate(zip(scenario_id, track_id, strict=True))
    }
    submission = ChallengeSubmission(predictions)
    atomic_replace_from(path, submission.to_parquet)
    return Path(path)
