"""Violations measured in the simulated states (not just injected): what the data really shows.

Measured from the lane/edge each agent occupies (SUMO FCD) and its speed:

* ``speeding``: faster than 1.1 x the lane's limit for at least 1 s;
* ``bus_lane``: a non-bus agent on a bus-only lane for at least 0.5 s;
* ``cyclist_off_bike_lane``: a cyclist in a general lane of a street that has a bike lane, >= 0.5 s;
* ``red_light`` (vehicles, motorcyclists, cyclists, buses) and ``jaywalking`` (pedestrians):
  entering a signal-controlled junction lane or crossing while its signal is red, the
  fixed-time programs of the network replayed for every step (red in the step before
  the entry and in the step of it, so a change of phase during the step does not count);
* ``jaywalking_midblock``: a pedestrian position (x, y) over the drivable area (a road lane's
  polygon, shrunk by ``ROAD_INSET_M``, less the sidewalks and walking areas), more than
  ``MIDBLOCK_CLEARANCE_M`` from every junction (a mid-block split node is none) and from every
  pedestrian crossing the AV2 map has, for at least 0.5 s. Geometric, from the states alone:
  it does not look at which SUMO lane the pedestrian reports.
* ``pedestrian_speeding``: a pedestrian faster than ``PEDESTRIAN_LIMIT_KMH`` (5 km/h, the shipped
  pedestrian rule's ``speed <= 5``) for at least ``MIN_PEDESTRIAN_SPEEDING_S`` (0.5 s) in a row, the
  speed taken as the scorer does (``tracs_plugins.starmap.kinematics``): backward differences of
  the positions, not SUMO's reported speed. "In a row" because SUMO's striping model shifts a
  pedestrian's position by ~0.1-1 m in single steps where it enters, leaves or turns on a walking
  area (its path there is a polyline; the lateral offset jumps at the corners): such one-step
  spikes are position artefacts, not walking faster.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tracs_plugins.sim.midblock import is_midblock_node
from tracs_plugins.sim.netmodel import RoadNetwork
from tracs_plugins.sim.simulate import Trajectories

__all__ = ["LocationTable", "observed_violations", "midblock_states", "position_speed", "MEASURED", "KIND_CODES",
           "MIDBLOCK_CLEARANCE_M", "PEDESTRIAN_LIMIT_KMH"]

KIND_CODES = {"VEHICLE": 0, "BUS": 1, "BIKE": 2, "sidewalk": 3, "crossing": 4, "walkingarea": 5}
MEASURED: tuple[str, ...] = ("speeding", "bus_lane", "red_light", "cyclist_off_bike_lane", "jaywalking",
                             "jaywalking_midblock", "pedestrian_speeding")
SPEED_TOLERANCE = 1.1
MIN_SPEEDING_S = 1.0
MIN_LANE_S = 0.5
#: The shipped pedestrian rule's limit (``slow_pedestrian if speed <= 5.``, km/h).
PEDESTRIAN_LIMIT_KMH = 5.0
MIN_PEDESTRIAN_SPEEDING_S = 0.5
#: A pedestrian over the road this far from every exported crossing and junction is crossing mid-block.
MIDBLOCK_CLEARANCE_M = 5.0
#: Road polygons are shrunk by this much, so a pedestrian at the curb edge of a sidewalk is not "on the road".
ROAD_INSET_M = 0.5  # a pedestrian's half-width (0.3 m) plus SUMO's lateral slack at walking-area edges


@dataclass
class LocationTable:
    """Per FCD location (lane or pedestrian edge): kind code, speed limit, street has a bike lane."""

    kind: np.ndarray  # [L] int (-1 unknown)
    limit: np.ndarray  # [L] m/s (inf where none)
    has_bike_lane: np.ndarray  # [L] bool
    signal: np.ndarray  # [L] row of ``red`` for signal-controlled entries, -1 elsewhere
    red: np.ndarray  # [K, S] the controlled entry shows red at episode step s
    #: prepared shapely geometry where a pedestrian is crossing mid-block (see ``_midblock_area``), or None
    midblock_area: Any = None

    @classmethod
    def build(cls, net: RoadNetwork, locations: np.ndarray, num_steps: int = 0, dt: float = 0.1) -> LocationTable:
        kind = np.full(len(locations), -1, dtype=np.int64)
        limit = np.full(len(locations), np.inf)
        bike = np.zeros(len(locations), dtype=bool)
        edge_bike = {eid: any(net.lanes[i].kind == "BIKE" for i in e.lanes) for eid, e in net.edges.items()}
        by_function = {"normal": "sidewalk", "crossing": "crossing", "walkingarea": "walkingarea"}
        for i, name in enumerate(locations.tolist()):  # one entry per distinct lane/edge, not per state
            lane = net.lanes.get(name)
            if lane is not None:
                code = lane.kind or by_function.get(lane.function)
                kind[i] = KIND_CODES[code] if code else -1
                limit[i] = lane.speed
                bike[i] = edge_bike.get(lane.edge, False) and lane.function == "normal"
                continue
            edge = net.edges.get(name)  # pedestrians report edges
            if edge is not None and edge.function in by_function:
                kind[i] = KIND_CODES[by_function[edge.function]]
        signal = np.full(len(locations), -1, dtype=np.int64)
        rows: list[np.ndarray] = []
        times = np.arange(num_steps) * dt
        for i, name in enumerate(locations.tolist()):
            link = net.controlled.get(name)
            if link is not None:
                signal[i] = len(rows)
                rows.append(net.tls[link[0]].red(link[1], times))
        red = np.stack(rows) if rows else np.zeros((0, num_steps), dtype=bool)
        return cls(kind, limit, bike, signal, red, _midblock_area(net))


def _midblock_area(net: RoadNetwork) -> Any:
    """Road lanes (outline inset) less sidewalks, walking areas and the clearance around junctions and marked crossings.

    One prepared polygon, so measuring is a single vectorised point-in-polygon test.
    """
    import shapely

    def strips(ids: list[str], inset: float) -> Any:  # lanes fused first, then the outline inset
        lanes = [net.lanes[i] for i in ids if len(net.lanes[i].shape) >= 2]
        if not lanes:
            return None
        lines = np.array([shapely.LineString(ln.shape) for ln in lanes], dtype=object)  # per lane, once per episode
        widths = np.array([ln.width for ln in lanes]) / 2.0 + 0.01  # overlap a hair: no seams between lanes
        geom = shapely.union_all(shapely.buffer(lines, widths, cap_style="flat"))
        return shapely.buffer(geom, -inset) if inset > 0 else geom

    road = strips([i for i, ln in net.lanes.items() if ln.kind is not None], ROAD_INSET_M)
    # where a sidewalk or a walking area overlaps a road lane (inner corners of sharp bends), it is still sidewalk
    sidewalks = strips([i for i, ln in net.lanes.items() if ln.kind is None and ln.function == "normal"], 0.0)
    areas = [shapely.Polygon(ln.shape).buffer(0) for ln in net.lanes.values()
             if ln.function == "walkingarea" and len(ln.shape) >= 3]
    # near a junction is not mid-block (SUMO's walking-area paths cut across its corners and around
    # dead ends); the unmarked mid-block split nodes are not junctions of the street
    junctions = [shapely.Polygon(j.shape).buffer(MIDBLOCK_CLEARANCE_M) for j in net.junctions.values()
                 if len(j.shape) >= 3 and not is_midblock_node(j.id)]
    marked = strips(list(net.crossings), 0.0)
    near_marked = None if marked is None else shapely.buffer(marked, MIDBLOCK_CLEARANCE_M)
    if road is None:
        return None
    excluded = shapely.union_all([g for g in (sidewalks, near_marked, *areas, *junctions) if g is not None])
    area = shapely.difference(road, excluded) if not excluded.is_empty else road
    shapely.prepare(area)
    return area


def midblock_states(table: LocationTable, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Which positions (any shape, NaN = absent) lie over the road away from junctions and marked crossings."""
    import shapely

    out = np.zeros(x.shape, dtype=bool)
    ok = np.isfinite(x) & np.isfinite(y)
    if table.midblock_area is not None and ok.any():
        out[ok] = shapely.contains_xy(table.midblock_area, x[ok], y[ok])
    return out


def position_speed(x: np.ndarray, y: np.ndarray, dt: float) -> np.ndarray:
    """``[..., S]`` speed (m/s) of step s from positions s-1 and s, the scorer's backward difference (NaN at s=0/absent)."""
    out = np.full(x.shape, np.nan)
    out[..., 1:] = np.hypot(np.diff(x, axis=-1), np.diff(y, axis=-1)) / dt
    return out


def _longest_run(flags: np.ndarray) -> np.ndarray:
    """``[A]`` the longest run of consecutive True per row of ``flags [A, S]``."""
    best = np.zeros(len(flags), dtype=np.int64)
    run = np.zeros(len(flags), dtype=np.int64)
    for col in flags.T:  # S steps, vectorised over agents
        run = np.where(col, run + 1, 0)
        np.maximum(best, run, out=best)
    return best


def observed_violations(
    traj: Trajectories, table: LocationTable, agents: np.ndarray, agent_class: np.ndarray, steps: slice
) -> dict[int, list[str]]:
    """For each agent index in ``agents``, the measured violations within ``steps`` (only non-empty)."""
    loc = traj.location[agents, steps]
    present = loc >= 0
    safe = np.where(present, loc, 0)
    kind = np.where(present, table.kind[safe], -1)
    limit = np.where(present, table.limit[safe], np.inf)
    speed = np.nan_to_num(traj.speed[agents, steps], nan=0.0)
    cls = agent_class[agents][:, None]
    motor = (cls == "vehicle") | (cls == "motorcyclist") | (cls == "bus")
    dt = traj.dt
    flags = {
        "speeding": (motor & (speed > SPEED_TOLERANCE * limit)).sum(axis=1) * dt >= MIN_SPEEDING_S,
        "bus_lane": ((cls != "bus") & (kind == KIND_CODES["BUS"])).sum(axis=1) * dt >= MIN_LANE_S,
        "cyclist_off_bike_lane": (
            (cls == "cyclist") & (kind == KIND_CODES["VEHICLE"]) & table.has_bike_lane[safe] & present
        ).sum(axis=1) * dt >= MIN_LANE_S,
    }
    # entries into a signal-controlled lane/crossing while it shows red (before and at the entry)
    step_ids = np.arange(traj.num_steps)[steps]
    entered = np.zeros_like(present)
    entered[:, 1:] = present[:, 1:] & present[:, :-1] & (loc[:, 1:] != loc[:, :-1])
    sig = np.where(present, table.signal[safe], -1)
    on_red = np.zeros_like(present)
    hit_rows, hit_cols = np.nonzero(entered & (sig >= 0))
    if len(hit_rows):
        s_now = step_ids[hit_cols]
        k = sig[hit_rows, hit_cols]
        on_red[hit_rows, hit_cols] = table.red[k, s_now] & table.red[k, np.maximum(s_now - 1, 0)]
    ran = on_red.any(axis=1)
    flags["red_light"] = (cls != "pedestrian")[:, 0] & ran
    flags["jaywalking"] = (cls == "pedestrian")[:, 0] & ran
    ped = (cls == "pedestrian")[:, 0]
    midblock = np.zeros(len(agents), dtype=bool)
    if ped.any():
        rows = agents[ped]
        over = midblock_states(table, traj.x[rows, steps], traj.y[rows, steps])
        midblock[ped] = over.sum(axis=1) * dt >= MIN_LANE_S
    flags["jaywalking_midblock"] = midblock
    fast = np.zeros(len(agents), dtype=bool)
    if ped.any():
        rows = agents[ped]
        v = position_speed(traj.x[rows, steps], traj.y[rows, steps], dt)
        over = np.nan_to_num(v, nan=0.0) * 3.6 > PEDESTRIAN_LIMIT_KMH
        fast[ped] = _longest_run(over) * dt >= MIN_PEDESTRIAN_SPEEDING_S - 1e-9
    flags["pedestrian_speeding"] = fast
    out: dict[int, list[str]] = {}
    for name in MEASURED:
        for a in agents[flags[name]].tolist():
            out.setdefault(int(a), []).append(name)
    return out
