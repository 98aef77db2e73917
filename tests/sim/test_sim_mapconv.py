"""SUMO network -> AV2 map JSON on a hand-built junction with every lane kind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.sim.binaries import run_tool
from tracs_plugins.sim.mapconv import AV2Map
from tracs_plugins.sim.netmodel import read_network

NODES = """<nodes>
 <node id="W" x="-100" y="0" type="dead_end"/><node id="C" x="0" y="0" type="traffic_light"/>
 <node id="E" x="100" y="0" type="dead_end"/><node id="N" x="0" y="100" type="dead_end"/>
</nodes>"""
FULL = """   <lane index="0" allow="pedestrian" width="2.5"/>
   <lane index="1" allow="bicycle" width="1.6"/>
   <lane index="2" allow="bus emergency" width="3.4"/>
   <lane index="3" allow="passenger motorcycle bus moped" width="3.2" changeRight="bus emergency"/>
   <lane index="4" allow="passenger motorcycle bus moped" width="3.2"/>"""
SOLID = """   <lane index="0" allow="pedestrian" width="2.5"/>
   <lane index="1" allow="passenger motorcycle bus moped bicycle" width="3.2" changeLeft="emergency"/>
   <lane index="2" allow="passenger motorcycle bus moped bicycle" width="3.2" changeRight="emergency"/>"""
EDGES = f"""<edges>
 <edge id="WC" from="W" to="C" numLanes="5" speed="13.89">
{FULL}
 </edge>
 <edge id="CW" from="C" to="W" numLanes="5" speed="13.89">
{FULL}
 </edge>
 <edge id="CE" from="C" to="E" numLanes="3" speed="13.89">
{SOLID}
 </edge>
 <edge id="EC" from="E" to="C" numLanes="3" speed="13.89">
{SOLID}
 </edge>
 <edge id="CN" from="C" to="N" numLanes="2" speed="8.33">
   <lane index="0" allow="pedestrian" width="2.5"/>
   <lane index="1" allow="passenger motorcycle bus moped bicycle" width="3.2"/>
 </edge>
</edges>"""


@pytest.fixture(scope="module")
def junction(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("junction")
    (d / "n.nod.xml").write_text(NODES)
    (d / "e.edg.xml").write_text(EDGES)
    run_tool("netconvert", ["-n", str(d / "n.nod.xml"), "-e", str(d / "e.edg.xml"), "-o", str(d / "j.net.xml"),
                            "--crossings.guess", "--walkingareas", "--no-warnings"])
    net = read_network(d / "j.net.xml")
    m = AV2Map(net)
    return net, m, m.crop(-1e4, -1e4, 1e4, 1e4)


def _seg(m: AV2Map, data: dict, sumo_lane: str) -> dict:
    return data["lane_segments"][str(m.lane_id[sumo_lane])]


def test_lane_types_from_permissions(junction) -> None:
    net, m, data = junction
    assert "WC_0" not in m.lane_id  # sidewalks are not lanes in AV2
    assert [_seg(m, data, f"WC_{i}")["lane_type"] for i in (1, 2, 3, 4)] == ["BIKE", "BUS", "VEHICLE", "VEHICLE"]
    assert _seg(m, data, "CE_1")["lane_type"] == "VEHICLE"  # shared with bicycles: not bicycle-only


def test_marks_and_neighbours(junction) -> None:
    net, m, data = junction
    bike, bus, g1, g2 = (_seg(m, data, f"WC_{i}") for i in (1, 2, 3, 4))
    assert bike["right_lane_mark_type"] == "SOLID_WHITE" and bike["right_neighbor_id"] is None
    assert bike["left_lane_mark_type"] == "SOLID_WHITE"  # bicycles may not enter the bus lane
    assert bus["left_lane_mark_type"] == "SOLID_WHITE" == g1["right_lane_mark_type"]  # cars may not enter it
    assert g1["left_lane_mark_type"] == "DASHED_WHITE" == g2["right_lane_mark_type"]
    assert g2["left_lane_mark_type"] == "DOUBLE_SOLID_YELLOW"  # opposite direction beyond
    assert g1["left_neighbor_id"] == g2["id"] and g2["right_neighbor_id"] == g1["id"]
    ce1, ce2 = _seg(m, data, "CE_1"), _seg(m, data, "CE_2")
    assert ce1["left_lane_mark_type"] == "SOLID_WHITE" == ce2["right_lane_mark_type"]  # changeLeft/Right ban
    assert _seg(m, data, "CN_1")["left_lane_mark_type"] == "SOLID_YELLOW"  # one-way street


def test_lane_graph_through_the_junction(junction) -> None:
    net, m, data = junction
    segs = data["lane_segments"]
    g2 = _seg(m, data, "WC_4")
    assert g2["successors"], "the approach lane must lead into the junction"
    for sid in g2["successors"]:
        internal = segs[str(sid)]
        assert internal["is_intersection"] and internal["left_lane_mark_type"] == "NONE"
        assert g2["id"] in internal["predecessors"]
        for nxt in internal["successors"]:
            assert not segs[str(nxt)]["is_intersection"] or segs[str(nxt)]["successors"]
    exits = {segs[str(n)]["id"] for s in g2["successors"] for n in segs[str(s)]["successors"]}
    assert m.lane_id["CE_1"] in exits or m.lane_id["CE_2"] in exits


def test_geometry_and_areas(junction) -> None:
    from shapely.geometry import Point, Polygon
    from shapely.ops import unary_union

    net, m, data = junction
    for sumo_id, av2_id in m.lane_id.items():
        seg = data["lane_segments"][str(av2_id)]
        left = np.array([[p["x"], p["y"]] for p in seg["left_lane_boundary"]])
        right = np.array([[p["x"], p["y"]] for p in seg["right_lane_boundary"]])
        if not seg["is_intersection"]:
            width = np.linalg.norm(left - right, axis=1)
            assert np.allclose(width, net.lanes[sumo_id].width, atol=0.02)
    area = unary_union([Polygon([(p["x"], p["y"]) for p in a["area_boundary"]]) for a in data["drivable_areas"].values()])
    for seg in data["lane_segments"].values():
        for p in seg["centerline"]:
            assert area.buffer(0.05).contains(Point(p["x"], p["y"]))
    assert len(data["pedestrian_crossings"]) >= 3
    for xing in data["pedestrian_crossings"].values():
        e1 = np.array([[p["x"], p["y"]] for p in xing["edge1"]])
        e2 = np.array([[p["x"], p["y"]] for p in xing["edge2"]])
        assert np.allclose(np.linalg.norm(e1 - e2, axis=1), 4.0, atol=0.05)  # netconvert default width


def test_av2_loads_and_crop_resolves_references(junction, tmp_path: Path) -> None:
    from av2.map.map_api import ArgoverseStaticMap

    net, m, _ = junction
    west = net.lanes["WC_4"].shape  # crop to the western arm, away from the junction
    (x0, y0), (x1, y1) = west.min(axis=0), west.max(axis=0)
    cropped = m.crop(x0, y0 - 10, x0 + 0.3 * (x1 - x0), y1 + 10)
    ids = {int(k) for k in cropped["lane_segments"]}
    assert 0 < len(ids) < m.num_lane_segments
    for seg in cropped["lane_segments"].values():
        refs = seg["predecessors"] + seg["successors"] + [seg["left_neighbor_id"], seg["right_neighbor_id"]]
        assert all(r in ids for r in refs if r is not None)
    path = tmp_path / "log_map_archive_x.json"
    path.write_text(json.dumps(cropped))
    static = ArgoverseStaticMap.from_json(path)
    assert set(static.vector_lane_segments) == ids
    assert {ls.lane_type.value for ls in static.vector_lane_segments.values()} == {"BIKE", "BUS", "VEHICLE"}


def test_signal_programs_are_read(junction) -> None:
    net, _, _ = junction
    assert set(net.tls) == {"C"}
    crossings = {k for k in net.controlled if net.edges.get(k) is not None and net.edges[k].function == "crossing"}
    vias = {k for k in net.controlled if k in net.lanes and net.lanes[k].function == "internal"}
    assert crossings and vias
    assert all(tl == "C" for tl, _ in net.controlled.values())
