"""Up-front checks: a config whose demand or network cannot work fails before any simulation."""

from __future__ import annotations

from tracs_plugins.sim.config import SimConfig
from tracs_plugins.sim.demand import SUMO_CLASS, check_rates
from tracs_plugins.sim.errors import DemandError, NetworkError
from tracs_plugins.sim.netmodel import RoadNetwork

__all__ = ["check_config", "check_network"]


def check_config(cfg: SimConfig) -> None:
    """Demand-level consistency that needs no network (raises DemandError naming the fields)."""
    check_rates(cfg.violations)
    for cls, share in cfg.window.focal_mix.items():
        if share > 0 and cfg.demand.mix[cls] <= 0:
            raise DemandError(
                f"impossible demand: window.focal_mix.{cls} > 0 asks for {cls} focal agents but demand.mix.{cls} = 0 "
                f"simulates none; give demand.mix.{cls} a positive share or set window.focal_mix.{cls}: 0"
            )
    needed = cfg.demand.agents_per_minute * cfg.demand.duration_s / 60.0
    if needed < 1:
        raise DemandError(
            f"impossible demand: demand.agents_per_minute={cfg.demand.agents_per_minute:g} over "
            f"demand.duration_s={cfg.demand.duration_s:g} inserts no agent; raise either"
        )
    rate = cfg.violations.jaywalking_midblock
    if rate > 0:
        horizon = cfg.demand.warmup_s + cfg.demand.duration_s
        expected = cfg.demand.agents_per_minute * horizon / 60.0 * cfg.demand.mix["pedestrian"] * rate
        if expected < 1.0:
            raise DemandError(
                f"impossible demand: violations.jaywalking_midblock={rate:g} of the pedestrians "
                f"(demand.mix.pedestrian={cfg.demand.mix['pedestrian']:.2f} of "
                f"demand.agents_per_minute={cfg.demand.agents_per_minute:g} over {horizon:g} s) gives "
                f"{expected:.2f} mid-block jaywalkers per episode, too few; raise demand.mix.pedestrian, "
                "demand.agents_per_minute or the rate, or set violations.jaywalking_midblock: 0"
            )
    window_s = cfg.window.num_steps * cfg.window.dt
    if cfg.demand.duration_s < window_s:
        raise DemandError(
            f"impossible demand: demand.duration_s={cfg.demand.duration_s:g} is shorter than one window "
            f"({cfg.window.num_steps} steps x {cfg.window.dt:g} s = {window_s:g} s); raise demand.duration_s"
        )


def check_network(net: RoadNetwork, cfg: SimConfig) -> None:
    """The network has the lanes every simulated class and every injected violation needs."""
    where = f"network {net.path}" if cfg.network.net_file else "the generated network"
    hints = {
        "pedestrian": "network.sidewalk_fraction > 0 (sidewalks)",
        "cyclist": "network.bike_lane_fraction > 0 or general lanes permitting bicycles",
        "bus": "lanes permitting buses",
        "vehicle": "lanes permitting passenger cars",
        "motorcyclist": "lanes permitting motorcycles",
    }
    for cls, vclass in SUMO_CLASS.items():
        if cfg.demand.mix[cls] > 0 and len(net.edges_allowing(vclass)) < 2:
            raise NetworkError(
                f"{where} has no lanes for {cls} agents (SUMO vClass {vclass!r}); use a network with "
                f"{hints[cls]} or set demand.mix.{cls}: 0"
            )
    kinds = net.lane_kinds()
    v = cfg.violations
    if v.bus_lane > 0 and "BUS" not in kinds:
        raise NetworkError(
            f"{where} has no bus-only lanes, so violations.bus_lane={v.bus_lane:g} cannot happen; "
            "set network.bus_lane_fraction > 0 (or use a network with bus lanes) or violations.bus_lane: 0"
        )
    if v.cyclist_off_bike_lane > 0 and "BIKE" not in kinds:
        raise NetworkError(
            f"{where} has no bike lanes, so violations.cyclist_off_bike_lane={v.cyclist_off_bike_lane:g} cannot "
            "happen; set network.bike_lane_fraction > 0 or violations.cyclist_off_bike_lane: 0"
        )
    if (v.red_light > 0 or v.jaywalking > 0) and not net.has_traffic_lights():
        raise NetworkError(
            f"{where} has no traffic lights, so violations.red_light/jaywalking cannot happen; "
            "set network.traffic_light_fraction > 0 or both rates to 0"
        )
    if v.jaywalking > 0 and not net.crossings:
        raise NetworkError(
            f"{where} has no pedestrian crossings, so violations.jaywalking cannot happen; "
            "set network.sidewalk_fraction > 0 (crossings are guessed from sidewalks) or violations.jaywalking: 0"
        )
    if v.jaywalking_midblock > 0 and not net.midblock_crossings:
        raise NetworkError(
            f"{where} has no mid-block crossings (nodes named `midblock<i>` with a crossing, built on straight "
            f"generated streets with sidewalks), so violations.jaywalking_midblock={v.jaywalking_midblock:g} cannot "
            "happen; use a generated network (network.net_file: null) with network.sidewalk_fraction > 0, "
            "network.midblock_crossing_fraction > 0 and streets >= network.midblock_min_length_m, "
            "or set violations.jaywalking_midblock: 0"
        )
