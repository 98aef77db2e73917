"""Mid-block jaywalking: unmarked crossings that only rule-breaking pedestrians are routed over.

SUMO pedestrians only walk where lanes permit them, so crossing a street away from a
marked crossing needs a place in the network to do it. Here a share of straight streets
with sidewalks is split at its middle by a plain priority node (``midblock<i>``) that
carries an explicit SUMO ``<crossing priority="false">`` (pedestrians yield to traffic,
no marking, no signal). Two networks result:

* ``net.net.xml`` (simulated) with the mid-block crossings;
* ``net.compliant.net.xml``: that network reloaded with its mid-block crossings discarded
  (``<crossing discard="true">``), identical edges otherwise: compliant pedestrians are
  routed on it with SUMO's ``duarouter``, so their walks never contain one.

Mid-block jaywalkers start on the sidewalk of a split street, walk to its mid node,
cross there (an explicit ``<walk>`` over the two halves on opposite sides) and then
continue on a SUMO-routed person trip. The mid-block crossings are kept out of
``RoadNetwork.crossings``, so the AV2 map has no ``pedestrian_crossings`` there.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from tracs_plugins.sim.binaries import run_tool
from tracs_plugins.sim.errors import NetworkError

__all__ = ["MIDBLOCK_PREFIX", "COMPLIANT_NET", "is_midblock_node", "has_midblock_crossings", "split_streets",
           "write_crossing_file", "write_compliant_network", "route_persons"]

#: Node id prefix of the mid-block split nodes (their crossings are ``:midblock<i>_c<j>``).
MIDBLOCK_PREFIX = "midblock"
#: File name of the network without mid-block crossings (next to ``net.net.xml``).
COMPLIANT_NET = "net.compliant.net.xml"

logger = logging.getLogger(__name__)


def is_midblock_node(node_id: str | None) -> bool:
    """Whether a junction (or a ``:<junction>_...`` internal edge id without the colon) is a split node."""
    return bool(node_id) and str(node_id).startswith(MIDBLOCK_PREFIX)


def split_streets(edges_xml: Path, nodes_xml: Path, fraction: float, min_length_m: float,
                  rng: np.random.Generator) -> list[tuple[str, list[str]]]:
    """Split ``fraction`` of the straight two-way streets with sidewalks at their middle (in place).

    Returns ``(node id, [the four half-edge ids])`` per split street. Only streets without a
    custom ``shape`` and at least ``min_length_m`` long are eligible (a crossing needs room).
    """
    etree, ntree = ET.parse(edges_xml), ET.parse(nodes_xml)
    eroot, nroot = etree.getroot(), ntree.getroot()
    nodes = {n.get("id"): n for n in nroot if n.tag == "node"}
    edges = sorted((e for e in eroot if e.tag == "edge"), key=lambda e: e.get("id", ""))
    by_pair = {(e.get("from"), e.get("to")): e for e in edges}
    splits: list[tuple[str, list[str]]] = []
    for e in edges:
        a, b = e.get("from"), e.get("to")
        back = by_pair.get((b, a))
        if back is None or str(a) > str(b) or e.get("shape") or back.get("shape"):
            continue
        lanes = [ln for ln in e if ln.tag == "lane"]
        if not lanes or lanes[0].get("allow") != "pedestrian":
            continue
        pa = np.array([float(nodes[a].get("x", 0)), float(nodes[a].get("y", 0))])
        pb = np.array([float(nodes[b].get("x", 0)), float(nodes[b].get("y", 0))])
        if float(np.hypot(*(pb - pa))) < min_length_m or rng.random() >= fraction:
            continue
        mid_id = f"{MIDBLOCK_PREFIX}{len(splits)}"
        m = 0.5 * (pa + pb)
        ET.SubElement(nroot, "node", {"id": mid_id, "x": f"{m[0]:.2f}", "y": f"{m[1]:.2f}", "type": "priority"})
        halves = []
        for edge in (e, back):
            second = ET.fromstring(ET.tostring(edge))
            second.set("id", f"{edge.get('id')}-{mid_id}")
            second.set("from", mid_id)
            edge.set("to", mid_id)
            eroot.append(second)
            halves += [str(edge.get("id")), str(second.get("id"))]
        splits.append((mid_id, halves))  # [a->m, m->b, b->m, m->a]
    etree.write(edges_xml, encoding="utf-8", xml_declaration=True)
    ntree.write(nodes_xml, encoding="utf-8", xml_declaration=True)
    return splits


def write_crossing_file(splits: list[tuple[str, list[str]]], width_m: float, path: Path) -> None:
    """The ``.con.xml`` with one unprioritised (pedestrians yield), unsignalled crossing per mid node."""
    keep = ET.Element("connections")
    for node, (am, _mb, _bm, ma) in splits:
        ET.SubElement(keep, "crossing", {"node": node, "edges": f"{am} {ma}", "priority": "false",
                                         "width": f"{width_m:.2f}"})
    ET.ElementTree(keep).write(path, encoding="utf-8", xml_declaration=True)


def _midblock_crossings(net: Path) -> list[tuple[str, str]]:
    """``(node, crossingEdges)`` of every mid-block crossing in a built ``net``."""
    out = []
    for el in ET.parse(net).getroot():
        eid = el.get("id", "")
        if el.tag == "edge" and el.get("function") == "crossing" and is_midblock_node(eid[1:]):
            out.append((eid[1:].rsplit("_", 1)[0], el.get("crossingEdges", "")))
    return out


def has_midblock_crossings(net: Path) -> bool:
    return bool(_midblock_crossings(net))


def write_compliant_network(net: Path, out: Path) -> Path:
    """``net`` rebuilt by netconvert with every mid-block crossing discarded (same edges otherwise).

    Discarding works on crossings of a loaded network (not on guessed ones), so this reads the
    built ``net`` and names each mid-block crossing by its ``crossingEdges`` as written there.
    """
    drop = ET.Element("connections")
    for node, edges in _midblock_crossings(net):
        ET.SubElement(drop, "crossing", {"node": node, "edges": edges, "discard": "true"})
    con = out.with_name(out.name + ".con.xml")
    ET.ElementTree(drop).write(con, encoding="utf-8", xml_declaration=True)
    run_tool("netconvert", ["-s", str(net), "-x", str(con), "-o", str(out), "--offset.disable-normalization",
                            "--no-warnings"])
    return out


def route_persons(net: Path, persons: Path, out: Path, seed: int) -> Path:
    """Route person trips with ``duarouter`` on ``net`` (the network without mid-block crossings).

    A walk lists normal edges only. Two consecutive edges that are the opposite halves of one
    split street meet at both of their nodes; duarouter means the far (marked) junction, but
    the simulation would take the mid node and cross there. Such persons are left out
    (logged): they would be compliant pedestrians jaywalking. duarouter's copies of the vTypes
    (with ``maxSpeed`` rewritten) are dropped: the main route file defines them.
    """
    raw = out.with_name(out.name + ".raw.xml")
    run_tool("duarouter", ["-n", str(net), "--route-files", str(persons), "-o", str(raw), "--seed", str(seed),
                           "--ignore-errors", "--no-warnings", "--no-step-log"])
    if not raw.is_file():
        raise NetworkError(f"duarouter wrote no routes at {raw}; check the person file {persons}")
    ends = {el.get("id", ""): frozenset((el.get("from"), el.get("to"))) for el in ET.parse(net).getroot()
            if el.tag == "edge" and el.get("function", "normal") == "normal"}
    tree = ET.parse(raw)
    root = tree.getroot()
    for vtype in [el for el in root if el.tag == "vType"]:  # duarouter rewrites maxSpeed; the route file has ours
        root.remove(vtype)
    dropped = 0
    for person in [el for el in root if el.tag == "person"]:
        for walk in person.iter("walk"):
            edges = walk.get("edges", "").split()
            if any(ends.get(a) == ends.get(b) and any(is_midblock_node(n) for n in ends.get(a, ()))
                   for a, b in zip(edges, edges[1:], strict=False)):
                root.remove(person)
                dropped += 1
                break
    if dropped:
        logger.info("left out %d compliant pedestrians whose walk turns across a split street", dropped)
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return out
