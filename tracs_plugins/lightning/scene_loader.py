"""A faster :func:`tracs_plugins.scene.load_scene` for the scoring hot path.

av2's ``load_argoverse_scenario_parquet`` slices a pandas DataFrame per track and
builds its ``ObjectState`` objects row by row (about 35 ms for a 58-track scenario
here, more than the StaR Map and the rules together). This loader reads the same
parquet columns once with pyarrow, orders them by track with one argsort and builds
the *same* av2 objects (``ArgoverseScenario``/``Track``/``ObjectState``, tracks in
av2's order), about 8x faster, then finishes exactly like ``load_scene`` (map JSON,
``ArgoverseStaticMap``, the same checks and :class:`SceneError` messages). The result
is a normal :class:`~tracs_plugins.scene.Scene`; ``tests/lightning/test_scene_loader.py``
checks it equals ``load_scene``'s field by field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.scene import DEFAULT_HISTORY_STEPS, Scene, SceneError, find_scenario_files

__all__ = ["load_scene_fast", "read_scenario_parquet"]

_COLUMNS = (
    "track_id", "object_type", "object_category", "timestep", "position_x", "position_y",
    "heading", "velocity_x", "velocity_y", "observed",
)


def read_scenario_parquet(path: Path) -> Any:
    """The ``ArgoverseScenario`` of one parquet, equal to av2's loader's (same objects and order)."""
    import pyarrow.parquet as pq
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        ObjectType,
        Track,
        TrackCategory,
    )

    table = pq.read_table(path)
    missing = [c for c in (*_COLUMNS, "scenario_id", "focal_track_id", "city") if c not in table.column_names]
    if missing:
        raise KeyError(f"columns {missing} missing")
    track_id = np.asarray(table.column("track_id").to_pylist(), dtype=str)
    order = np.argsort(track_id, kind="stable")  # av2 groups with pandas' sorted groupby
    sorted_ids = track_id[order]
    uniques, starts = np.unique(sorted_ids, return_index=True)
    ends = np.append(starts[1:], len(sorted_ids))

    def col(name: str) -> list[Any]:
        return table.column(name).to_numpy(zero_copy_only=False)[order].tolist()

    observed, timestep = col("observed"), col("timestep")
    px, py, heading = col("position_x"), col("position_y"), col("heading")
    vx, vy = col("velocity_x"), col("velocity_y")
    object_type, category = col("object_type"), col("object_category")
    tracks = []
    for tid, start, end in zip(uniques.tolist(), starts.tolist(), ends.tolist(), strict=True):
        states = [
            ObjectState(observed[i], timestep[i], (px[i], py[i]), heading[i], (vx[i], vy[i])) for i in range(start, end)
        ]
        tracks.append(Track(tid, states, ObjectType(object_type[start]), TrackCategory(category[start])))
    first = table.slice(0, 1).to_pylist()[0]
    timestamps = np.linspace(first["start_timestamp"], first["end_timestamp"], num=first["num_timestamps"])
    return ArgoverseScenario(
        scenario_id=first["scenario_id"],
        timestamps_ns=timestamps,
        tracks=tracks,
        focal_track_id=first["focal_track_id"],
        city_name=first["city"],
        map_id=first.get("map_id"),
        slice_id=first.get("slice_id"),
    )


def load_scene_fast(scenario_dir: str | Path, num_history_steps: int = DEFAULT_HISTORY_STEPS) -> Scene:
    """Same contract and errors as :func:`tracs_plugins.scene.load_scene`, faster parquet decoding."""
    from av2.map.map_api import ArgoverseStaticMap

    parquet, map_path = find_scenario_files(scenario_dir)
    try:
        scenario = read_scenario_parquet(Path(parquet))
    except Exception as exc:  # pyarrow/av2 raise many types for foreign files
        raise SceneError(f"{parquet}: not an AV2 scenario parquet ({type(exc).__name__}: {exc})") from exc
    try:
        with open(map_path, encoding="utf-8") as fh:
            map_json = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"{map_path}: cannot read the map JSON ({exc})") from exc
    missing = {"lane_segments", "drivable_areas", "pedestrian_crossings"} - set(map_json)
    if missing:
        raise SceneError(f"{map_path}: not an AV2 map JSON, missing keys {sorted(missing)}")
    try:
        static_map = ArgoverseStaticMap.from_json(Path(map_path))
    except Exception as exc:
        raise SceneError(f"{map_path}: av2 cannot load this map ({type(exc).__name__}: {exc})") from exc
    scene = Scene(scenario, static_map, map_json, Path(scenario_dir), num_history_steps)
    if scene.num_steps <= num_history_steps:
        raise SceneError(
            f"{parquet}: {scene.num_steps} timesteps, expected more than the {num_history_steps} observed steps"
        )
    _ = scene.focal_track
    return scene
