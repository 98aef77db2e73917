"""SUMO network -> AV2 map JSON (``log_map_archive_*.json``), converted once, cropped per scenario.

Conventions (the paper and AV2 leave these to us; see docs/sim.md):

* Every normal or junction-internal SUMO lane that permits a road vClass becomes one
  lane segment; sidewalks and walking areas are not lanes in AV2 and are dropped.
  ``lane_type``: bus-only -> BUS, bicycle-only -> BIKE, otherwise VEHICLE.
* Boundaries are the centerline offset by half the lane width. Between two lanes of
  one edge the mark is SOLID_WHITE when a lane change across it is forbidden for
  either side's class (SUMO ``changeLeft``/``changeRight``, or the target lane not
  permitting that class, e.g. a car into a bus lane), DASHED_WHITE otherwise.
  Outer boundaries: the rightmost road lane's right side is SOLID_WHITE (curb or
  sidewalk edge line); the leftmost lane's left side is DOUBLE_SOLID_YELLOW when the
  street carries the opposite direction, SOLID_YELLOW on one-way streets.
  Junction-internal lanes have ``is_intersection`` true and NONE marks.
* Neighbours are the adjacent road lanes of the same edge; predecessors/successors
  follow SUMO connections (through the internal lanes).
* Pedestrian crossings: the crossing lane's centerline offset by +-width/2 (edge1,
  edge2 run along the walking direction).
* Drivable areas: one polygon per normal edge (outer boundaries of its road lanes)
  and one per junction (convex hull of its internal road lanes).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracs_plugins.sim.geometry import convex_hull, dedupe, offset_polyline
from tracs_plugins.sim.netmodel import Lane, RoadNetwork

__all__ = ["AV2Map", "LANE_ID_BASE", "CROSSING_ID_BASE", "AREA_ID_BASE"]

LANE_ID_BASE = 10_000_000
CROSSING_ID_BASE = 20_000_000
AREA_ID_BASE = 30_000_000

#: The vClass a lane's own users have, for deciding whether a change is permitted.
_KIND_CLASS = {"VEHICLE": "passenger", "BUS": "bus", "BIKE": "bicycle"}


def _points(xy: np.ndarray) -> list[dict[str, float]]:
    r = np.round(xy, 2).tolist()
    return [{"x": x, "y": y, "z": 0.0} for x, y in r]


def _may_change(lane: Lane, target: Lane, left: bool) -> bool:
    cls = _KIND_CLASS[lane.kind or "VEHICLE"]
    rule = lane.change_left if left else lane.change_right
    return (rule is None or cls in rule) and cls in target.allowed


def _boundary_mark(right: Lane, left: Lane) -> str:
    ok = _may_change(right, left, left=True) and _may_change(left, right, left=False)
    return "DASHED_WHITE" if ok else "SOLID_WHITE"


@dataclass
class _Elements:
    ids: np.ndarray  # [N] int
    bbox: np.ndarray  # [N, 4] xmin, ymin, xmax, ymax
    records: list[dict[str, Any]]


def _bbox(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([xy.min(axis=0), xy.max(axis=0)])


class AV2Map:
    """The AV2 map elements of a whole SUMO network, ready to be cropped.

    Attributes:
        lane_id: SUMO lane id -> AV2 lane segment id (road lanes only).
        lane_type: SUMO lane id -> AV2 lane type (road lanes only).
    """

    def __init__(self, net: RoadNetwork) -> None:
        road = {lid: lane for lid, lane in net.lanes.items() if lane.kind is not None}
        shapes = {lid: dedupe(lane.shape) for lid, lane in road.items()}
        road = {lid: lane for lid, lane in road.items() if len(shapes[lid]) >= 2}
        order = sorted(road)
        self.lane_id: dict[str, int] = {lid: LANE_ID_BASE + i for i, lid in enumerate(order)}
        self.lane_type: dict[str, str] = {lid: road[lid].kind or "VEHICLE" for lid in order}
        succ = self._road_successors(net, set(road))
        pred: dict[str, list[str]] = {}
        for a, bs in succ.items():
            for b in bs:
                pred.setdefault(b, []).append(a)
        reverse = {(e.from_node, e.to_node) for e in net.edges.values() if e.function == "normal"}
        lanes, areas = [], []
        boundaries: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for lid in order:
            lane = road[lid]
            c = shapes[lid]
            boundaries[lid] = (offset_polyline(c, lane.width / 2), offset_polyline(c, -lane.width / 2))
        for lid in order:
            lane = road[lid]
            edge = net.edges[lane.edge]
            siblings = [i for i in edge.lanes if i in road]
            k = siblings.index(lid)
            right_n = siblings[k - 1] if k > 0 and lane.function == "normal" else None
            left_n = siblings[k + 1] if k + 1 < len(siblings) and lane.function == "normal" else None
            if lane.function == "internal":
                left_mark = right_mark = "NONE"
            else:
                right_mark = _boundary_mark(road[right_n], lane) if right_n else "SOLID_WHITE"
                if left_n:
                    left_mark = _boundary_mark(lane, road[left_n])
                else:
                    two_way = (edge.to_node, edge.from_node) in reverse
                    left_mark = "DOUBLE_SOLID_YELLOW" if two_way else "SOLID_YELLOW"
            left_b, right_b = boundaries[lid]
            rec = {
                "id": self.lane_id[lid],
                "is_intersection": lane.function == "internal",
                "lane_type": self.lane_type[lid],
                "left_lane_boundary": _points(left_b),
                "left_lane_mark_type": left_mark,
                "right_lane_boundary": _points(right_b),
                "right_lane_mark_type": right_mark,
                "left_neighbor_id": self.lane_id[left_n] if left_n else None,
                "right_neighbor_id": self.lane_id[right_n] if right_n else None,
                "predecessors": sorted(self.lane_id[p] for p in pred.get(lid, [])),
                "successors": sorted(self.lane_id[s] for s in succ.get(lid, [])),
                "centerline": _points(shapes[lid]),
            }
            lanes.append((rec, _bbox(np.concatenate([left_b, right_b]))))
        # drivable areas: per normal edge and per junction
        junction_pts: dict[str, list[np.ndarray]] = {}
        for eid in sorted(net.edges):
            edge = net.edges[eid]
            members = [i for i in edge.lanes if i in road]
            if not members:
                continue
            if edge.function == "internal":
                jid = eid[1:].rsplit("_", 1)[0]
                junction_pts.setdefault(jid, []).extend(np.concatenate(boundaries[i]) for i in members)
                continue
            ring = np.concatenate([boundaries[members[0]][1], boundaries[members[-1]][0][::-1]])
            areas.append(ring)
        for jid in sorted(junction_pts):
            hull = convex_hull(np.concatenate(junction_pts[jid]))
            if len(hull) >= 3:
                areas.append(hull)
        crossings = []
        for i, lid in enumerate(sorted(net.crossings)):
            lane = net.lanes[lid]
            c = dedupe(lane.shape)
            if len(c) < 2:
                continue
            e1, e2 = offset_polyline(c, lane.width / 2), offset_polyline(c, -lane.width / 2)
            rec = {"id": CROSSING_ID_BASE + i, "edge1": _points(e1), "edge2": _points(e2)}
            crossings.append((rec, _bbox(np.concatenate([e1, e2]))))
        self._lanes = self._pack(lanes)
        self._crossings = self._pack(crossings)
        self._areas = self._pack(
            [({"area_boundary": _points(ring), "id": AREA_ID_BASE + i}, _bbox(ring)) for i, ring in enumerate(areas)]
        )

    @staticmethod
    def _pack(items: list[tuple[dict[str, Any], np.ndarray]]) -> _Elements:
        if not items:
            return _Elements(np.zeros(0, dtype=np.int64), np.zeros((0, 4)), [])
        return _Elements(
            np.array([r["id"] for r, _ in items], dtype=np.int64), np.stack([b for _, b in items]), [r for r, _ in items]
        )

    @staticmethod
    def _road_successors(net: RoadNetwork, road: set[str]) -> dict[str, list[str]]:
        """Lane-graph successors restricted to road lanes; dropped lanes are bridged over."""
        out: dict[str, list[str]] = {}
        for src in road:
            seen: set[str] = set()
            result: list[str] = []
            stack = list(net.successors.get(src, []))
            while stack:
                nxt = stack.pop()
                if nxt in seen:
                    continue
                seen.add(nxt)
                if nxt in road:
                    result.append(nxt)
                elif nxt in net.lanes and net.lanes[nxt].function in ("normal", "internal"):
                    stack.extend(net.successors.get(nxt, []))
            out[src] = sorted(set(result))
        return out

    @property
    def num_lane_segments(self) -> int:
        return len(self._lanes.records)

    def crop(self, xmin: float, ymin: float, xmax: float, ymax: float) -> dict[str, Any]:
        """The AV2 map JSON dict of every element whose bounding box meets the query box.

        References (neighbours, predecessors, successors) to lanes outside the crop are
        removed, so every id in the file resolves.
        """
        def hit(el: _Elements) -> np.ndarray:
            b = el.bbox
            return np.flatnonzero((b[:, 0] <= xmax) & (b[:, 2] >= xmin) & (b[:, 1] <= ymax) & (b[:, 3] >= ymin))

        lane_idx = hit(self._lanes)
        kept = set(self._lanes.ids[lane_idx].tolist())
        lanes: dict[str, Any] = {}
        for i in lane_idx:
            rec = dict(self._lanes.records[i])
            rec["predecessors"] = [p for p in rec["predecessors"] if p in kept]
            rec["successors"] = [s for s in rec["successors"] if s in kept]
            for key in ("left_neighbor_id", "right_neighbor_id"):
                if rec[key] is not None and rec[key] not in kept:
                    rec[key] = None
            lanes[str(rec["id"])] = rec
        return {
            "drivable_areas": {str(self._areas.records[i]["id"]): self._areas.records[i] for i in hit(self._areas)},
            "lane_segments": lanes,
            "pedestrian_crossings": {
                str(self._crossings.records[i]["id"]): self._crossings.records[i] for i in hit(self._crossings)
            },
        }

    def crop_json(self, xmin: float, ymin: float, xmax: float, ymax: float) -> str:
        return json.dumps(self.crop(xmin, ymin, xmax, ymax), separators=(",", ":"))
