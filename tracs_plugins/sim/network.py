"""Build one episode's SUMO network: a netgenerate topology turned into multi-modal streets.

netgenerate draws the topology (grid, spider or random) and writes it as plain XML;
every street then gets an explicit lane layout, right to left::

    sidewalk (pedestrian) | bike lane (bicycle) | bus lane (bus) | general lanes

each present with the configured probability, the same for both directions of a
street. netconvert rebuilds the network with guessed pedestrian crossings and
walking areas and the chosen junctions as traffic lights. Lane-change bans
(``changeLeft``/``changeRight``) on some multi-lane streets give solid lines.
"""

from __future__ import annotations

import logging
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from tracs_plugins.sim.binaries import run_tool
from tracs_plugins.sim.config import NetworkConfig
from tracs_plugins.sim.errors import NetworkError
from tracs_plugins.sim.midblock import (
    COMPLIANT_NET,
    has_midblock_crossings,
    split_streets,
    write_compliant_network,
    write_crossing_file,
)

__all__ = ["build_network", "GENERAL_ALLOW", "BUS_LANE_ALLOW", "BIKE_LANE_ALLOW", "SIDEWALK_ALLOW"]

logger = logging.getLogger(__name__)

#: vClasses of general-traffic lanes (bicycles join them where a street has no bike lane).
GENERAL_ALLOW = "passenger motorcycle bus moped taxi delivery emergency"
BUS_LANE_ALLOW = "bus emergency"
BIKE_LANE_ALLOW = "bicycle"
SIDEWALK_ALLOW = "pedestrian"
#: Only these may change lanes where changing is banned (SUMO has no "nobody" value).
_NO_CHANGE = "emergency"


def _netgenerate_args(kind: str, cfg: NetworkConfig, seed: int) -> list[str]:
    common = ["--seed", str(seed), "--default.lanenumber", "1", "--no-turnarounds.except-deadend"]
    if kind == "grid":
        return ["--grid", "--grid.number", str(cfg.grid_number), "--grid.length", str(cfg.block_length_m),
                "--grid.attach-length", str(cfg.attach_length_m), *common]
    if kind == "spider":
        return ["--spider", "--spider.arm-number", str(cfg.spider_arms), "--spider.circle-number",
                str(cfg.spider_circles), "--spider.space-radius", str(cfg.spider_radius_m),
                "--spider.omit-center", *common]
    return ["--rand", "--rand.iterations", str(cfg.rand_iterations), "--rand.min-distance",
            str(0.8 * cfg.block_length_m), "--rand.max-distance", str(1.6 * cfg.block_length_m),
            "--rand.min-angle", "60", "--rand.grid", *common]


def _street_key(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


def _layout_edges(edges_xml: Path, nodes_xml: Path, cfg: NetworkConfig, rng: np.random.Generator) -> None:
    """Rewrite the plain edge/node files in place with the lane layout and junction types."""
    etree = ET.parse(edges_xml)
    edges = [e for e in etree.getroot() if e.tag == "edge"]
    streets: dict[tuple[str, str], dict[str, object]] = {}
    degree: dict[str, set[str]] = {}
    for e in sorted(edges, key=lambda e: e.get("id", "")):
        a, b = e.get("from", ""), e.get("to", "")
        degree.setdefault(a, set()).add(b)
        degree.setdefault(b, set()).add(a)
        key = _street_key(a, b)
        if key not in streets:
            streets[key] = {
                "general": int(rng.choice(cfg.lanes)),
                "speed": float(rng.choice(cfg.speed_limits_kmh)) / 3.6,
                "sidewalk": bool(rng.random() < cfg.sidewalk_fraction),
                "bike": bool(rng.random() < cfg.bike_lane_fraction),
                "bus": bool(rng.random() < cfg.bus_lane_fraction),
                "solid": bool(rng.random() < cfg.solid_line_fraction),
            }
    for e in edges:
        s = streets[_street_key(e.get("from", ""), e.get("to", ""))]
        for child in list(e):
            if child.tag == "lane":
                e.remove(child)
        lanes: list[dict[str, str]] = []
        if s["sidewalk"]:
            lanes.append({"allow": SIDEWALK_ALLOW, "width": f"{cfg.sidewalk_width_m:.2f}"})
        if s["bike"]:
            lanes.append({"allow": BIKE_LANE_ALLOW, "width": f"{cfg.bike_lane_width_m:.2f}"})
        if s["bus"]:
            lanes.append({"allow": BUS_LANE_ALLOW, "width": f"{cfg.bus_lane_width_m:.2f}"})
        general = GENERAL_ALLOW.split()
        if s["bus"]:  # where a street has a bus lane, buses must use it (for every turn)
            general.remove("bus")
        if not s["bike"]:  # without a bike lane, cyclists share the general lanes
            general.append("bicycle")
        general_allow = " ".join(general)
        first_general = len(lanes)
        for i in range(int(s["general"])):  # type: ignore[call-overload]
            lane = {"allow": general_allow, "width": f"{cfg.lane_width_m:.2f}"}
            if s["solid"] and int(s["general"]) > 1:  # type: ignore[call-overload]
                if i > 0:
                    lane["changeRight"] = _NO_CHANGE
                if i < int(s["general"]) - 1:  # type: ignore[call-overload]
                    lane["changeLeft"] = _NO_CHANGE
            lanes.append(lane)
        if s["bus"]:  # passenger cars may not change into the bus lane (SUMO: only buses may)
            lanes[first_general]["changeRight"] = BUS_LANE_ALLOW
        e.set("numLanes", str(len(lanes)))
        e.set("speed", f"{s['speed']:.2f}")
        for attr in ("type", "spreadType"):
            e.attrib.pop(attr, None)
        for index, lane in enumerate(lanes):
            ET.SubElement(e, "lane", {"index": str(index), **lane})
    etree.write(edges_xml, encoding="utf-8", xml_declaration=True)

    ntree = ET.parse(nodes_xml)
    for n in sorted(ntree.getroot(), key=lambda n: n.get("id", "")):
        if n.tag != "node":
            continue
        n.attrib.pop("tl", None)
        legs = len(degree.get(n.get("id", ""), ()))
        if legs >= 3 and rng.random() < cfg.traffic_light_fraction:
            n.set("type", "traffic_light")
        elif legs >= 2:
            n.set("type", "priority")
        else:
            n.set("type", "dead_end")
    ntree.write(nodes_xml, encoding="utf-8", xml_declaration=True)


def build_network(cfg: NetworkConfig, kind: str, seed: int, workdir: Path, midblock: bool = False) -> Path:
    """Write ``<workdir>/net.net.xml`` for one episode and return its path.

    With ``cfg.net_file`` set the user's network is copied unchanged (``kind`` unused).
    With ``midblock`` (``violations.jaywalking_midblock > 0``) a share of the streets gets an
    unmarked mid-block crossing, and ``<workdir>/net.compliant.net.xml`` (the same network
    without them) is written for routing compliant pedestrians (see ``midblock.py``).
    """
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "net.net.xml"
    if cfg.net_file is not None:
        shutil.copyfile(cfg.net_file, out)
        if midblock and has_midblock_crossings(out):  # a network built here before, used as a user network
            write_compliant_network(out, workdir / COMPLIANT_NET)
        return out
    prefix = workdir / "plain"
    run_tool("netgenerate", [*_netgenerate_args(kind, cfg, seed), "-o", str(workdir / "topology.net.xml"),
                             "--plain-output-prefix", str(prefix)])
    nodes, edges = Path(f"{prefix}.nod.xml"), Path(f"{prefix}.edg.xml")
    if not nodes.is_file() or not edges.is_file():
        raise NetworkError(f"netgenerate wrote no plain files under {prefix}; check the `network` config")
    _layout_edges(edges, nodes, cfg, np.random.default_rng(seed))
    splits: list[tuple[str, list[str]]] = []
    if midblock:  # own stream: the layout above is the same with and without mid-block crossings;
        # no eligible street -> no split, and check_network names the fields to change
        splits = split_streets(edges, nodes, cfg.midblock_crossing_fraction, cfg.midblock_min_length_m,
                               np.random.default_rng([seed, 7]))
    extra: list[str] = []
    if splits:
        write_crossing_file(splits, cfg.crossing_width_m, workdir / "midblock.con.xml")
        extra = ["--connection-files", str(workdir / "midblock.con.xml")]
    _netconvert(nodes, edges, out, extra, cfg, seed)
    if splits:
        write_compliant_network(out, workdir / COMPLIANT_NET)
    return out


def _netconvert(nodes: Path, edges: Path, out: Path, extra: list[str], cfg: NetworkConfig, seed: int) -> None:
    run_tool("netconvert", [
        "--node-files", str(nodes), "--edge-files", str(edges), *extra, "-o", str(out),
        "--crossings.guess", "--walkingareas", "--default.crossing-width", str(cfg.crossing_width_m),
        "--tls.default-type", "static", "--tls.crossing-min.time", "6",
        "--no-turnarounds.except-deadend", "--junctions.corner-detail", "5",
        "--junctions.internal-link-detail", str(cfg.internal_link_detail),
        "--junctions.limit-turn-speed", f"{cfg.turn_lateral_accel_ms2:g}",
        "--default.junctions.radius", f"{cfg.junction_radius_m:g}",
        "--offset.disable-normalization", "--seed", str(seed), "--no-warnings",
    ])
