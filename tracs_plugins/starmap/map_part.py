"""The map-only features of one map: every feature type but ``focal_lane``, each built on first use.

Shared by the scenes whose map files are byte-identical (the LRU in :mod:`.features`), so a
feature type is built once per map; the focal lane depends on the focal agent and lives in
:mod:`.scene_map`.
"""

from __future__ import annotations

import logging
from functools import cached_property, partial
from itertools import chain
from operator import methodcaller
from typing import Any

import numpy as np

from .av2_points import _centerline_array, _points_of, _points_xy, _polyline_xy, _xy
from .config import StarMapConfig
from .crossings import _crossing_mids, _crossing_rings
from .geometry import MapFeature
from .lane_table import _KIND_CODE, _Lane, _LaneTable
from .members import Members

__all__ = ["mark_category"]

log = logging.getLogger(__name__)


def mark_category(mark: str, mixed: str = "both") -> tuple[str, ...]:
    """Which line features (``solid_line``/``dashed_line``) an AV2 ``LaneMarkType`` value belongs to.

    SOLID*, DOUBLE_SOLID* -> solid; DASHED*, DOUBLE_DASH* -> dashed; SOLID_DASH*/DASH_SOLID*
    (solid on one side, dashed on the other) -> per ``mixed``; NONE/UNKNOWN -> none.
    """
    mark = mark.upper()
    if mark.startswith(("SOLID_DASH", "DASH_SOLID")):
        return ("solid_line", "dashed_line") if mixed == "both" else (f"{mixed}_line",)
    if mark.startswith(("SOLID", "DOUBLE_SOLID")):
        return ("solid_line",)
    if mark.startswith(("DASHED", "DOUBLE_DASH")):
        return ("dashed_line",)
    return ()


_CENTERLINE = methodcaller("get", "centerline")


class _MapPart:
    """The map-only features of one map (every type but ``focal_lane``), each built on first use.

    Shared through the LRU by scenes whose map files have the same digest, so a feature type
    is built once per map. The lane table (boundaries read once), lane polygons and
    centerlines are shared by the feature types that need them.
    """

    def __init__(self, scene: Any, config: StarMapConfig) -> None:
        self._static_map = scene.static_map
        # only the JSON's lane segments are kept (not the whole document), and only until their
        # native centerlines are read, when a feature type first needs them
        self._segments: dict[str, Any] | None = scene.map_json.get("lane_segments", {})
        self._json_centerlines: dict[str, Any] | None = None
        self._config = config
        self._scenario_id = str(scene.scenario_id)
        self._features: dict[str, MapFeature] = {}
        self._centerlines: dict[int, np.ndarray] = {}

    @cached_property
    def lanes(self) -> dict[int, Any]:
        """The av2 ``LaneSegment`` objects by id (successors of the focal lane)."""
        return dict(self._static_map.vector_lane_segments)

    @cached_property
    def lane_table(self) -> _LaneTable:
        """Every lane of a known ``lane_type`` as flat arrays (others are skipped with a warning)."""
        return _LaneTable(self.lanes, self._scenario_id)

    @cached_property
    def lane_rows(self) -> list[_Lane]:
        """Every lane of a known ``lane_type``, in the map's order, with its boundaries and marks."""
        t = self.lane_table
        return [
            _Lane(
                t.ids[i],
                t.kinds[i],
                bool(t.is_intersection[i]),
                t.left(i),
                t.right(i),
                str(lane.left_mark_type.value),
                str(lane.right_mark_type.value),
            )
            for i, lane in enumerate(t.objects)
        ]

    def polygons(self, rows: list[_Lane]) -> list[Any]:
        """Lane polygons: right boundary + reversed left boundary (av2's ``polygon_boundary`` ring)."""
        index = {lane_id: i for i, lane_id in enumerate(self.lane_table.ids)}
        return list(self.lane_table.polygons(np.asarray([index[r.lane_id] for r in rows], dtype=np.intp)))

    def centerlines(self, rows: list[_Lane]) -> list[np.ndarray]:
        """The JSON's native centerlines (maps without them, e.g. the av2 dummy map: midpoint lines)."""
        out = []
        if self._json_centerlines is None:
            segments, self._segments = self._segments or {}, None
            self._json_centerlines = dict(
                zip(map(str, segments), map(_CENTERLINE, segments.values()), strict=True)
            )
        for r in rows:
            cl = self._centerlines.get(r.lane_id)
            if cl is None:
                cl = _centerline_array(self._json_centerlines.get(str(r.lane_id)))
                if cl is None:
                    from av2.geometry.interpolate import compute_midpoint_line

                    cl, _ = compute_midpoint_line(r.left, r.right, num_interp_pts=10)
                    cl = _xy(cl)
                self._centerlines[r.lane_id] = cl
            out.append(cl)
        return out

    @property
    def centerline_of(self) -> dict[int, np.ndarray]:
        rows = self.lane_rows
        return dict(zip([r.lane_id for r in rows], self.centerlines(rows), strict=True))

    @property
    def lane_poly_of(self) -> dict[int, Any]:
        rows = self.lane_rows
        return dict(zip([r.lane_id for r in rows], self.polygons(rows), strict=True))

    def feature(self, name: str) -> MapFeature:
        """Feature type ``name`` (any of MAP_FEATURES but ``focal_lane``), built on first use."""
        feat = self._features.get(name)
        if feat is None:
            feat = self._build(name)
            self._features[name] = feat
            if not feat.maybe_present:  # (areas whose members make no area are learnt on use)
                log.info(
                    "scene %s: no %s in the map; its relations take the documented defaults",
                    self._scenario_id,
                    name,
                )
        return feat

    def _lane_area(self, name: str, chosen: np.ndarray, std: float) -> MapFeature:
        """An area type made of the table's lanes where ``chosen`` holds (its union is built only where needed)."""
        t = self.lane_table
        return MapFeature.area(
            name, t.members(chosen), partial(self._centerlines_at, chosen.nonzero()[0]), std
        )

    def _centerlines_at(self, lanes: np.ndarray) -> list[np.ndarray]:
        """Centerlines of the table's lanes ``lanes`` (a feature's ``directions``, read on first use)."""
        rows = self.lane_rows
        return self.centerlines([rows[i] for i in lanes])

    def _every_centerline(self) -> list[np.ndarray]:
        """Centerlines of every lane, vehicle then bus then bike lanes (the drivable area's ``directions``)."""
        rows = self.lane_rows
        return self.centerlines([r for kind in ("vehicle", "bus", "bike") for r in rows if r.kind == kind])

    def _build(self, name: str) -> MapFeature:
        std = self._config.placement_std[name]
        if name in ("vehicle_lane", "bus_lane", "bike_lane"):
            kind = name.removesuffix("_lane")
            return self._lane_area(name, self.lane_table.kind_code == _KIND_CODE[kind], std)
        if name == "intersection":
            return self._lane_area(name, self.lane_table.is_intersection, std)
        rows = (
            self.lane_rows
            if name.endswith("_lane_centerline") or name in ("solid_line", "dashed_line")
            else []
        )
        if name.endswith("_lane_centerline"):
            sel = [r for r in rows if r.kind == name.removesuffix("_lane_centerline")]
            return MapFeature.line(name, self.centerlines(sel), std)
        if name in ("solid_line", "dashed_line"):
            lines = [
                boundary
                for r in rows
                for boundary, mark in ((r.left, r.left_mark), (r.right, r.right_mark))
                if name in mark_category(mark, self._config.mixed_marks)
            ]
            return MapFeature.line(name, lines, std)
        if name == "drivable_area":
            areas = list(self._static_map.vector_drivable_areas.values())
            pts = list(map(_points_of, areas))
            if None in pts:  # not av2 objects: each area the slow way
                drivable = _ring_members([xy for xy in map(_polyline_xy, areas) if len(xy) >= 3])
            else:  # every boundary read in one pass
                pts = [p for p in pts if len(p) >= 3]
                lengths = np.fromiter(map(len, pts), dtype=np.intp, count=len(pts))
                drivable = (
                    Members.from_rings(_points_xy(list(chain.from_iterable(pts))), lengths)
                    if len(pts)
                    else Members.from_polygons([])
                )
            return MapFeature.area(name, drivable, self._every_centerline, std)
        if name == "crossing":
            coords, lengths, edges = _crossing_rings(
                list(self._static_map.vector_pedestrian_crossings.values())
            )
            crossings = Members.from_rings(coords, lengths) if len(lengths) else Members.from_polygons([])
            return MapFeature.area(name, crossings, partial(_crossing_mids, edges), std)
        raise KeyError(f"unknown map feature type {name!r}")


def _ring_members(rings: list[np.ndarray]) -> Members:
    """The polygons of ``rings`` (each ``[n, 2]``) as the members of an area type, made on demand."""
    if not rings:
        return Members.from_polygons([])
    return Members.from_rings(np.concatenate(rings), np.asarray([len(r) for r in rings], dtype=np.intp))
