"""Scene features: the paper's feature types from an AV2 map, plus other agents.

Built once per scene and cached on the :class:`~tracs_plugins.scene.Scene` (keyed by
the config), so scoring six candidates, or re-scoring with other rules, reuses it. Each
feature type is built on first use, so a rule set pays only for the types it reads.
The map-only part (every feature type but ``focal_lane``, whose lane depends on the
focal agent) is also kept in a small process-wide LRU keyed by the map file's digest
(``Scene.map_digest``) and the config, so scenarios with byte-identical maps (generated
scenarios of one SUMO episode often crop the same elements) prepare it once.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import dataclass
from functools import cached_property, partial
from itertools import chain
from operator import attrgetter, methodcaller
from typing import Any

import numpy as np
import shapely

from tracs_plugins.vocabulary import MAP_FEATURES

from .agents import AgentStates, agent_states_from_forecast, agent_states_from_scene
from .config import StarMapConfig
from .errors import StarMapError
from .geometry import MapFeature, Members, ring_polygons

__all__ = ["SceneFeatures", "mark_category", "MAP_CACHE_SIZE", "clear_map_cache"]

log = logging.getLogger(__name__)

_LANE_TYPES = {"VEHICLE": "vehicle", "BUS": "bus", "BIKE": "bike"}
_KIND_CODE = {"vehicle": 0, "bus": 1, "bike": 2}

#: Maps whose static features the process keeps (LRU; about 1-5 MB each). AV2 scenarios
#: each have their own map, so there this only costs the digest; 0 disables it.
MAP_CACHE_SIZE = 16
_MAP_CACHE: OrderedDict[tuple[str, str], _MapPart] = OrderedDict()


def clear_map_cache() -> None:
    """Forget every cached map (tests; or to free memory)."""
    _MAP_CACHE.clear()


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


def _xy(points: Any) -> np.ndarray:
    return np.asarray(points, dtype=np.float64)[:, :2]


def _centerline_array(cl: list | None) -> np.ndarray | None:
    """``[n, 2]`` of a JSON ``centerline`` (a list of ``{x, y, z}``), None when missing."""
    if not cl:
        return None
    return np.array([[p["x"], p["y"]] for p in cl], dtype=np.float64)


@dataclass
class SceneFeatures:
    """All features of one scene that relations are computed against.

    Attributes:
        scenario_id: the scene's id.
        map_features: feature type -> :class:`MapFeature` (every MAP_FEATURES entry, maybe
            absent). From :meth:`from_scene` it is a mapping that builds each feature type on
            first access, so scoring that never asks about, say, vehicle lanes or painted
            marks never builds them; assigning an entry replaces it for this scene only. A
            plain dict works too.
        agents: other agents' states (or forecasts) per class.
        focal_class: the focal agent's class (None for classes outside AGENT_CLASSES).
        history: ``[H, 2]`` focal history (NaN where unobserved).
        focal_lane_id: (property) the lane chosen as focal lane, or None when unknown; from
            :meth:`from_scene` it is looked up, with the focal lane, on first use.
    """

    scenario_id: str
    map_features: MutableMapping[str, MapFeature]
    agents: AgentStates
    focal_class: str | None
    history: np.ndarray
    _focal_lane_id: int | None = None

    @property
    def focal_lane_id(self) -> int | None:
        feats = self.map_features
        return feats.focal_lane_id if isinstance(feats, _SceneMapFeatures) else self._focal_lane_id

    @classmethod
    def from_scene(
        cls,
        scene: Any,
        config: StarMapConfig | None = None,
        other_agents: Any = None,
        batch_index: int = 0,
    ) -> SceneFeatures:
        """Features of ``scene``; static-map work is cached on the scene per config.

        Args:
            scene: a :class:`~tracs_plugins.scene.Scene`.
            config: StaR Map settings (defaults if None).
            other_agents: optional ``OtherAgentsForecast``; its scene ``batch_index`` replaces
                constant-velocity extrapolation of the other agents.
        """
        config = config or StarMapConfig()
        if not hasattr(scene, "static_map") or not hasattr(scene, "scenario"):
            raise StarMapError(
                f"Expected a tracs Scene (see tracs_plugins.scene.load_scene) but got {type(scene).__name__}"
            )
        history = np.asarray(scene.focal_history, dtype=np.float64)
        cache = getattr(scene, "_cache", None)
        key = ("starmap.static", config.key)
        if cache is not None and key in cache:
            static = cache[key]
        else:
            static = _SceneMapFeatures(_map_part(scene, config), history, config, str(scene.scenario_id))
            if cache is not None:
                cache[key] = static
        if other_agents is not None:
            agents = agent_states_from_forecast(other_agents, batch_index)
        else:
            akey = ("starmap.agents", config.key)
            if cache is not None and akey in cache:
                agents = cache[akey]
            else:
                agents = agent_states_from_scene(scene, config)
                if cache is not None:
                    cache[akey] = agents
        return cls(
            scenario_id=str(scene.scenario_id),
            map_features=static,
            agents=agents,
            focal_class=scene.focal_class,
            history=history,
        )


@dataclass(frozen=True)
class _Lane:
    """One lane of a known type with its boundaries, read once."""

    lane_id: int
    kind: str  # "vehicle" / "bus" / "bike"
    is_intersection: bool
    left: np.ndarray
    right: np.ndarray
    left_mark: str
    right_mark: str


_X, _Y = attrgetter("x"), attrgetter("y")
_CENTERLINE = methodcaller("get", "centerline")
_EDGE1_POINTS, _EDGE2_POINTS = attrgetter("edge1.waypoints"), attrgetter("edge2.waypoints")
_LANE_TYPE, _IS_INTERSECTION = attrgetter("lane_type"), attrgetter("is_intersection")
_LEFT_POINTS, _RIGHT_POINTS = (
    attrgetter("left_lane_boundary.waypoints"),
    attrgetter("right_lane_boundary.waypoints"),
)


def _points_xy(points: list[Any]) -> np.ndarray:
    """``[n, 2]`` x/y of a list of av2 ``Point`` objects (two ``fromiter`` passes, no per-point tuples)."""
    n = len(points)
    out = np.empty((n, 2), dtype=np.float64)
    out[:, 0] = np.fromiter(map(_X, points), dtype=np.float64, count=n)
    out[:, 1] = np.fromiter(map(_Y, points), dtype=np.float64, count=n)
    return out


def _points_of(obj: Any) -> list[Any] | None:
    """The av2 ``Point`` list of a ``Polyline`` (``waypoints``) or ``DrivableArea`` (``area_boundary``)."""
    pts = getattr(obj, "waypoints", None)
    return getattr(obj, "area_boundary", None) if pts is None else pts


def _polyline_xy(obj: Any) -> np.ndarray:
    """``[n, 2]`` x/y of an av2 ``Polyline`` (``waypoints``) or ``DrivableArea`` (``area_boundary``).

    The same numbers as ``obj.xyz[:, :2]``, read from the av2 ``Point`` attributes directly:
    av2's ``xyz`` builds one array per point and stacks them on every call, the slowest
    step of reading a map.
    """
    pts = _points_of(obj)
    if pts is None:
        return _xy(obj.xyz)
    return _points_xy(pts)


class _LaneTable:
    """Every lane of a known ``lane_type`` (map order) as flat arrays, read in one pass.

    ``ring`` holds the lane polygons' rings (right boundary + reversed left boundary, av2's
    ``polygon_boundary``) back to back, ``ring_start [L + 1]`` where each begins and
    ``right_len [L]`` how many of its points are the right boundary's.
    """

    def __init__(self, lanes: dict[int, Any], scenario_id: str) -> None:
        keys, objs = list(lanes), list(lanes.values())
        types = list(map(_LANE_TYPE, objs))
        kind_of = {t: _LANE_TYPES.get(str(t.value).upper()) for t in set(types)}
        kinds = [kind_of[t] for t in types]
        if None in kind_of.values():
            keep = [i for i, k in enumerate(kinds) if k is not None]
            for i in sorted(set(range(len(objs))) - set(keep)):
                log.warning(
                    "scene %s: lane %s has unknown lane_type %r; skipped", scenario_id, keys[i], types[i]
                )
            keys, objs, kinds = [keys[i] for i in keep], [objs[i] for i in keep], [kinds[i] for i in keep]
        self.ids: list[int] = list(map(int, keys))
        self.kinds: list[str] = kinds
        self.kind_code = np.fromiter(map(_KIND_CODE.__getitem__, kinds), dtype=np.intp, count=len(kinds))
        self.objects: list[Any] = objs
        n = len(objs)
        self.is_intersection = np.fromiter(map(_IS_INTERSECTION, objs), dtype=bool, count=n)
        try:
            lefts, rights = list(map(_LEFT_POINTS, objs)), list(map(_RIGHT_POINTS, objs))
        except AttributeError:  # not av2 Points: read each boundary the slow way
            lefts = [_polyline_xy(o.left_lane_boundary) for o in objs]
            rights = [_polyline_xy(o.right_lane_boundary) for o in objs]
            rings = [np.concatenate([r, lf[::-1]]) for lf, r in zip(lefts, rights, strict=True)]
            self.ring = np.concatenate(rings) if rings else np.zeros((0, 2))
        else:
            points: list[Any] = []
            for lf, r in zip(lefts, rights, strict=True):
                points += r
                points += lf[::-1]
            self.ring = _points_xy(points)
        self.right_len = np.fromiter(map(len, rights), dtype=np.intp, count=n)
        ring_len = self.right_len + np.fromiter(map(len, lefts), dtype=np.intp, count=n)
        self.ring_start = np.zeros(n + 1, dtype=np.intp)
        np.add.accumulate(ring_len, out=self.ring_start[1:])
        self._polys = np.empty(n, dtype=object)  # (None) made on first use

    def __len__(self) -> int:
        return len(self.ids)

    def left(self, i: int) -> np.ndarray:
        return self.ring[self.ring_start[i] + self.right_len[i] : self.ring_start[i + 1]][::-1].copy()

    def right(self, i: int) -> np.ndarray:
        return self.ring[self.ring_start[i] : self.ring_start[i] + self.right_len[i]].copy()

    def _ring_rows(self, lanes: np.ndarray) -> np.ndarray:
        """Indices into ``ring`` of the rings of ``lanes``, back to back."""
        lens = self.ring_start[lanes + 1] - self.ring_start[lanes]
        first = np.repeat(self.ring_start[lanes] - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
        return first + np.arange(int(lens.sum()))

    def polygons(self, lanes: np.ndarray) -> np.ndarray:
        """The lane polygons of table rows ``lanes`` (made in one ``shapely.polygons`` call, each once)."""
        lanes = np.asarray(lanes, dtype=np.intp)
        missing = lanes[self._polys[lanes] == None]  # noqa: E711 (element-wise)
        if len(missing):
            missing = np.unique(missing)
            rows = self._ring_rows(missing)
            self._polys[missing] = ring_polygons(
                self.ring[rows], self.ring_start[missing + 1] - self.ring_start[missing]
            )
        return self._polys[lanes]

    @cached_property
    def bounds(self) -> np.ndarray:
        """``[L, 4]`` (xmin, ymin, xmax, ymax) of each lane's ring."""
        out = np.empty((len(self.ids), 4))
        if len(out):
            np.minimum.reduceat(self.ring, self.ring_start[:-1], out=out[:, :2])
            np.maximum.reduceat(self.ring, self.ring_start[:-1], out=out[:, 2:])
        return out

    def members(self, chosen: np.ndarray) -> Members:
        """The polygons of the lanes where ``chosen [L]`` (bool) holds, as the members of an area type
        (their rings are gathered from the table when a query needs them)."""
        return Members.from_ring_table(self.ring, self.ring_start, self.bounds, chosen.nonzero()[0])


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


def _crossing_rings(crossings: list[Any]) -> tuple[np.ndarray, np.ndarray, Callable[[], list]]:
    """The crossings' polygon rings (edge1 + reversed edge2, edge2 first turned to run like edge1:
    their directions' dot product >= 0) back to back, their lengths, and a callable giving
    each crossing's ``(edge1, turned edge2)``. The av2 ``Point`` objects are put in ring order
    (a crossing's edges have a few points each) and read in one pass."""
    n = len(crossings)
    try:
        first, second = list(map(_EDGE1_POINTS, crossings)), list(map(_EDGE2_POINTS, crossings))
        points: list[Any] = []
        for e1, e2 in zip(first, second, strict=True):
            a, b, c, d = e1[0], e1[-1], e2[0], e2[-1]
            # the dot product of the edges' directions, formed as numpy forms it
            turn = (b.x - a.x) * (d.x - c.x) + (b.y - a.y) * (d.y - c.y) < 0
            points += e1
            points += e2 if turn else e2[::-1]
        xy = _points_xy(points)
    except AttributeError:  # not av2 Points
        blocks = []
        first = [_polyline_xy(pc.edge1) for pc in crossings]
        second = [_polyline_xy(pc.edge2) for pc in crossings]
        for e1, e2 in zip(first, second, strict=True):
            d1, d2 = e1[-1] - e1[0], e2[-1] - e2[0]
            turn = d1[0] * d2[0] + d1[1] * d2[1] < 0
            blocks += [e1, e2 if turn else e2[::-1]]
        xy = np.concatenate(blocks) if blocks else np.zeros((0, 2))
    l1 = np.fromiter(map(len, first), dtype=np.intp, count=n)
    ring_len = l1 + np.fromiter(map(len, second), dtype=np.intp, count=n)
    return xy, ring_len, partial(_crossing_edges, xy, ring_len, l1)


def _crossing_edges(
    xy: np.ndarray, ring_len: np.ndarray, l1: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each crossing's ``(edge1, edge2 turned to run like edge1)`` from :func:`_crossing_rings`' rings."""
    out = []
    start = 0
    for length, k in zip(ring_len.tolist(), l1.tolist(), strict=True):
        ring = xy[start : start + length]
        out.append((ring[:k], ring[k:][::-1]))
        start += length
    return out


def _crossing_mids(edges: Callable[[], list]) -> list[np.ndarray]:
    """The crossings' central lines: the mean of the two edges (their ends' midpoints when of unequal lengths)."""
    return [
        0.5 * (e1 + e2) if len(e1) == len(e2) else np.stack([0.5 * (e1[0] + e2[0]), 0.5 * (e1[-1] + e2[-1])])
        for e1, e2 in edges()
    ]


def _ring_members(rings: list[np.ndarray]) -> Members:
    """The polygons of ``rings`` (each ``[n, 2]``) as the members of an area type, made on demand."""
    if not rings:
        return Members.from_polygons([])
    return Members.from_rings(np.concatenate(rings), np.asarray([len(r) for r in rings], dtype=np.intp))


class _SceneMapFeatures(MutableMapping):
    """Feature type -> :class:`MapFeature` of one scene: the shared map part's entries (built on
    first access) and this scene's own ``focal_lane`` (it depends on the focal agent).

    Assigning an entry overrides it for this scene only (the shared map part is untouched);
    deleting an override restores the built entry. The keys are always ``MAP_FEATURES``.
    """

    def __init__(self, part: _MapPart, history: np.ndarray, config: StarMapConfig, scenario_id: str) -> None:
        self._part = part
        self._history = history
        self._config = config
        self._scenario_id = scenario_id
        self._own: dict[str, MapFeature] = {}
        self._focal: tuple[int | None, MapFeature] | None = None

    @property
    def focal_lane_id(self) -> int | None:
        """The focal lane's id (None when unknown)."""
        return self._focal_lane()[0]

    def _focal_lane(self) -> tuple[int | None, MapFeature]:
        if self._focal is None:
            cfg = self._config
            lane_id, lines = _focal_lane(self._history, self._part, cfg)
            feat = MapFeature.line("focal_lane", lines, cfg.placement_std["focal_lane"])
            if not feat.present:
                log.info(
                    "scene %s: no focal lane; its relations take the documented defaults", self._scenario_id
                )
            self._focal = (lane_id, feat)
        return self._focal

    def __getitem__(self, name: str) -> MapFeature:
        if name in self._own:
            return self._own[name]
        if name == "focal_lane":
            return self._focal_lane()[1]
        if name not in MAP_FEATURES:
            raise KeyError(name)
        return self._part.feature(name)

    def __setitem__(self, name: str, value: MapFeature) -> None:
        if name not in MAP_FEATURES:
            raise KeyError(f"{name!r} is not a map feature type; expected one of {list(MAP_FEATURES)}")
        self._own[name] = value

    def __delitem__(self, name: str) -> None:
        del self._own[name]

    def __iter__(self) -> Iterator[str]:
        return iter(MAP_FEATURES)

    def __len__(self) -> int:
        return len(MAP_FEATURES)

    def __contains__(self, name: object) -> bool:
        return name in MAP_FEATURES


def _map_part(scene: Any, config: StarMapConfig) -> _MapPart:
    """The map-only features, from the LRU when a scene with the same map file was seen."""
    digest = getattr(scene, "map_digest", None)
    if digest is None or MAP_CACHE_SIZE <= 0:
        return _MapPart(scene, config)
    key = (str(digest), config.key)
    part = _MAP_CACHE.get(key)
    if part is not None:
        _MAP_CACHE.move_to_end(key)
        return part
    part = _MapPart(scene, config)
    _MAP_CACHE[key] = part
    while len(_MAP_CACHE) > MAP_CACHE_SIZE:
        _MAP_CACHE.popitem(last=False)
    return part


def _focal_lane(
    hist: np.ndarray, part: _MapPart, config: StarMapConfig
) -> tuple[int | None, list[np.ndarray]]:
    """The lane the focal agent occupies at the last observed step (``hist [H, 2]``), and its successors."""
    finite = np.flatnonzero(np.all(np.isfinite(hist), axis=1))
    if len(finite) == 0 or not part.lane_rows:
        return None, []
    lanes, poly_of, centerline_of = part.lanes, part.lane_poly_of, part.centerline_of
    p = hist[finite[-1]]
    heading = None
    if len(finite) >= 2:
        d = hist[finite[-1]] - hist[finite[-2]]
        if np.hypot(*d) > 1e-3:
            heading = d / np.hypot(*d)
    point = shapely.Point(p)
    best, best_score = None, np.inf
    for lane_id, poly in poly_of.items():
        dist_poly = poly.distance(point)
        if dist_poly > config.focal_lane_max_distance:
            continue
        line = shapely.LineString(centerline_of[lane_id])
        s = line.project(point)
        a, b = line.interpolate(max(s - 0.5, 0.0)), line.interpolate(min(s + 0.5, line.length))
        tangent = np.array([b.x - a.x, b.y - a.y])
        misalign = 0.0
        if heading is not None and np.hypot(*tangent) > 0:
            misalign = 1.0 - float(np.dot(tangent / np.hypot(*tangent), heading))
        score = dist_poly + 0.1 * line.distance(point) + 2.0 * misalign
        if score < best_score:
            best, best_score = lane_id, score
    if best is None:
        return None, []
    lines = [centerline_of[best]]
    frontier = [(best, 0.0)]
    seen = {best}
    while frontier:  # successors up to the look-ahead length, every branch
        lane_id, length = frontier.pop()
        length += float(np.sum(np.hypot(*np.diff(centerline_of[lane_id], axis=0).T)))
        if length >= config.focal_lane_lookahead:
            continue
        for succ in lanes[lane_id].successors:
            succ = int(succ)
            if succ in centerline_of and succ not in seen:
                seen.add(succ)
                lines.append(centerline_of[succ])
                frontier.append((succ, length))
    return best, lines
