"""Sanity of the simulated traffic: speeds, permitted lanes, bus lanes, violation rates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.sim.config import VIOLATIONS
from tracs_plugins.sim.demand import SUMO_CLASS
from tracs_plugins.sim.observed import KIND_CODES, MEASURED, observed_violations


def _moving_speeds(ep, cls: str, violation: str | None = "") -> np.ndarray:
    rows = ep.agent_class == cls
    if violation is not None:
        rows &= ep.violation == violation
    v = ep.traj.speed[rows][ep.traj.valid[rows]]
    return v[v > 0.2]


@pytest.mark.parametrize(
    ("cls", "median_range", "max_speed"),
    [
        ("pedestrian", (0.8, 1.8), 2.2),  # m/s
        ("cyclist", (2.5, 6.5), 7.0),
        ("bus", (4.0, 14.0), 13.89 * 1.02),  # compliant: never above the 50 km/h limit
        ("vehicle", (4.0, 14.0), 13.89 * 1.02),
        ("motorcyclist", (4.0, 14.0), 13.89 * 1.02),
    ],
)
def test_speeds_per_class_are_plausible(episode, cls: str, median_range: tuple[float, float], max_speed: float) -> None:
    v = _moving_speeds(episode, cls)
    assert len(v) > 500
    assert median_range[0] <= np.median(v) <= median_range[1], np.median(v)
    assert v.max() <= max_speed


def test_speeders_exceed_limits_but_stay_plausible(episode) -> None:
    v = _moving_speeds(episode, "vehicle", "speeding")
    assert v.max() > 13.89 * 1.1 and v.max() < 13.89 * 2.0


def _allowed_matrix(ep) -> tuple[np.ndarray, list[str]]:
    """[locations, classes]: may an agent of the class (its compliant vClass) be there?"""
    classes = list(SUMO_CLASS)
    allowed = np.zeros((len(ep.traj.locations), len(classes)), dtype=bool)
    walkable = {KIND_CODES["sidewalk"], KIND_CODES["crossing"], KIND_CODES["walkingarea"]}
    for i, name in enumerate(ep.traj.locations.tolist()):
        lane = ep.net.lanes.get(name)
        for j, cls in enumerate(classes):
            if cls == "pedestrian":
                allowed[i, j] = int(ep.table.kind[i]) in walkable
            else:
                allowed[i, j] = lane is not None and SUMO_CLASS[cls] in lane.allowed
    return allowed, classes


def test_compliant_agents_stay_on_permitted_lanes(episode) -> None:
    allowed, classes = _allowed_matrix(episode)
    loc, valid = episode.traj.location, episode.traj.valid
    col = np.array([classes.index(c) for c in episode.agent_class])
    ok = allowed[np.maximum(loc, 0), col[:, None]]
    compliant = (episode.violation == "")[:, None]
    assert (loc[valid] >= 0).all()  # every state has a lane (vehicles) or an edge (pedestrians)
    bad = compliant & valid & ~ok
    assert not bad.any(), [episode.traj.locations[loc[a, s]] for a, s in zip(*np.nonzero(bad), strict=True)][:5]
    kind = episode.table.kind[np.maximum(loc, 0)]
    peds = (episode.agent_class == "pedestrian")[:, None] & valid
    assert not (peds & np.isin(kind, [KIND_CODES["VEHICLE"], KIND_CODES["BUS"], KIND_CODES["BIKE"]])).any()


def test_buses_use_bus_lanes(episode) -> None:
    net, traj = episode.net, episode.traj
    has_bus_lane = {eid for eid, e in net.edges.items() if any(net.lanes[i].kind == "BUS" for i in e.lanes)}
    on_bus_street = np.zeros(len(traj.locations), dtype=bool)
    for i, name in enumerate(traj.locations.tolist()):
        lane = net.lanes.get(name)
        on_bus_street[i] = lane is not None and lane.function == "normal" and lane.edge in has_bus_lane
    loc = traj.location[episode.agent_class == "bus"]
    states = loc[loc >= 0]
    states = states[on_bus_street[states]]
    share = np.mean(episode.table.kind[states] == KIND_CODES["BUS"])
    assert len(states) > 500 and share >= 0.6, share


def test_injected_violation_rates_match_config(episode) -> None:
    for name, classes in VIOLATIONS.items():
        applicable = np.isin(episode.agent_class, classes)
        n = int(applicable.sum())
        rate = episode.cfg.violations.rate(name)
        got = float(np.mean(episode.violation[applicable] == name))
        assert abs(got - rate) <= 4 * np.sqrt(rate * (1 - rate) / n) + 1e-9, (name, got, rate, n)


def test_injected_violations_show_up_in_the_states(episode) -> None:
    everyone = np.arange(len(episode.traj.agent_ids))
    measured = observed_violations(episode.traj, episode.table, everyone, episode.agent_class, slice(None))
    # not every violator meets the occasion (a red light on its way, a bus lane on its route)
    floor = {"speeding": 0.5, "bus_lane": 0.3, "cyclist_off_bike_lane": 0.5, "red_light": 0.15, "jaywalking": 0.1,
             "jaywalking_midblock": 0.4, "pedestrian_speeding": 0.9}
    for name in MEASURED:
        hit = np.array([name in measured.get(a, ()) for a in everyone])
        applicable = np.isin(episode.agent_class, VIOLATIONS[name])
        injected = episode.violation == name
        assert hit[injected].mean() >= floor[name], (name, hit[injected].mean())
        assert hit[applicable & ~injected].mean() <= 0.02, (name, hit[applicable & ~injected].mean())


def test_red_light_and_jaywalking_agents_wait_less(episode) -> None:
    """The mechanism's side effect, independent of the signal replay: violators wait less."""
    traj = episode.traj
    stopped = (np.nan_to_num(traj.speed) < 0.1) & traj.valid

    def share(rows: np.ndarray) -> float:
        return stopped[rows].sum() / traj.valid[rows].sum()

    peds = episode.agent_class == "pedestrian"
    assert share(peds & (episode.violation == "jaywalking")) < 0.5 * share(peds & (episode.violation == ""))
    motor = np.isin(episode.agent_class, ["vehicle", "motorcyclist", "cyclist"])
    assert share(motor & (episode.violation == "red_light")) < 0.9 * share(motor & (episode.violation == ""))


def test_manifest_rates_within_tolerance(sim_root: Path) -> None:
    rates = json.loads((sim_root / "manifest.json").read_text())["violations"]["agent_rates"]
    for name, entry in rates.items():
        n, p = entry["applicable"], entry["configured"]
        assert n > 50
        assert abs(entry["injected_rate"] - p) <= 4 * np.sqrt(p * (1 - p) / n), (name, entry)
        if name in MEASURED:
            assert entry["observed_given_compliant"] <= 0.02
