"""Pedestrian speeds: compliant pedestrians keep to the shipped rule's 5 km/h, joggers (``pedestrian_speeding``) do not.

Speeds are taken as the scorer takes them (``tracs_plugins.starmap.kinematics``): backward
differences of the 10 Hz positions, in km/h.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.sim import DemandError, SimConfig, SimConfigError
from tracs_plugins.sim.checks import check_config
from tracs_plugins.sim.demand import PEDESTRIAN_MAX_SPEED_MS, Agent, write_routes
from tracs_plugins.sim.observed import PEDESTRIAN_LIMIT_KMH, observed_violations, position_speed

LIMIT = PEDESTRIAN_LIMIT_KMH  # km/h, tracs_plugins/resources/rules/pedestrians.resin: slow_pedestrian if speed <= 5.


def _position_kmh(ep, rows: np.ndarray) -> np.ndarray:
    v = position_speed(ep.traj.x[rows], ep.traj.y[rows], ep.traj.dt) * 3.6
    return v[np.isfinite(v)]


def test_compliant_pedestrians_stay_within_5_kmh(episode) -> None:
    # every pedestrian not told to speed (jaywalkers too: they break another rule, not this one)
    rows = (episode.agent_class == "pedestrian") & (episode.violation != "pedestrian_speeding")
    reported = episode.traj.speed[rows][episode.traj.valid[rows]] * 3.6
    assert len(reported) > 5000
    assert reported.max() <= PEDESTRIAN_MAX_SPEED_MS * 3.6 + 1e-3 < LIMIT  # SUMO's own speed: a hard cap
    v = _position_kmh(episode, rows)
    moving = v[v > 0.72]
    assert 3.5 <= np.median(moving) <= 4.9, np.median(moving)  # typical walking, not a crawl
    # position differences add stripe-change jitter and single-step walking-area jumps (~1 % of states)
    assert np.mean(v > LIMIT) <= 0.02, np.mean(v > LIMIT)


def test_joggers_exceed_5_kmh(episode) -> None:
    rows = (episode.agent_class == "pedestrian") & (episode.violation == "pedestrian_speeding")
    assert rows.sum() >= 5
    v = _position_kmh(episode, rows)
    moving = v[v > 0.72]
    assert np.median(moving) > 1.3 * LIMIT, np.median(moving)
    assert np.mean(moving > LIMIT) > 0.7
    assert np.percentile(moving, 99) < 14.0  # joggers, not cyclists: ~7-12 km/h


def test_pedestrian_speeding_injected_and_observed(episode) -> None:
    peds = episode.agent_class == "pedestrian"
    rate = episode.cfg.violations.pedestrian_speeding
    injected = episode.violation[peds] == "pedestrian_speeding"
    n = int(peds.sum())
    assert abs(injected.mean() - rate) <= 4 * np.sqrt(rate * (1 - rate) / n), (injected.mean(), rate, n)
    agents = np.nonzero(peds)[0]
    measured = observed_violations(episode.traj, episode.table, agents, episode.agent_class, slice(None))
    hit = np.array(["pedestrian_speeding" in measured.get(int(a), ()) for a in agents])
    assert hit[injected].mean() >= 0.9, hit[injected].mean()
    assert not hit[~injected].any()  # one-step position jumps of compliant walkers do not count


def test_pedestrian_vtypes_cap_the_walking_speed(tmp_path: Path) -> None:
    cfg = SimConfig()
    agents = [Agent("ped0", "pedestrian", "", 0.0, "a", "b"), Agent("ped1", "pedestrian", "jaywalking", 0.0, "a", "b"),
              Agent("ped2", "pedestrian", "pedestrian_speeding", 0.0, "a", "b")]
    write_routes(tmp_path / "r.rou.xml", agents, cfg.violations)
    vtypes = {m.group(1): m.group(0) for m in re.finditer(r'<vType id="([^"]+)"[^>]*>', (tmp_path / "r.rou.xml").read_text())}
    for vid in ("pedestrian__ok", "pedestrian__jaywalking"):
        cap = float(re.search(r'maxSpeed="([\d.]+)"', vtypes[vid]).group(1))
        assert "desiredMaxSpeed=" in vtypes[vid] and cap * 3.6 < LIMIT  # maxSpeed caps only with desiredMaxSpeed set
    desired = float(re.search(r'desiredMaxSpeed="([\d.]+)"', vtypes["pedestrian__pedestrian_speeding"]).group(1))
    assert desired * 3.6 > 1.5 * LIMIT


@pytest.mark.parametrize("value", [1.5, -0.1, "fast"])
def test_bad_pedestrian_speeding_rate_names_the_field(value) -> None:
    with pytest.raises(SimConfigError, match=r"pedestrian_speeding"):
        SimConfig.from_dict({"violations": {"pedestrian_speeding": value}})


def test_pedestrian_rates_must_sum_to_at_most_one() -> None:
    cfg = SimConfig.from_dict({"violations": {"jaywalking": 0.5, "jaywalking_midblock": 0.3, "pedestrian_speeding": 0.3}})
    with pytest.raises(DemandError, match=r"pedestrian.*violations\.pedestrian_speeding=0\.3"):
        check_config(cfg)
    check_config(SimConfig.from_dict({"violations": {"jaywalking": 0.5, "jaywalking_midblock": 0.3,
                                                     "pedestrian_speeding": 0.2}}))
