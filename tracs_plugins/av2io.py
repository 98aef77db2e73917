"""The one reader of AV2 scenario folders: the scenario parquet's columns and the map JSON.

``<root>/<split>/<scenario_id>/{scenario_<id>.parquet, log_map_archive_*.json}`` is the
layout of real AV2 and of the folders :mod:`tracs_plugins.sim` writes. Everything that
reads those files goes through here, so every consumer sees the same rows, the same
map and the same one-line errors naming the file:

- :func:`tracs_plugins.scene.load_scene` builds av2's own objects (``ArgoverseScenario``,
  ``ArgoverseStaticMap``) from a :class:`ScenarioTable` and a :class:`MapFile`;
- :func:`tracs_plugins.pipeline.features.extract_features` builds the model's
  agent-centric tensors from the same two, without any av2 object.

av2's loaders (``load_argoverse_scenario_parquet``, ``ArgoverseStaticMap.from_json``)
stay the reference: the tests check that what is built here equals theirs.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.errors import TracsError

__all__ = ["SceneError", "ScenarioTable", "MapFile", "find_scenario_files", "read_scenario_table", "read_map_file"]

#: Per-state columns of an AV2 scenario parquet.
STATE_COLUMNS: tuple[str, ...] = (
    "track_id", "object_type", "object_category", "timestep", "position_x", "position_y",
    "heading", "velocity_x", "velocity_y", "observed",
)  # fmt: skip
#: Per-scenario columns (constant over the rows).
SCENARIO_COLUMNS: tuple[str, ...] = (
    "scenario_id", "focal_track_id", "city", "start_timestamp", "end_timestamp", "num_timestamps",
)  # fmt: skip
#: Top-level keys every AV2 map JSON has.
MAP_KEYS: frozenset[str] = frozenset({"lane_segments", "drivable_areas", "pedestrian_crossings"})


class SceneError(TracsError, ValueError):
    """A scenario folder that cannot be loaded; the message names the file and the fix."""


def find_scenario_files(scenario_dir: str | Path) -> tuple[Path, Path]:
    """The scenario parquet and map JSON of one scenario folder, with clear errors."""
    scenario_dir = Path(scenario_dir)
    if not scenario_dir.is_dir():
        raise SceneError(f"{scenario_dir}: not a directory; expected an AV2 scenario folder")
    parquets = sorted(scenario_dir.glob("scenario_*.parquet"))
    if not parquets:
        raise SceneError(
            f"{scenario_dir}: no `scenario_<id>.parquet` file; is this an AV2 motion-forecasting scenario folder?"
        )
    maps = sorted(scenario_dir.glob("log_map_archive_*.json"))
    if not maps:
        raise SceneError(f"{scenario_dir}: no `log_map_archive_*.json` map file; every AV2 scenario folder needs its map")
    return parquets[0], maps[0]


@dataclass(frozen=True, eq=False)
class ScenarioTable:
    """The rows of one scenario parquet as NumPy columns, grouped by track.

    Rows are ordered by track id (stable: a track's rows keep their file order), which
    is the order av2's loader gives its tracks; ``first_row`` remembers where each track
    first appeared in the file, for consumers that order agents by appearance.

    Attributes:
        path: the parquet file.
        scenario_id, focal_track_id, city_name, map_id, slice_id: per-scenario values.
        start_timestamp, end_timestamp, num_timestamps: the scenario's time axis (ns).
        track_id, object_type: ``[n]`` strings per row.
        object_category, timestep: ``[n]`` integers per row.
        position, velocity: ``[n, 2]`` float64 per row (global frame, m and m/s).
        heading: ``[n]`` float64 per row (rad).
        observed: ``[n]`` bool per row.
        tracks: ``[U]`` the distinct track ids, sorted; ``track_start``/``track_end`` their row ranges.
        first_row: ``[U]`` each track's first row in file order.
    """

    path: Path
    scenario_id: str
    focal_track_id: str
    city_name: str
    map_id: Any
    slice_id: Any
    start_timestamp: int
    end_timestamp: int
    num_timestamps: int
    track_id: np.ndarray
    object_type: np.ndarray
    object_category: np.ndarray
    timestep: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    observed: np.ndarray
    tracks: np.ndarray
    track_start: np.ndarray
    track_end: np.ndarray
    first_row: np.ndarray

    @property
    def timestamps_ns(self) -> np.ndarray:
        """The scenario's timestamps, as av2 computes them."""
        return np.linspace(self.start_timestamp, self.end_timestamp, num=self.num_timestamps)

    @cached_property
    def row_track(self) -> np.ndarray:
        """``[n]`` index into :attr:`tracks` of every row."""
        return np.repeat(np.arange(len(self.tracks)), self.track_end - self.track_start)

    @cached_property
    def appearance_rank(self) -> np.ndarray:
        """``[U]`` each track's position in first-appearance order (0 = first track in the file)."""
        rank = np.empty(len(self.tracks), dtype=np.int64)
        rank[np.argsort(self.first_row, kind="stable")] = np.arange(len(self.tracks))
        return rank


def read_scenario_table(parquet: str | Path) -> ScenarioTable:
    """The :class:`ScenarioTable` of one AV2 scenario parquet; any defect raises :class:`SceneError`."""
    import pyarrow.parquet as pq

    parquet = Path(parquet)
    try:
        table = pq.read_table(parquet)
        missing = [c for c in (*STATE_COLUMNS, *SCENARIO_COLUMNS) if c not in table.column_names]
        if missing:
            raise KeyError(f"columns {missing} missing")
        if table.num_rows == 0:
            raise ValueError("the scenario table is empty")
        track_id = np.asarray(table.column("track_id").to_pylist(), dtype=str)
        order = np.argsort(track_id, kind="stable")  # av2 groups with pandas' sorted groupby
        sorted_ids = track_id[order]
        tracks, starts = np.unique(sorted_ids, return_index=True)

        def col(name: str, dtype: Any = None) -> np.ndarray:
            values = table.column(name).to_numpy(zero_copy_only=False)[order]
            return values if dtype is None else values.astype(dtype)

        first = table.slice(0, 1).to_pylist()[0]
        return ScenarioTable(
            path=parquet,
            scenario_id=str(first["scenario_id"]),
            focal_track_id=str(first["focal_track_id"]),
            city_name=first["city"],
            map_id=first.get("map_id"),
            slice_id=first.get("slice_id"),
            start_timestamp=first["start_timestamp"],
            end_timestamp=first["end_timestamp"],
            num_timestamps=first["num_timestamps"],
            track_id=sorted_ids,
            object_type=col("object_type", str),
            object_category=col("object_category"),
            timestep=col("timestep", np.int64),
            position=np.stack([col("position_x", np.float64), col("position_y", np.float64)], axis=-1),
            heading=col("heading", np.float64),
            velocity=np.stack([col("velocity_x", np.float64), col("velocity_y", np.float64)], axis=-1),
            observed=col("observed", bool),
            tracks=tracks,
            track_start=starts,
            track_end=np.append(starts[1:], len(sorted_ids)),
            first_row=order[starts],
        )
    except Exception as exc:  # pyarrow raises ArrowInvalid/OSError/KeyError/... for foreign files
        raise SceneError(f"{parquet}: not an AV2 scenario parquet ({type(exc).__name__}: {exc})") from exc


@dataclass(frozen=True, eq=False)
class MapFile:
    """One parsed AV2 map JSON and a digest of its bytes (scenes with equal digests share map work)."""

    path: Path
    json: dict[str, Any]
    digest: str


def read_map_file(map_path: str | Path) -> MapFile:
    """Parse an AV2 map JSON; unreadable files and foreign JSON raise :class:`SceneError`."""
    map_path = Path(map_path)
    try:
        raw = map_path.read_bytes()
        data = json.loads(raw)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SceneError(f"{map_path}: cannot read the map JSON ({exc})") from exc
    if not isinstance(data, dict) or not MAP_KEYS <= set(data):
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise SceneError(f"{map_path}: not an AV2 map JSON, expected keys {sorted(MAP_KEYS)} but found {found}")
    return MapFile(map_path, data, hashlib.blake2b(raw, digest_size=16).hexdigest())
