"""Per-scenario TraCS results: one row per focal agent, merged across ranks, aggregated.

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
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_replace_from, atomic_write_bytes, atomic_write_text
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = [
    "ScenarioResults",
    "aggregate_metrics",
    "write_metrics_files",
    "write_submission",
]


#: The two arms of the comparison (Table 1's Base and +TraCS columns).
ARMS: tuple[str, ...] = ("base", "tracs")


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


def aggregate_metrics(
    results: ScenarioResults, classes: Sequence[str] = AGENT_CLASSES
) -> dict[str, float]:
    """Table-level numbers from per-scenario rows (after de-duplication).

    Keys: ``"<arm>/<metric>/<group>"`` with arm ``base`` or ``tracs``, metric e.g.
    ``bMinADE1``, group ``overall``, a class name, or ``balanced``; the group means are
    :func:`tracs_plugins.metrics.functional.class_summary` (the one definition the
    ``ForecastMetrics`` class also uses: a class without scenarios is NaN and left out
    of the balanced mean). Further keys: ``"delta_pct/<metric>/<group>"`` (relative
    change of +TraCS vs Base, percent), ``"count/<group>"`` (scenarios scored) and
    ``"gate_rate/<group>"`` (share of scenarios whose fusion weight is > 0).
    """
    import torch

    from tracs_plugins.metrics.functional import class_summary

    out: dict[str, float] = {}
    if not len(results):
        return out
    names = results["agent_class"].astype(str)
    index = np.array([AGENT_CLASSES.index(n) if n in AGENT_CLASSES else -1 for n in names], dtype=np.int64)
    agent_class = torch.from_numpy(index)
    gate = torch.from_numpy((results["gate"].astype(np.float64) > 0).astype(np.float64))
    rates = class_summary({"gate_rate": gate}, agent_class, classes)
    out["count/overall"] = float(len(results))
    for c in classes:
        out[f"count/{c}"] = float((index == AGENT_CLASSES.index(c)).sum())
    for group in ["overall", *classes, "balanced"]:
        out[f"gate_rate/{group}"] = float(rates[f"gate_rate/{group}"])
    metrics = results.metric_names
    if not metrics:
        return out
    for arm in ARMS:
        per_scenario = {m: torch.from_numpy(results[f"{arm}_{m}"].astype(np.float64)) for m in metrics}
        for key, value in class_summary(per_scenario, agent_class, classes).items():
            out[f"{arm}/{key}"] = float(value)
    for m in metrics:
        for group in ["overall", *classes, "balanced"]:
            base, tracs = out[f"base/{m}/{group}"], out[f"tracs/{m}/{group}"]
            ok = math.isfinite(base) and math.isfinite(tracs) and base != 0.0
            out[f"delta_pct/{m}/{group}"] = 100.0 * (tracs - base) / base if ok else math.nan
    return out


def write_metrics_files(metrics: Mapping[str, float], out_dir: str | Path) -> list[Path]:
    """``metrics.json`` (flat key -> value) and ``metrics.csv`` (arm, metric, group, value)."""
    out_dir = Path(out_dir)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
    json_path, csv_path = out_dir / "metrics.json", out_dir / "metrics.csv"
    atomic_write_text(json_path, json.dumps(clean, indent=2, sort_keys=True) + "\n")
    lines = ["arm,metric,group,value"]
    for key in sorted(metrics):
        parts = key.split("/")
        arm, metric, group = (parts + ["", ""])[:3] if len(parts) < 3 else parts[:3]
        if len(parts) == 2:  # count/<group>, gate_rate/<group>
            arm, metric, group = "", parts[0], parts[1]
        lines.append(f"{arm},{metric},{group},{metrics[key]!r}")
    atomic_write_text(csv_path, "\n".join(lines) + "\n")
    return [json_path, csv_path]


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
