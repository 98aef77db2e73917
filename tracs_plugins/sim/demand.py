"""Demand for one episode: vTypes per (class, violation) and seeded trips for all five classes.

Non-compliance uses SUMO's own mechanisms (see docs/sim.md):

* ``speeding``: ``speedFactor`` drawn around ``violations.speeding_factor`` (compliant
  agents draw factors capped at 1.0, so only speeders exceed the limit).
* ``bus_lane``: the agent's vClass is ``bus`` (bus lanes permit it) with a strong
  keep-right preference, so it drives in bus lanes where a street has one.
* ``red_light``: ``jmDriveAfterRedTime`` large, so red lights are ignored.
* ``cyclist_off_bike_lane``: the cyclist's vClass is ``moped`` (bicycle dynamics): bike
  lanes do not permit it, so it rides in the general lanes.
* ``jaywalking``: pedestrians with ``jmDriveAfterRedTime`` (walk at red) and no gap
  acceptance (``jmCrossingGap`` 0, ``jmIgnoreFoeProb`` 1).
* ``jaywalking_midblock``: pedestrians that start on a street split by an unmarked
  mid-block crossing, near it, walk over it (an explicit ``<walk>`` to the opposite half-edge) and
  then continue on a person trip; every other pedestrian is routed by ``duarouter`` on the
  network without mid-block crossings (``midblock.py``), so only jaywalkers use them.
* ``pedestrian_speeding``: joggers, desired walking speed around ``JOGGER_SPEED_MS``
  (2.5 m/s); every other pedestrian walks at most ``PEDESTRIAN_MAX_SPEED_MS`` (4.7 km/h,
  below the shipped pedestrian rule's 5 km/h).

Pedestrian speeds: SUMO (1.28) walks a person at ``min(maxSpeed, desiredMaxSpeed * speedFactor)``
once ``desiredMaxSpeed`` is set (with only ``maxSpeed`` set, ``maxSpeed`` acts as the desired
speed and ``speedFactor`` may exceed it), and the striping model only ever walks slower.

Each agent breaks at most one rule; the rates of one class must sum to at most 1.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from tracs_plugins.files import atomic_write_text
from tracs_plugins.sim.config import VIOLATIONS, DemandConfig, ViolationConfig
from tracs_plugins.sim.errors import DemandError
from tracs_plugins.sim.midblock import route_persons
from tracs_plugins.sim.netmodel import RoadNetwork

__all__ = ["Agent", "plan_demand", "write_routes", "SUMO_CLASS", "ID_PREFIX", "check_rates",
           "PEDESTRIAN_MAX_SPEED_MS", "JOGGER_SPEED_MS", "LENGTH_M"]

#: Focal class -> SUMO vClass of compliant agents.
SUMO_CLASS = {"vehicle": "passenger", "bus": "bus", "cyclist": "bicycle", "motorcyclist": "motorcycle",
              "pedestrian": "pedestrian"}
#: Agent id prefixes (track ids in the written scenarios).
ID_PREFIX = {"vehicle": "veh", "bus": "bus", "cyclist": "cyc", "motorcyclist": "mot", "pedestrian": "ped"}

_BASE = {
    "vehicle": 'length="4.5" width="1.8" accel="2.6" decel="4.5" maxSpeed="50" sigma="0.5" minGap="2.0"',
    "bus": 'length="12" width="2.5" accel="1.2" decel="4.0" maxSpeed="20" sigma="0.3" minGap="2.5" lcKeepRight="20"',
    "cyclist": 'length="1.7" width="0.65" accel="1.2" decel="3.0" maxSpeed="6.5" sigma="0.4" minGap="0.5"',
    "motorcyclist": 'length="2.2" width="0.9" accel="3.5" decel="6.0" maxSpeed="40" sigma="0.5" minGap="1.5"',
    "pedestrian": 'length="0.3" width="0.6"',
}
#: Length per class (m), as the vTypes state it: where SUMO's front position is moved to the centre.
LENGTH_M = {cls: float(re.search(r'length="([0-9.]+)"', attrs).group(1)) for cls, attrs in _BASE.items()}  # type: ignore[union-attr]
_COMPLIANT_SPEED = 'speedFactor="normc(0.92,0.05,0.75,1.0)"'
#: Hard cap of compliant pedestrians' walking speed (m/s): 4.7 km/h, under the rule's 5 km/h
#: (1.389 m/s) with room for the lateral (stripe-change) jitter of positions at 10 Hz.
PEDESTRIAN_MAX_SPEED_MS = 1.30
#: Compliant walking speeds: desired 1.25 m/s (4.5 km/h, typical adult) x normc(1, 0.08), capped.
_COMPLIANT_WALK = f'desiredMaxSpeed="1.25" speedFactor="normc(1.0,0.08,0.7,1.2)" maxSpeed="{PEDESTRIAN_MAX_SPEED_MS}"'
#: ``pedestrian_speeding`` (joggers): desired 2.5 m/s x normc(1, 0.12, 0.75, 1.3): 1.9-3.25 m/s (6.8-11.7 km/h).
JOGGER_SPEED_MS = 2.5
_JOGGER_WALK = f'desiredMaxSpeed="{JOGGER_SPEED_MS}" speedFactor="normc(1.0,0.12,0.75,1.3)" maxSpeed="4.0"'


@dataclass(frozen=True)
class Agent:
    """One simulated agent as planned (what it is, what it was told to break)."""

    id: str
    cls: str
    violation: str  # "" for compliant agents
    depart: float
    origin: str
    destination: str
    via: str = ""  # jaywalking_midblock: the half-edge across the street, reached over the mid-block crossing
    via_pos: tuple[float, float] = (0.0, 0.0)  # departPos on ``origin``, arrivalPos on ``via`` (metres)

    @property
    def vtype(self) -> str:
        return f"{self.cls}__{self.violation or 'ok'}"


def check_rates(violations: ViolationConfig) -> dict[str, list[tuple[str, float]]]:
    """Per class the (violation, rate) list; raise DemandError if a class's rates exceed 1."""
    per_class: dict[str, list[tuple[str, float]]] = {}
    for name, classes in VIOLATIONS.items():
        for cls in classes:
            per_class.setdefault(cls, []).append((name, violations.rate(name)))
    for cls, items in per_class.items():
        total = sum(r for _, r in items)
        if total > 1.0 + 1e-9:
            listed = ", ".join(f"violations.{n}={r:g}" for n, r in items)
            raise DemandError(
                f"impossible demand: each {cls} breaks at most one rule, but {listed} sum to {total:.2f} > 1; "
                "lower these rates"
            )
    return per_class


def _vclass(cls: str, violation: str) -> str:
    if violation == "bus_lane":
        return "bus"
    if violation == "cyclist_off_bike_lane":
        return "moped"
    return SUMO_CLASS[cls]


def _vtype_xml(cls: str, violation: str, violations: ViolationConfig) -> str:
    attrs = [f'id="{cls}__{violation or "ok"}"', f'vClass="{_vclass(cls, violation)}"', _BASE[cls]]
    if cls != "pedestrian":
        if violation == "speeding":
            f = violations.speeding_factor
            attrs.append(f'speedFactor="normc({f:.3f},0.08,{max(1.08, f - 0.2):.3f},{f + 0.4:.3f})"')
        else:
            attrs.append(_COMPLIANT_SPEED)
    else:
        attrs.append(_JOGGER_WALK if violation == "pedestrian_speeding" else _COMPLIANT_WALK)
    if violation == "bus_lane":
        attrs.append('lcKeepRight="100" lcStrategic="0.5"')
    if violation == "red_light":
        attrs.append('jmDriveAfterRedTime="3600" jmDriveRedSpeed="20"')
    if violation == "jaywalking":
        attrs.append('jmDriveAfterRedTime="3600" jmCrossingGap="0" jmIgnoreFoeProb="1" jmIgnoreFoeSpeed="50"')
    if cls == "cyclist":
        attrs.append('guiShape="bicycle"')
    return f"    <vType {' '.join(attrs)}/>"


def plan_demand(
    net: RoadNetwork, demand: DemandConfig, violations: ViolationConfig, rng: np.random.Generator
) -> list[Agent]:
    """Draw every agent of an episode: class by the mix, departure, origin/destination, violation."""
    per_class = check_rates(violations)
    horizon = demand.warmup_s + demand.duration_s
    n_total = int(round(demand.agents_per_minute * horizon / 60.0))
    classes = list(SUMO_CLASS)
    probs = np.array([demand.mix[c] for c in classes])
    drawn = rng.choice(len(classes), size=n_total, p=probs)
    departs = np.sort(rng.uniform(0.0, max(horizon - 5.0, 1.0), size=n_total))
    u = rng.random(n_total)
    pick = rng.random((n_total, 2))
    near = rng.random((n_total, 2))  # mid-block jaywalkers: where on the two half-edges, near the mid node
    edges_cache: dict[str, list[str]] = {}
    agents: list[Agent] = []
    counters = dict.fromkeys(classes, 0)
    walks: list[tuple[str, str]] | None = None
    for i in range(n_total):
        cls = classes[drawn[i]]
        violation, acc = "", 0.0
        for name, rate in per_class.get(cls, []):
            acc += rate
            if u[i] < acc:
                violation = name
                break
        vclass = _vclass(cls, violation)
        if vclass not in edges_cache:
            edges_cache[vclass] = net.edges_allowing(vclass)
        edges = edges_cache[vclass]
        if len(edges) < 2:
            raise DemandError(
                f"impossible demand: {cls} agents (SUMO vClass {vclass!r}) need at least two edges permitting them, "
                f"but {net.path} has {len(edges)}; set demand.mix.{cls}=0 or use a network with such lanes"
            )
        a = int(pick[i, 0] * len(edges))
        b = int(pick[i, 1] * (len(edges) - 1))
        b = b + 1 if b >= a else b  # origin != destination
        origin, via, via_pos = edges[a], "", (0.0, 0.0)
        if violation == "jaywalking_midblock":
            if walks is None:
                walks = net.midblock_walks()
            if not walks:
                raise DemandError(
                    f"impossible demand: violations.jaywalking_midblock={violations.jaywalking_midblock:g} needs streets "
                    f"with mid-block crossings, but {net.path} has none; use a generated network "
                    "(network.net_file: null) with network.midblock_crossing_fraction > 0, or set "
                    "violations.jaywalking_midblock: 0"
                )
            origin, via = walks[int(pick[i, 0] * len(walks))]
            if edges[b] == via:
                b = (b + 1) % len(edges)
            # both halves meet at the mid node M and at the far junction: start and end in the half
            # next to M, so that the way over M (not the marked crossing at the far end) is the shorter
            via_pos = ((0.55 + 0.4 * near[i, 0]) * _edge_length(net, origin), (0.05 + 0.4 * near[i, 1]) * _edge_length(net, via))
        agents.append(Agent(f"{ID_PREFIX[cls]}{counters[cls]}", cls, violation, float(departs[i]), origin, edges[b], via,
                            via_pos))
        counters[cls] += 1
    return agents


def _edge_length(net: RoadNetwork, edge: str) -> float:
    shape = net.lanes[net.edges[edge].lanes[0]].shape
    return float(np.linalg.norm(np.diff(shape, axis=0), axis=1).sum())


def write_routes(path: Path, agents: list[Agent], violations: ViolationConfig, compliant_net: Path | None = None,
                 seed: int = 0) -> list[Path]:
    """The SUMO route file(s): vTypes, then trips and person trips sorted by departure.

    With ``compliant_net`` (a network with mid-block crossings was built) every pedestrian
    but the mid-block jaywalkers goes to ``<path>.persons.xml`` and is routed by
    ``duarouter`` on that network (no mid-block crossings); returns the files for ``sumo -r``.
    """
    used = sorted({(a.cls, a.violation) for a in agents})
    vtypes = [_vtype_xml(c, v, violations) for c, v in used]
    lines = ["<routes>", *vtypes]
    persons = ["<routes>", *vtypes]  # duarouter needs them; its rewritten copies are dropped (route_persons)
    for a in agents:
        dep = f"{a.depart:.1f}"
        if a.via:
            lines.append(
                f'    <person id="{a.id}" type="{a.vtype}" depart="{dep}" departPos="{a.via_pos[0]:.2f}">'
                f'<walk edges={quoteattr(f"{a.origin} {a.via}")} arrivalPos="{a.via_pos[1]:.2f}"/>'
                f'<personTrip to={quoteattr(a.destination)} arrivalPos="random"/></person>'
            )
        elif a.cls == "pedestrian" and compliant_net is not None:
            persons.append(
                f'    <person id="{a.id}" type="{a.vtype}" depart="{dep}" departPos="random">'
                f"<personTrip from={quoteattr(a.origin)} to={quoteattr(a.destination)} arrivalPos=\"random\"/></person>"
            )
        elif a.cls == "pedestrian":
            lines.append(
                f'    <person id="{a.id}" type="{a.vtype}" depart="{dep}" departPos="random">'
                f"<personTrip from={quoteattr(a.origin)} to={quoteattr(a.destination)} arrivalPos=\"random\"/></person>"
            )
        else:
            lines.append(
                f'    <trip id="{a.id}" type="{a.vtype}" depart="{dep}" from={quoteattr(a.origin)} '
                f'to={quoteattr(a.destination)} departLane="best" departPos="random" departSpeed="max" arrivalPos="random"/>'
            )
    lines.append("</routes>")
    atomic_write_text(path, "\n".join(lines) + "\n")
    if compliant_net is None:
        return [path]
    trips = path.with_name(path.name + ".persons.xml")
    atomic_write_text(trips, "\n".join([*persons, "</routes>"]) + "\n")
    return [path, route_persons(compliant_net, trips, path.with_name(path.name + ".persons.rou.xml"), seed)]

