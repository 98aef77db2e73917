"""One AV2 scenario and its map, as ``av2`` objects, from the standard layout.

``<root>/<split>/<scenario_id>/{scenario_<id>.parquet, log_map_archive_*.json}`` is
the layout of real AV2 and of the folders written by :mod:`tracs_plugins.sim`, so
everything downstream runs on the same loader.

The files are read by :mod:`tracs_plugins.av2io` (the project's one AV2 reader, which
the batch features use too). Decoding is on the scoring hot path (once per test
scenario), so the av2 objects are not built by av2's own readers, the slowest step of
post-processing: av2's ``load_argoverse_scenario_parquet`` slices a pandas DataFrame per
track and builds its ``ObjectState`` objects row by row, and
``ArgoverseStaticMap.from_json`` parses the map JSON a second time.
:func:`scenario_from_table` builds the *same* av2 objects
(``ArgoverseScenario``/``Track``/``ObjectState``, tracks in av2's order) from the
column arrays, about 8x faster; :func:`static_map_from_json` builds
``ArgoverseStaticMap`` from the JSON parsed once. ``tests/test_scene.py`` checks both
equal av2's own loaders field by field.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.av2io import (
    ScenarioTable,
    SceneError,
    find_scenario_files,
    read_map_file,
    read_scenario_table,
)
from tracs_plugins.constants import AV2_HISTORY_STEPS
from tracs_plugins.vocabulary import AV2_OBJECT_TYPE_TO_CLASS

__all__ = [
    "Scene",
    "SceneError",
    "load_scene",
    "find_scenario_files",
    "read_scenario_parquet",
    "scenario_from_table",
    "static_map_from_json",
]


@dataclass
class Scene:
    """A loaded scenario.

    Attributes:
        scenario: the ``av2`` ``ArgoverseScenario``.
        static_map: the ``av2`` ``ArgoverseStaticMap``.
        map_json: the raw map JSON (``av2``'s ``LaneSegment`` drops native centerlines).
        directory: the scenario folder.
        num_history_steps: number of observed steps (AV2: 50).
    """

    scenario: Any
    static_map: Any
    map_json: dict[str, Any]
    directory: Path
    num_history_steps: int = AV2_HISTORY_STEPS
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)
    _map_digest: tuple[str, Any, Any] | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def map_digest(self) -> str | None:
        """A digest of the map file's bytes while ``static_map``/``map_json`` are the loaded objects.

        Work that depends only on the map (the StaR Map's static features) is shared by
        scenes with the same digest. None when unknown, and as soon as either map object
        is replaced (``dataclasses.replace``, assignment), so an edited copy never reuses
        the original map's work. (Editing the loaded objects *in place* is not detected:
        replace them instead.)
        """
        if self._map_digest is None:
            return None
        digest, static_map, map_json = self._map_digest
        return digest if static_map is self.static_map and map_json is self.map_json else None

    def set_map_digest(self, digest: str | None) -> None:
        """Declare ``digest`` the identity of the current ``static_map``/``map_json`` (None: unknown)."""
        self._map_digest = None if digest is None else (str(digest), self.static_map, self.map_json)

    @property
    def scenario_id(self) -> str:
        return str(self.scenario.scenario_id)

    @property
    def num_steps(self) -> int:
        return len(self.scenario.timestamps_ns)

    @property
    def num_future_steps(self) -> int:
        return self.num_steps - self.num_history_steps

    @cached_property
    def focal_track(self) -> Any:
        focal_id = self.scenario.focal_track_id
        for track in self.scenario.tracks:
            if track.track_id == focal_id:
                return track
        raise SceneError(
            f"{self.directory}: focal track {focal_id!r} is not among the scenario's tracks; "
            "the file is corrupt or not an AV2 motion-forecasting scenario"
        )

    @property
    def focal_class(self) -> str | None:
        """The focal agent's class (one of AGENT_CLASSES), or None for other AV2 types."""
        return AV2_OBJECT_TYPE_TO_CLASS.get(self.focal_track.object_type.value)

    def track_positions(self, track: Any) -> tuple[np.ndarray, np.ndarray]:
        """``[num_steps, 2]`` positions (NaN where unobserved) and ``[num_steps]`` validity."""
        pos = np.full((self.num_steps, 2), np.nan)
        valid = np.zeros(self.num_steps, dtype=bool)
        for state in track.object_states:
            t = int(state.timestep)
            if 0 <= t < self.num_steps:
                pos[t] = state.position
                valid[t] = True
        return pos, valid

    @cached_property
    def focal_positions(self) -> np.ndarray:
        """``[num_steps, 2]`` focal positions; NaN where unobserved (test split future)."""
        return self.track_positions(self.focal_track)[0]

    @property
    def focal_history(self) -> np.ndarray:
        return self.focal_positions[: self.num_history_steps]

    @property
    def focal_future(self) -> np.ndarray:
        return self.focal_positions[self.num_history_steps :]


def scenario_from_table(table: ScenarioTable) -> Any:
    """The ``ArgoverseScenario`` of a :class:`ScenarioTable`, equal to av2's loader's (same objects, same order)."""
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        ObjectType,
        Track,
        TrackCategory,
    )

    observed, timestep = table.observed.tolist(), table.timestep.tolist()
    positions = list(zip(table.position[:, 0].tolist(), table.position[:, 1].tolist(), strict=True))
    velocities = list(zip(table.velocity[:, 0].tolist(), table.velocity[:, 1].tolist(), strict=True))
    heading, object_type, category = table.heading.tolist(), table.object_type.tolist(), table.object_category.tolist()
    tracks = []
    for tid, start, end in zip(table.tracks.tolist(), table.track_start.tolist(), table.track_end.tolist(), strict=True):
        rows = slice(start, end)  # map() over slices: no per-state Python indexing
        states = list(
            map(ObjectState, observed[rows], timestep[rows], positions[rows], heading[rows], velocities[rows])
        )
        tracks.append(Track(tid, states, ObjectType(object_type[start]), TrackCategory(category[start])))
    return ArgoverseScenario(
        scenario_id=table.scenario_id,
        timestamps_ns=table.timestamps_ns,
        tracks=tracks,
        focal_track_id=table.focal_track_id,
        city_name=table.city_name,
        map_id=table.map_id,
        slice_id=table.slice_id,
    )


def read_scenario_parquet(path: str | Path) -> Any:
    """The ``ArgoverseScenario`` of one parquet (what av2's ``load_argoverse_scenario_parquet`` gives)."""
    return scenario_from_table(read_scenario_table(path))


def static_map_from_json(map_json: dict[str, Any], map_path: Path) -> Any:
    """``ArgoverseStaticMap`` of an already parsed map JSON; what ``from_json(map_path)`` builds."""
    from av2.map.drivable_area import DrivableArea
    from av2.map.lane_segment import LaneSegment
    from av2.map.map_api import ArgoverseStaticMap
    from av2.map.pedestrian_crossing import PedestrianCrossing

    return ArgoverseStaticMap(
        log_id=Path(map_path).stem.split("log_map_archive_")[1],
        vector_drivable_areas={da["id"]: DrivableArea.from_dict(da) for da in map_json["drivable_areas"].values()},
        vector_lane_segments={ls["id"]: LaneSegment.from_dict(ls) for ls in map_json["lane_segments"].values()},
        vector_pedestrian_crossings={
            pc["id"]: PedestrianCrossing.from_dict(pc) for pc in map_json["pedestrian_crossings"].values()
        },
        raster_drivable_area_layer=None,
        raster_roi_layer=None,
        raster_ground_height_layer=None,
    )


@contextmanager
def _gc_paused() -> Iterator[None]:
    """No cyclic GC while decoding: a scene is ~10^5 new, acyclic objects, whose allocation
    would trigger full collections that re-scan the whole (large, long-lived) heap of a
    scoring process, ~15% of its CPU time. Reference counting still frees everything."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def load_scene(scenario_dir: str | Path, num_history_steps: int = AV2_HISTORY_STEPS) -> Scene:
    """Load one AV2 scenario folder; every failure names the file and what to do."""
    parquet, map_path = find_scenario_files(scenario_dir)
    with _gc_paused():
        table = read_scenario_table(parquet)
        map_file = read_map_file(map_path)
        scenario = scenario_from_table(table)
        try:
            static_map = static_map_from_json(map_file.json, map_path)
        except Exception as exc:
            raise SceneError(f"{map_path}: av2 cannot load this map ({type(exc).__name__}: {exc})") from exc
    scene = Scene(scenario, static_map, map_file.json, Path(scenario_dir), num_history_steps)
    scene.set_map_digest(map_file.digest)
    if scene.num_steps < num_history_steps:
        # AV2's test split holds only the observed steps; fewer than that is not AV2.
        raise SceneError(
            f"{parquet}: {scene.num_steps} timesteps, expected at least the {num_history_steps} observed steps"
        )
    _ = scene.focal_track  # fail now, not deep inside a relation
    return scene
