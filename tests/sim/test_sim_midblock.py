"""Mid-block jaywalking: only the injected pedestrians cross away from marked crossings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sim_helpers import tiny_config

from tracs_plugins.sim import DemandError, NetworkError, SimConfig, generate_dataset
from tracs_plugins.sim.checks import check_config
from tracs_plugins.sim.mapconv import AV2Map
from tracs_plugins.sim.observed import MIDBLOCK_CLEARANCE_M, midblock_states


def _midblock_visits(ep) -> np.ndarray:
    """[agents] whether the agent ever reports a mid-block crossing as its location (SUMO's own record)."""
    edges = {ep.net.lanes[i].edge for i in ep.net.midblock_crossings}
    is_mid = np.array([name in edges for name in ep.traj.locations.tolist()], dtype=bool)
    loc = ep.traj.location
    return (is_mid[np.where(loc >= 0, loc, 0)] & (loc >= 0)).any(axis=1)


def test_network_has_unmarked_midblock_crossings(episode) -> None:
    assert len(episode.net.midblock_crossings) >= 3 and episode.net.crossings
    assert not set(episode.net.midblock_crossings) & set(episode.net.crossings)
    # the halves of a split street pair up on opposite sides of its mid node
    assert all(a.split("-midblock")[0] != b.split("-midblock")[0] for a, b in episode.net.midblock_walks())


def test_only_midblock_jaywalkers_use_midblock_crossings(episode) -> None:
    visits = _midblock_visits(episode)
    peds = episode.agent_class == "pedestrian"
    injected = episode.violation == "jaywalking_midblock"
    assert injected.sum() >= 20
    assert visits[injected].mean() >= 0.4, visits[injected].mean()
    assert not visits[peds & ~injected].any()  # compliant and red-light jaywalkers are routed around them
    assert not visits[~peds].any()


def test_midblock_crossings_are_not_exported_to_the_av2_map(episode) -> None:
    big = 1e6
    crossings = AV2Map(episode.net).crop(-big, -big, big, big)["pedestrian_crossings"]
    assert len(crossings) == len(episode.net.crossings)
    centres = np.array([episode.net.lanes[i].shape.mean(axis=0) for i in episode.net.midblock_crossings])
    for c in crossings.values():
        pts = np.array([[p["x"], p["y"]] for p in c["edge1"] + c["edge2"]])
        d = np.linalg.norm(pts[:, None] - centres[None], axis=-1).min()
        assert d > MIDBLOCK_CLEARANCE_M  # AV2 shows no crossing anywhere near a mid-block one


def test_geometric_measure(episode) -> None:
    """On a mid-block crossing: flagged; on marked crossings and sidewalks: not."""
    lanes = episode.net.lanes
    mid = np.concatenate([lanes[i].shape.mean(axis=0, keepdims=True) for i in episode.net.midblock_crossings])
    marked = np.concatenate([lanes[i].shape for i in episode.net.crossings])
    sidewalk = np.concatenate([ln.shape for ln in lanes.values() if ln.function == "normal" and ln.kind is None])
    for xy, expected in ((mid, True), (marked, False), (sidewalk, False)):
        got = midblock_states(episode.table, xy[:, 0], xy[:, 1])
        assert got.all() if expected else not got.any(), (expected, got.mean())


def test_rate_and_measurement_within_tolerance(episode) -> None:
    """Injected share of pedestrians near the configured rate; measured only where injected."""
    from tracs_plugins.sim.observed import observed_violations

    peds = np.nonzero(episode.agent_class == "pedestrian")[0]
    rate = episode.cfg.violations.jaywalking_midblock
    injected = episode.violation[peds] == "jaywalking_midblock"
    assert abs(injected.mean() - rate) <= 4 * np.sqrt(rate * (1 - rate) / len(peds))
    measured = observed_violations(episode.traj, episode.table, peds, episode.agent_class, slice(None))
    hit = np.array(["jaywalking_midblock" in measured.get(int(a), ()) for a in peds])
    assert hit[injected].mean() >= 0.4
    assert hit[~injected].mean() <= 0.005, hit[~injected].mean()


def test_user_network_without_midblock_crossings_is_refused(tmp_path: Path) -> None:
    from tracs_plugins.sim.config import NetworkConfig
    from tracs_plugins.sim.network import build_network

    net = build_network(NetworkConfig(), "grid", 2, tmp_path / "net")  # no mid-block nodes
    cfg = tiny_config(tmp_path / "out", network={"net_file": str(net)}, violations={"jaywalking_midblock": 0.1})
    with pytest.raises(NetworkError, match=r"no mid-block crossings.*violations\.jaywalking_midblock: 0"):
        generate_dataset(cfg, progress=False)


def test_too_few_pedestrians_is_refused() -> None:
    cfg = SimConfig.from_dict({"demand": {"agents_per_minute": 10, "duration_s": 60, "warmup_s": 0,
                                          "mix": {"vehicle": 1.0, "pedestrian": 0.01}},
                               "window": {"focal_mix": {"vehicle": 1.0}},
                               "violations": {"jaywalking_midblock": 0.1}})
    with pytest.raises(DemandError, match=r"too few.*demand\.mix\.pedestrian"):
        check_config(cfg)
