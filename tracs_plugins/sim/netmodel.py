"""A SUMO ``.net.xml`` read into plain Python/numpy: lanes, edges, lane graph, junctions.

Only what the map conversion and the checks need is kept. Permissions follow
SUMO's semantics: ``allow`` lists the permitted vClasses, ``disallow`` the
forbidden ones, neither means all; ``changeLeft``/``changeRight`` list the
vClasses that may change lanes in that direction (absent: all).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from tracs_plugins.sim.errors import NetworkError
from tracs_plugins.sim.midblock import is_midblock_node

__all__ = ["Lane", "Edge", "Junction", "TlsProgram", "RoadNetwork", "read_network", "lane_kind", "ROAD_CLASSES"]

#: vClasses that make a lane a road lane (a sidewalk allows none of them).
ROAD_CLASSES = frozenset({"passenger", "bus", "bicycle", "motorcycle", "moped", "taxi", "delivery", "truck",
                          "coach", "emergency", "evehicle", "private", "authority", "hov", "trailer", "scooter"})


@cache
def _all_classes() -> frozenset[str]:
    from sumolib.net.lane import SUMO_VEHICLE_CLASSES  # type: ignore[import-untyped]

    return frozenset(SUMO_VEHICLE_CLASSES)


def _permissions(allow: str | None, disallow: str | None) -> frozenset[str]:
    everything = _all_classes()
    if allow is not None:
        return frozenset(allow.split()) if allow != "all" else everything
    if disallow is not None:
        return everything - frozenset(disallow.split())
    return everything


def _shape(text: str | None, where: str) -> np.ndarray:
    if not text:
        raise NetworkError(f"{where}: lane without a `shape`; rebuild the network with netconvert")
    pts = np.array([[float(v) for v in p.split(",")[:2]] for p in text.split()], dtype=np.float64)
    return pts


def lane_kind(allowed: frozenset[str]) -> str | None:
    """AV2 ``lane_type`` of a lane with these permissions, or None for non-road lanes (sidewalks).

    Bus-only (bus, neither passenger nor bicycle) -> BUS; bicycle-only -> BIKE; other road lanes -> VEHICLE.
    """
    if not allowed & ROAD_CLASSES:
        return None
    if "bus" in allowed and "passenger" not in allowed and "bicycle" not in allowed:
        return "BUS"
    if "bicycle" in allowed and "passenger" not in allowed and "bus" not in allowed:
        return "BIKE"
    return "VEHICLE"


@dataclass
class Lane:
    """One SUMO lane (normal, internal junction lane, crossing or walking area)."""

    id: str
    edge: str
    index: int
    function: str  # "normal", "internal", "crossing", "walkingarea"
    allowed: frozenset[str]
    speed: float
    width: float
    shape: np.ndarray  # [n, 2] centerline in the direction of travel
    change_left: frozenset[str] | None = None
    change_right: frozenset[str] | None = None

    @property
    def kind(self) -> str | None:
        return lane_kind(self.allowed) if self.function in ("normal", "internal") else None


@dataclass
class Edge:
    id: str
    function: str
    from_node: str | None
    to_node: str | None
    lanes: list[str] = field(default_factory=list)  # right to left (SUMO index order)


@dataclass
class Junction:
    id: str
    type: str
    shape: np.ndarray  # [n, 2], possibly empty


@dataclass
class TlsProgram:
    """A fixed-time traffic-light program: phase durations (s) and link state strings."""

    offset: float
    durations: np.ndarray  # [P]
    states: list[str]  # [P], one character per link index ('r' red, 'y' yellow, 'G'/'g' green, ...)

    def red(self, link: int, times: np.ndarray) -> np.ndarray:
        """Whether ``link`` shows red at each of ``times`` (seconds, vectorised)."""
        cycle = float(self.durations.sum())
        ends = np.cumsum(self.durations)
        phase = np.searchsorted(ends, np.mod(times - self.offset, cycle), side="right")
        red_by_phase = np.array([st[link] == "r" if link < len(st) else False for st in self.states])
        return red_by_phase[np.minimum(phase, len(self.states) - 1)]


@dataclass
class RoadNetwork:
    """Everything the bridge needs from a ``.net.xml``."""

    path: Path
    lanes: dict[str, Lane]
    edges: dict[str, Edge]
    junctions: dict[str, Junction]
    successors: dict[str, list[str]]  # lane id -> lane ids reachable next (via internal lanes)
    crossings: list[str]  # lane ids of pedestrian crossings
    tls: dict[str, TlsProgram] = field(default_factory=dict)
    #: signal-controlled entries: internal lane id (vehicles) or crossing edge id (pedestrians) -> (tl, link)
    controlled: dict[str, tuple[str, int]] = field(default_factory=dict)
    #: lane ids of the unmarked mid-block crossings (not in ``crossings``: never exported to AV2)
    midblock_crossings: list[str] = field(default_factory=list)

    def midblock_walks(self) -> list[tuple[str, str]]:
        """``(X->M, M->X)`` half-edge pairs on opposite sides of a street split by a mid-block node M."""
        by_nodes = {(e.from_node, e.to_node): e.id for e in self.edges.values() if e.function == "normal"}
        out = [(eid, by_nodes[(m, x)]) for (x, m), eid in by_nodes.items()
               if is_midblock_node(m) and (m, x) in by_nodes]
        return sorted(out)

    def lane_kinds(self) -> set[str]:
        return {k for lane in self.lanes.values() if (k := lane.kind) is not None}

    def edges_allowing(self, vclass: str) -> list[str]:
        """Normal edges with at least one lane permitting ``vclass`` (sorted: deterministic)."""
        out = []
        for edge in self.edges.values():
            if edge.function == "normal" and any(vclass in self.lanes[i].allowed for i in edge.lanes):
                out.append(edge.id)
        return sorted(out)

    def has_traffic_lights(self) -> bool:
        return any(j.type.startswith("traffic_light") for j in self.junctions.values())


def read_network(path: str | Path) -> RoadNetwork:
    """Parse a SUMO ``.net.xml``; raise :class:`NetworkError` naming the file when it is not one."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise NetworkError(f"{path}: cannot read the SUMO network ({exc}); give a .net.xml written by netconvert") from exc
    if root.tag != "net":
        raise NetworkError(f"{path}: root element <{root.tag}>, expected <net>; give a SUMO .net.xml")
    lanes: dict[str, Lane] = {}
    edges: dict[str, Edge] = {}
    junctions: dict[str, Junction] = {}
    successors: dict[str, list[str]] = {}
    crossings: list[str] = []
    midblock: list[str] = []
    tls: dict[str, TlsProgram] = {}
    controlled: dict[str, tuple[str, int]] = {}
    for el in root:
        if el.tag == "edge":
            eid = el.get("id", "")
            function = el.get("function", "normal")
            edge = Edge(eid, function, el.get("from"), el.get("to"))
            for ln in el:
                if ln.tag != "lane":
                    continue
                lid = ln.get("id", "")
                cl, cr = ln.get("changeLeft"), ln.get("changeRight")
                lane = Lane(
                    id=lid, edge=eid, index=int(ln.get("index", "0")), function=function,
                    allowed=_permissions(ln.get("allow"), ln.get("disallow")),
                    speed=float(ln.get("speed", "13.89")), width=float(ln.get("width", "3.2")),
                    shape=_shape(ln.get("shape"), f"{path}: lane {lid}"),
                    change_left=None if cl is None else frozenset(cl.split()),
                    change_right=None if cr is None else frozenset(cr.split()),
                )
                lanes[lid] = lane
                edge.lanes.append(lid)
                if function == "crossing":
                    (midblock if is_midblock_node(eid[1:]) else crossings).append(lid)
            edge.lanes.sort(key=lambda i: lanes[i].index)
            edges[eid] = edge
        elif el.tag == "junction":
            shape_text = el.get("shape")
            shape = _shape(shape_text, f"{path}: junction") if shape_text else np.zeros((0, 2))
            junctions[el.get("id", "")] = Junction(el.get("id", ""), el.get("type", ""), shape)
        elif el.tag == "connection":
            src = f"{el.get('from')}_{el.get('fromLane')}"
            via = el.get("via")
            dst = via if via else f"{el.get('to')}_{el.get('toLane')}"
            successors.setdefault(src, []).append(dst)
            if el.get("tl") is not None and el.get("linkIndex") is not None:
                target = via if via else str(el.get("to"))  # crossings: pedestrians report the edge
                controlled[target] = (str(el.get("tl")), int(el.get("linkIndex", "0")))
        elif el.tag == "tlLogic" and el.get("type", "static") == "static":
            phases = [ph for ph in el if ph.tag == "phase"]
            if phases:
                tls[el.get("id", "")] = TlsProgram(
                    float(el.get("offset", "0")),
                    np.array([float(ph.get("duration", "0")) for ph in phases]),
                    [ph.get("state", "") for ph in phases],
                )
    if not lanes:
        raise NetworkError(f"{path}: the network has no lanes")
    controlled = {k: v for k, v in controlled.items() if v[0] in tls}  # actuated programs are not replayed
    return RoadNetwork(path, lanes, edges, junctions, successors, crossings, tls, controlled, midblock)
