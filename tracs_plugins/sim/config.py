"""``SimConfig``: every knob of the SUMO -> AV2 generator, loadable from YAML.

The config is nested like the shipped YAML files (``tracs_plugins/resources/configs/sim/``)::

    num_scenarios: 1000
    seed: 0
    network: {kinds: [grid, spider, rand], bus_lane_fraction: 0.5, ...}
    demand: {agents_per_minute: 120, mix: {vehicle: 0.4, bus: 0.1, ...}}
    violations: {speeding: 0.1, bus_lane: 0.1, ...}
    window: {history_steps: 50, future_steps: 60, focal_mix: {...}}

Unknown keys and out-of-range values raise :class:`SimConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tracs_plugins.config_io import load_config, load_config_file
from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.sim.errors import SimConfigError
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["NetworkConfig", "DemandConfig", "ViolationConfig", "WindowConfig", "SimConfig", "VIOLATIONS"]

NETWORK_KINDS: tuple[str, ...] = ("grid", "spider", "rand")

#: Injected violations: name -> classes it applies to. The mechanism is documented in docs/sim.md.
VIOLATIONS: dict[str, tuple[str, ...]] = {
    "speeding": ("vehicle", "motorcyclist"),  # speedFactor above the limit
    "bus_lane": ("vehicle", "motorcyclist"),  # vClass bus: allowed on bus-only lanes, keeps right
    "red_light": ("vehicle", "motorcyclist", "cyclist"),  # jmDriveAfterRedTime: runs red lights
    "cyclist_off_bike_lane": ("cyclist",),  # vClass moped: rides general lanes, never the bike lane
    "jaywalking": ("pedestrian",),  # crosses at red: jmDriveAfterRedTime on persons, no gap acceptance
    "jaywalking_midblock": ("pedestrian",),  # crosses away from marked crossings (unmarked mid-block ones)
    "pedestrian_speeding": ("pedestrian",),  # joggers: walk faster than the 5 km/h compliant pedestrians keep to
}


def _fraction(name: str, value: float) -> float:
    if not isinstance(value, int | float) or not 0.0 <= float(value) <= 1.0:
        raise SimConfigError(f"Expected `{name}` to be a fraction in [0, 1] but got {value!r}")
    return float(value)


def _positive(name: str, value: float, strict: bool = True) -> float:
    ok = isinstance(value, int | float) and math.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        raise SimConfigError(f"Expected `{name}` to be a {'positive' if strict else 'non-negative'} number but got {value!r}")
    return value


def _coerce(obj: Any) -> None:
    """Cast ``int``/``float`` fields so YAML ``30`` and ``30.0`` give the same config (and hash)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.type in ("float", "int") and isinstance(value, int | float) and not isinstance(value, bool):
            if f.type == "int" and float(value) != int(value):
                raise SimConfigError(f"Expected `{f.name}` to be an integer but got {value!r}")
            setattr(obj, f.name, float(value) if f.type == "float" else int(value))
        elif f.type in ("float", "int") and not isinstance(value, int | float):
            raise SimConfigError(f"Expected `{f.name}` to be a number but got {value!r}")


def _class_weights(name: str, weights: Mapping[str, float], require_positive_sum: bool = True) -> dict[str, float]:
    unknown = set(weights) - set(AGENT_CLASSES)
    if unknown:
        raise SimConfigError(f"`{name}` has unknown classes {sorted(unknown)}; expected some of {list(AGENT_CLASSES)}")
    out = {c: float(weights.get(c, 0.0)) for c in AGENT_CLASSES}
    for c, w in out.items():
        _positive(f"{name}.{c}", w, strict=False)
    if require_positive_sum and sum(out.values()) <= 0:
        raise SimConfigError(f"`{name}` must give at least one class a positive weight; got {dict(weights)}")
    return out


@dataclass
class NetworkConfig:
    """Road networks: netgenerate topologies post-processed into multi-modal streets.

    Attributes:
        kinds: netgenerate topologies, cycled per episode (``grid``, ``spider``, ``rand``).
        net_file: a user SUMO ``.net.xml``; when set, ``kinds`` and the layout fractions are unused.
        lanes: general-traffic lane counts per direction, drawn per edge.
        speed_limits_kmh: speed limits drawn per edge.
        sidewalk_fraction / bike_lane_fraction / bus_lane_fraction: share of edges that get one.
        solid_line_fraction: share of multi-lane edges where changing between general lanes is forbidden.
        traffic_light_fraction: share of junctions (3+ legs) controlled by traffic lights.
        internal_link_detail: points of each junction-internal lane's curve (netconvert's
            ``--junctions.internal-link-detail``; SUMO's default 5 makes a 90-degree turn four
            straight pieces, and a vehicle's heading jumps at each corner; 100 keeps the corners
            below one per 0.1 s step at turning speeds).
        junction_radius_m: curb radius of the junction corners (netconvert's
            ``--default.junctions.radius``; SUMO's default is 4 m, tighter than urban design
            for bus routes, about 9-15 m; 10 here).
        turn_lateral_accel_ms2: the average lateral acceleration that sets the speed limit of
            a junction-internal lane, ``sqrt(a * r)`` (netconvert's ``--junctions.limit-turn-speed``;
            SUMO's default is 5.5 m/s^2, a brisk car's; 2.0 here, a comfortable turn, which a bus
            at r = 10 m takes at about 0.41 rad/s).
        midblock_crossing_fraction: share of the straight streets with sidewalks, at least
            ``midblock_min_length_m`` long, that get an unmarked mid-block crossing (only built
            when ``violations.jaywalking_midblock > 0``; only jaywalkers are routed over it).
    """

    kinds: tuple[str, ...] = ("grid", "spider", "rand")
    net_file: str | None = None
    grid_number: int = 4
    block_length_m: float = 110.0
    attach_length_m: float = 70.0
    spider_arms: int = 5
    spider_circles: int = 3
    spider_radius_m: float = 90.0
    rand_iterations: int = 40
    lanes: tuple[int, ...] = (1, 2, 2, 3)
    speed_limits_kmh: tuple[float, ...] = (30.0, 40.0, 50.0)
    lane_width_m: float = 3.2
    sidewalk_width_m: float = 2.5
    bike_lane_width_m: float = 1.6
    bus_lane_width_m: float = 3.4
    crossing_width_m: float = 4.0
    sidewalk_fraction: float = 1.0
    bike_lane_fraction: float = 0.6
    bus_lane_fraction: float = 0.5
    solid_line_fraction: float = 0.25
    traffic_light_fraction: float = 0.6
    midblock_crossing_fraction: float = 0.5
    midblock_min_length_m: float = 60.0
    internal_link_detail: int = 100
    junction_radius_m: float = 10.0
    turn_lateral_accel_ms2: float = 2.0

    def __post_init__(self) -> None:
        _coerce(self)
        _positive("network.turn_lateral_accel_ms2", self.turn_lateral_accel_ms2)
        _positive("network.junction_radius_m", self.junction_radius_m)
        if int(self.internal_link_detail) < 2:
            raise SimConfigError(f"Expected `network.internal_link_detail` >= 2 but got {self.internal_link_detail}")
        self.kinds = tuple(self.kinds)
        bad = [k for k in self.kinds if k not in NETWORK_KINDS]
        if bad or not self.kinds:
            raise SimConfigError(f"Expected `network.kinds` to be a non-empty list of {list(NETWORK_KINDS)} but got {list(self.kinds)}")
        if self.net_file is not None and not Path(self.net_file).is_file():
            raise SimConfigError(f"`network.net_file` = {self.net_file!r} does not exist; give a SUMO .net.xml path or null")
        self.lanes = tuple(int(n) for n in self.lanes)
        if not self.lanes or min(self.lanes) < 1 or max(self.lanes) > 6:
            raise SimConfigError(f"Expected `network.lanes` to be lane counts in 1..6 but got {list(self.lanes)}")
        self.speed_limits_kmh = tuple(float(v) for v in self.speed_limits_kmh)
        if not self.speed_limits_kmh:
            raise SimConfigError("`network.speed_limits_kmh` must list at least one speed limit")
        for v in self.speed_limits_kmh:
            _positive("network.speed_limits_kmh", v)
        for name in ("grid_number", "spider_arms", "spider_circles", "rand_iterations"):
            if int(getattr(self, name)) < 2:
                raise SimConfigError(f"Expected `network.{name}` to be an integer >= 2 but got {getattr(self, name)!r}")
        for name in ("block_length_m", "attach_length_m", "spider_radius_m", "lane_width_m", "sidewalk_width_m",
                     "bike_lane_width_m", "bus_lane_width_m", "crossing_width_m", "midblock_min_length_m"):
            _positive(f"network.{name}", getattr(self, name))
        for name in ("sidewalk_fraction", "bike_lane_fraction", "bus_lane_fraction", "solid_line_fraction",
                     "traffic_light_fraction", "midblock_crossing_fraction"):
            setattr(self, name, _fraction(f"network.{name}", getattr(self, name)))


@dataclass
class DemandConfig:
    """Traffic demand per episode: how many agents of each class enter, and for how long.

    Attributes:
        agents_per_minute: total insertion rate over all classes.
        mix: relative share of each class among inserted agents (normalised).
        duration_s: simulated seconds per episode after the warm-up.
        warmup_s: seconds simulated before any window may start (the network fills up).
        lane_change_duration_s: how long a lane change takes (SUMO's ``--lanechange.duration``);
            0 is SUMO's own default, a jump of one lane width within one step.
    """

    agents_per_minute: float = 150.0
    mix: dict[str, float] = field(
        default_factory=lambda: {"vehicle": 0.34, "bus": 0.12, "cyclist": 0.16, "motorcyclist": 0.13, "pedestrian": 0.25}
    )
    duration_s: float = 180.0
    warmup_s: float = 40.0
    lane_change_duration_s: float = 3.0

    def __post_init__(self) -> None:
        _coerce(self)
        _positive("demand.lane_change_duration_s", self.lane_change_duration_s, strict=False)
        _positive("demand.agents_per_minute", self.agents_per_minute)
        _positive("demand.duration_s", self.duration_s)
        _positive("demand.warmup_s", self.warmup_s, strict=False)
        weights = _class_weights("demand.mix", self.mix)
        total = sum(weights.values())
        self.mix = {c: w / total for c, w in weights.items()}


@dataclass
class ViolationConfig:
    """Share of the applicable agents that break a rule (see :data:`VIOLATIONS`).

    Attributes:
        speeding: vehicles/motorcyclists drawing a speed factor around ``speeding_factor``.
        speeding_factor: mean ratio of desired speed to the limit for speeders (compliant: <= 1).
        bus_lane: vehicles/motorcyclists that drive in bus lanes.
        red_light: vehicles/motorcyclists/cyclists that run red lights.
        cyclist_off_bike_lane: cyclists riding in general lanes where a bike lane exists.
        jaywalking: pedestrians crossing against the signal without checking for gaps.
        jaywalking_midblock: pedestrians crossing the street away from any marked crossing.
        pedestrian_speeding: pedestrians jogging (~2.5 m/s) above the 5 km/h that compliant
            pedestrians never exceed (the shipped pedestrian rule's ``speed <= 5``).
    """

    speeding: float = 0.1
    speeding_factor: float = 1.3
    bus_lane: float = 0.1
    red_light: float = 0.05
    cyclist_off_bike_lane: float = 0.15
    jaywalking: float = 0.15
    jaywalking_midblock: float = 0.1
    pedestrian_speeding: float = 0.05

    def __post_init__(self) -> None:
        _coerce(self)
        for name in VIOLATIONS:
            setattr(self, name, _fraction(f"violations.{name}", getattr(self, name)))
        if not 1.05 <= float(self.speeding_factor) <= 3.0:
            raise SimConfigError(f"Expected `violations.speeding_factor` in [1.05, 3] but got {self.speeding_factor!r}")

    def rate(self, name: str) -> float:
        return float(getattr(self, name))


#: What the per-scenario map crop is centred on (``WindowConfig.map_around``).
MAP_AROUND = ("focal", "tracks")


@dataclass
class WindowConfig:
    """How scenarios are cut from an episode (AV2 defaults: 50 observed + 60 future at 10 Hz).

    Attributes:
        focal_mix: target share of each focal class (normalised); shortfalls are filled by other classes.
        track_radius_m: agents within this distance of the focal agent at some step become tracks.
        scored_radius_m: fully observed agents within this distance at the last observed step are scored.
        fragment_max_steps: tracks observed for fewer steps are track fragments.
        map_margin_m: map elements within this margin around the ``map_around`` bounding box are kept.
        map_around: ``"focal"`` (default, like AV2's local maps: the focal agent's positions over
            the window) or ``"tracks"`` (every kept track's positions; maps several times larger,
            which makes the StaR Map's static preparation several times slower).
        min_focal_path_m: the focal agent must travel at least this far in the window.
        max_windows_per_agent: how many (non-overlapping) windows one agent may be focal in.
    """

    history_steps: int = AV2_HISTORY_STEPS
    future_steps: int = AV2_FUTURE_STEPS
    dt: float = AV2_DT
    focal_mix: dict[str, float] = field(default_factory=lambda: {c: 1.0 for c in AGENT_CLASSES})
    track_radius_m: float = 80.0
    scored_radius_m: float = 30.0
    fragment_max_steps: int = 30
    map_margin_m: float = 40.0
    map_around: str = "focal"
    min_focal_path_m: float = 2.0
    max_windows_per_agent: int = 2

    def __post_init__(self) -> None:
        _coerce(self)
        if int(self.history_steps) < 2 or int(self.future_steps) < 1:
            raise SimConfigError(
                f"Expected `window.history_steps` >= 2 and `window.future_steps` >= 1 but got "
                f"{self.history_steps!r}, {self.future_steps!r}"
            )
        _positive("window.dt", self.dt)
        weights = _class_weights("window.focal_mix", self.focal_mix)
        total = sum(weights.values())
        self.focal_mix = {c: w / total for c, w in weights.items()}
        for name in ("track_radius_m", "scored_radius_m", "map_margin_m"):
            _positive(f"window.{name}", getattr(self, name))
        if self.map_around not in MAP_AROUND:
            raise SimConfigError(f"Expected `window.map_around` to be one of {list(MAP_AROUND)} but got {self.map_around!r}")
        _positive("window.min_focal_path_m", self.min_focal_path_m, strict=False)
        if int(self.max_windows_per_agent) < 1:
            raise SimConfigError(f"Expected `window.max_windows_per_agent` >= 1 but got {self.max_windows_per_agent!r}")

    @property
    def num_steps(self) -> int:
        return int(self.history_steps) + int(self.future_steps)


@dataclass
class SimConfig:
    """The whole generator config.

    Attributes:
        root: output folder (``<root>/<split>/<scenario_id>/...`` and ``<root>/manifest.json``).
        num_scenarios: scenarios to write over all splits.
        seed: master seed; the same config and seed give the same files.
        scenarios_per_episode: scenarios cut from one simulation run (one network + demand).
        splits: split name -> share of episodes (normalised); whole episodes go to one split.
        workers: parallel episode processes (0: one per CPU core).
        city_name: ``city`` column of the written scenarios.
        writer: ``fast`` (av2's exact table, built column-wise) or ``av2`` (av2's serializer itself).
    """

    root: str = "data/sim"
    num_scenarios: int = 200
    seed: int = 0
    scenarios_per_episode: int = 100
    splits: dict[str, float] = field(default_factory=lambda: {"train": 0.8, "val": 0.1, "test": 0.1})
    workers: int = 0
    city_name: str = "sumo"
    writer: str = "fast"
    network: NetworkConfig = field(default_factory=NetworkConfig)
    demand: DemandConfig = field(default_factory=DemandConfig)
    violations: ViolationConfig = field(default_factory=ViolationConfig)
    window: WindowConfig = field(default_factory=WindowConfig)

    def __post_init__(self) -> None:
        _coerce(self)
        for name, sub in (("network", NetworkConfig), ("demand", DemandConfig), ("violations", ViolationConfig),
                          ("window", WindowConfig)):
            value = getattr(self, name)
            if isinstance(value, Mapping):
                setattr(self, name, load_config(sub, value, source="SimConfig", prefix=f"{name}.", error=SimConfigError))
            elif not isinstance(value, sub):
                raise SimConfigError(f"Expected `{name}` to be a mapping or {sub.__name__} but got {type(value).__name__}")
        if int(self.num_scenarios) < 1:
            raise SimConfigError(f"Expected `num_scenarios` >= 1 but got {self.num_scenarios!r}")
        if int(self.scenarios_per_episode) < 1:
            raise SimConfigError(f"Expected `scenarios_per_episode` >= 1 but got {self.scenarios_per_episode!r}")
        if int(self.workers) < 0:
            raise SimConfigError(f"Expected `workers` >= 0 but got {self.workers!r}")
        if self.writer not in ("fast", "av2"):
            raise SimConfigError(f"Expected `writer` to be one of ['fast', 'av2'] but got {self.writer!r}")
        if not self.splits or any(not str(s).isidentifier() for s in self.splits):
            raise SimConfigError(f"Expected `splits` to map split names (identifiers) to shares but got {self.splits!r}")
        for s, w in self.splits.items():
            _positive(f"splits.{s}", w, strict=False)
        total = sum(self.splits.values())
        if total <= 0:
            raise SimConfigError(f"`splits` must give at least one split a positive share; got {self.splits!r}")
        self.splits = {s: float(w) / total for s, w in self.splits.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "config") -> SimConfig:
        """Build from a nested mapping (e.g. parsed YAML), validated by :func:`tracs_plugins.config_io.load_config`."""
        if not isinstance(data, Mapping):
            raise SimConfigError(f"{source}: expected a mapping at the top level but got {type(data).__name__}")
        return load_config(cls, data, source=source, error=SimConfigError)

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> SimConfig:
        """Load ``path`` (YAML) and apply top-level ``overrides`` (e.g. ``root``, ``num_scenarios``)."""
        return load_config_file(cls, path, "sim config", SimConfigError, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON/YAML-serialisable), recorded in the manifest."""
        return dataclasses.asdict(self)
