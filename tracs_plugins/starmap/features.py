"""Scene features: the paper's feature types from an AV2 map, plus other agents.

Built once per scene and cached on the :class:`~tracs_plugins.scene.Scene` (keyed by
the config), so scoring six candidates, or re-scoring with other rules, reuses it.
The map-only part (every feature type but ``focal_lane``, whose lane depends on the
focal agent) is also kept in a small process-wide LRU keyed by the map file's digest
(``Scene.map_digest``) and the config, so scenarios with byte-identical maps (generated
scenarios of one SUMO episode often crop the same elements) prepare it once.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from tracs_plugins.vocabulary import MAP_FEATURES

from .agents import AgentStates, agent_states_from_forecast, agent_states_from_scene
from .config import StarMapConfig
from .errors import StarMapError
from .geometry import MapFeature

__all__ = ["SceneFeatures", "mark_category", "MAP_CACHE_SIZE", "clear_map_cache"]

log = logging.getLogger(__name__)

_LANE_TYPES = {"VEHICLE": "vehicle", "BUS": "bus", "BIKE": "bike"}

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


def _json_centerline(map_json: dict, lane_id: int) -> np.ndarray | None:
    entry = map_json.get("lane_segments", {}).get(str(lane_id), {})
    cl = entry.get("centerline")
    if not cl:
        return None
    return np.array([[p["x"], p["y"]] for p in cl], dtype=np.float64)


@dataclass
class SceneFeatures:
    """All features of one scene that relations are computed against.

    Attributes:
        scenario_id: the scene's id.
        map_features: feature type -> :class:`MapFeature` (every MAP_FEATURES entry, maybe absent).
        agents: other agents' states (or forecasts) per class.
        focal_class: the focal agent's class (None for classes outside AGENT_CLASSES).
        history: ``[H, 2]`` focal history (NaN where unobserved).
        focal_lane_id: the lane chosen as focal lane, or None when unknown.
    """

    scenario_id: str
    map_features: dict[str, MapFeature]
    agents: AgentStates
    focal_class: str | None
    history: np.ndarray
    focal_lane_id: int | None = None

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
        cache = getattr(scene, "_cache", None)
        key = ("starmap.static", config.key)
        if cache is not None and key in cache:
            static, lane_id = cache[key]
        else:
            static, lane_id = _static_features(scene, config)
            if cache is not None:
                cache[key] = (static, lane_id)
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
            history=np.asarray(scene.focal_history, dtype=np.float64),
            focal_lane_id=lane_id,
        )


@dataclass(frozen=True)
class _MapPart:
    """What the static features of a map are built from, independent of the focal agent."""

    features: dict[str, MapFeature]  # every feature type but focal_lane
    lanes: dict[int, Any]  # av2 LaneSegments (successors of the focal lane)
    centerline_of: dict[int, np.ndarray]
    lane_poly_of: dict[int, Any]


def _static_features(scene: Any, config: StarMapConfig) -> tuple[dict[str, MapFeature], int | None]:
    part = _map_part(scene, config)
    feats = dict(part.features)  # a scene's own dict: callers may replace entries
    lane_id, focal_lines = _focal_lane(scene, part.lanes, part.centerline_of, part.lane_poly_of, config)
    feats["focal_lane"] = MapFeature.line("focal_lane", focal_lines, config.placement_std["focal_lane"])
    assert set(feats) == set(MAP_FEATURES)
    if not feats["focal_lane"].present:
        log.info("scene %s: no focal lane; its relations take the documented defaults", scene.scenario_id)
    return feats, lane_id


def _map_part(scene: Any, config: StarMapConfig) -> _MapPart:
    """The map-only features, from the LRU when a scene with the same map file was seen."""
    digest = getattr(scene, "map_digest", None)
    if digest is None or MAP_CACHE_SIZE <= 0:
        return _build_map_part(scene, config)
    key = (str(digest), config.key)
    part = _MAP_CACHE.get(key)
    if part is not None:
        _MAP_CACHE.move_to_end(key)
        return part
    part = _build_map_part(scene, config)
    _MAP_CACHE[key] = part
    while len(_MAP_CACHE) > MAP_CACHE_SIZE:
        _MAP_CACHE.popitem(last=False)
    return part


def _build_map_part(scene: Any, config: StarMapConfig) -> _MapPart:
    smap = scene.static_map
    std = config.placement_std
    lanes = dict(smap.vector_lane_segments)
    polys: dict[str, list] = {"vehicle": [], "bus": [], "bike": []}
    centers: dict[str, list] = {"vehicle": [], "bus": [], "bike": []}
    inter_polys: list = []
    inter_centers: list = []
    marks: dict[str, list] = {"solid_line": [], "dashed_line": []}
    centerline_of: dict[int, np.ndarray] = {}
    lane_poly_of: dict[int, Any] = {}
    for lane_id, lane in lanes.items():
        kind = _LANE_TYPES.get(str(lane.lane_type.value).upper())
        if kind is None:
            log.warning(
                "scene %s: lane %s has unknown lane_type %r; skipped",
                scene.scenario_id,
                lane_id,
                lane.lane_type,
            )
            continue
        left, right = (
            _xy(lane.left_lane_boundary.xyz),
            _xy(lane.right_lane_boundary.xyz),
        )  # av2 rebuilds these per call
        poly = shapely.Polygon(np.concatenate([right, left[::-1]]))  # av2's polygon_boundary ring
        cl = _json_centerline(scene.map_json, lane_id)
        if cl is None:  # maps without native centerlines (e.g. the av2 dummy map): midpoint line
            from av2.geometry.interpolate import compute_midpoint_line

            cl, _ = compute_midpoint_line(left, right, num_interp_pts=10)
            cl = _xy(cl)
        centerline_of[int(lane_id)] = cl
        lane_poly_of[int(lane_id)] = poly
        polys[kind].append(poly)
        centers[kind].append(cl)
        if lane.is_intersection:
            inter_polys.append(poly)
            inter_centers.append(cl)
        for boundary, mark in ((left, lane.left_mark_type), (right, lane.right_mark_type)):
            for feature in mark_category(str(mark.value), config.mixed_marks):
                marks[feature].append(boundary)
    drivable = [
        shapely.Polygon(xy)
        for xy in (_xy(da.xyz) for da in smap.vector_drivable_areas.values())
        if len(xy) >= 3
    ]
    crossings, crossing_mid = [], []
    for pc in smap.vector_pedestrian_crossings.values():
        e1, e2 = _xy(pc.edge1.xyz), _xy(pc.edge2.xyz)
        if np.dot(e1[-1] - e1[0], e2[-1] - e2[0]) < 0:
            e2 = e2[::-1]
        crossings.append(shapely.Polygon(np.concatenate([e1, e2[::-1]])))
        crossing_mid.append(
            0.5 * (e1 + e2)
            if len(e1) == len(e2)
            else np.stack([0.5 * (e1[0] + e2[0]), 0.5 * (e1[-1] + e2[-1])])
        )
    all_centers = centers["vehicle"] + centers["bus"] + centers["bike"]
    feats = {
        "drivable_area": MapFeature.area("drivable_area", drivable, all_centers, std["drivable_area"]),
        "vehicle_lane": MapFeature.area(
            "vehicle_lane", polys["vehicle"], centers["vehicle"], std["vehicle_lane"]
        ),
        "bus_lane": MapFeature.area("bus_lane", polys["bus"], centers["bus"], std["bus_lane"]),
        "bike_lane": MapFeature.area("bike_lane", polys["bike"], centers["bike"], std["bike_lane"]),
        "vehicle_lane_centerline": MapFeature.line(
            "vehicle_lane_centerline", centers["vehicle"], std["vehicle_lane_centerline"]
        ),
        "bus_lane_centerline": MapFeature.line(
            "bus_lane_centerline", centers["bus"], std["bus_lane_centerline"]
        ),
        "bike_lane_centerline": MapFeature.line(
            "bike_lane_centerline", centers["bike"], std["bike_lane_centerline"]
        ),
        "solid_line": MapFeature.line("solid_line", marks["solid_line"], std["solid_line"]),
        "dashed_line": MapFeature.line("dashed_line", marks["dashed_line"], std["dashed_line"]),
        "intersection": MapFeature.area("intersection", inter_polys, inter_centers, std["intersection"]),
        "crossing": MapFeature.area("crossing", crossings, crossing_mid, std["crossing"]),
    }
    absent = [n for n, f in feats.items() if not f.present]
    if absent:
        log.info(
            "scene %s: no %s in the map; their relations take the documented defaults",
            scene.scenario_id,
            absent,
        )
    return _MapPart(feats, lanes, centerline_of, lane_poly_of)


def _focal_lane(
    scene: Any,
    lanes: dict,
    centerline_of: dict[int, np.ndarray],
    poly_of: dict[int, Any],
    config: StarMapConfig,
) -> tuple[int | None, list[np.ndarray]]:
    """The lane the focal agent occupies at the last observed step, and its successors."""
    hist = np.asarray(scene.focal_history, dtype=np.float64)
    finite = np.flatnonzero(np.all(np.isfinite(hist), axis=1))
    if len(finite) == 0 or not centerline_of:
        return None, []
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
