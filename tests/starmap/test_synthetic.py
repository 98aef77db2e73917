"""Relations on hand-made geometries whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.stats import norm

from tracs_plugins.sources import Normal
from tracs_plugins.starmap import MapFeature, SceneFeatures, StarMap, StarMapConfig
from tracs_plugins.starmap.agents import AgentStates
from tracs_plugins.vocabulary import AGENT_CLASSES, MAP_FEATURES, RELATIONS, atom_key

from .helpers import probe_trajectories
from .reference import reference_relation_samples

SQUARE = shapely.box(0.0, 0.0, 10.0, 10.0)
LANE_CENTER = np.array([[0.0, 5.0], [5.0, 5.0], [10.0, 5.0]])


def synthetic_features(
    std: float = 0.0, agents: dict | None = None, focal_class: str = "vehicle"
) -> SceneFeatures:
    """A 10 m square bike lane whose centerline runs +x at y=5; a solid line along y=0."""
    feats = {}
    for name in MAP_FEATURES:
        if name in ("bike_lane", "drivable_area"):
            feats[name] = MapFeature.area(name, [SQUARE], [LANE_CENTER], std)
        elif name in ("bike_lane_centerline", "focal_lane"):
            feats[name] = MapFeature.line(name, [LANE_CENTER], std)
        elif name == "solid_line":
            feats[name] = MapFeature.line(name, [np.array([[0.0, 0.0], [10.0, 0.0]])], std)
        elif name.endswith(("_line", "_centerline")):
            feats[name] = MapFeature.line(name, [], std)  # absent
        else:
            feats[name] = MapFeature.area(name, [], [], std)  # absent
    agents = agents or {}
    pos = {
        c: np.asarray(agents.get(c, (np.zeros((0, 2)), None))[0], float).reshape(-1, 2) for c in AGENT_CLASSES
    }
    vel = {
        c: np.asarray(agents[c][1], float).reshape(-1, 2) if c in agents else np.zeros((0, 2))
        for c in AGENT_CLASSES
    }
    lag = {c: np.zeros(len(pos[c])) for c in AGENT_CLASSES}
    return SceneFeatures("synthetic", feats, AgentStates(pos, vel, lag), focal_class, np.zeros((2, 2)))


def straight(start, velocity, steps=3, dt=0.1) -> tuple[np.ndarray, np.ndarray]:
    """One trajectory at constant velocity and its history."""
    start, velocity = np.asarray(start, float), np.asarray(velocity, float)
    pts = start + dt * velocity * np.arange(-2, steps)[:, None]
    return pts[None, 2:], pts[:2]


EXACT = StarMapConfig(num_samples=4, placement_std={f: 0.0 for f in MAP_FEATURES})


def values(feats, traj, hist, keys, config=None):
    return StarMap(config or EXACT).sources(feats, traj, keys, history=hist)


def test_point_relations_inside_and_outside() -> None:
    feats = synthetic_features()
    traj, hist = straight([4.0, 5.0], [10.0, 0.0])  # inside, moving +x along the centerline
    v = values(
        feats,
        traj,
        hist,
        ["over(bike_lane)", "distance(bike_lane)", "follows(bike_lane)", "opposes(bike_lane)"],
    )
    np.testing.assert_allclose(v["over(bike_lane)"], 1.0)
    np.testing.assert_allclose(v["distance(bike_lane)"].mean, 0.0)
    np.testing.assert_allclose(v["follows(bike_lane)"], 1.0)
    np.testing.assert_allclose(v["opposes(bike_lane)"], 0.0)
    traj, hist = straight(
        [15.0, 5.0], [-10.0, 0.0]
    )  # 5 m right of the lane, driving towards it against its direction
    v = values(
        feats,
        traj,
        hist,
        [
            "over(bike_lane)",
            "distance(bike_lane)",
            "approaches(bike_lane)",
            "opposes(bike_lane)",
            "faces(bike_lane)",
        ],
    )
    np.testing.assert_allclose(v["over(bike_lane)"], 0.0)
    np.testing.assert_allclose(v["distance(bike_lane)"].mean[0], [5.0, 4.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(v["approaches(bike_lane)"], 1.0)
    np.testing.assert_allclose(v["opposes(bike_lane)"], 1.0)
    np.testing.assert_allclose(v["faces(bike_lane)"], 1.0)


def test_transitions_enter_exit_cross() -> None:
    feats = synthetic_features()
    traj, hist = straight([-0.4, 5.0], [10.0, 0.0], steps=2)  # state 0 at x=-0.4 -> x'=0.6 enters
    v = values(
        feats,
        traj,
        hist,
        ["enters(bike_lane)", "exits(bike_lane)", "crosses(bike_lane)", "intersects(bike_lane)"],
    )
    # states: x=-0.4 (x'=0.6) then x=0.6 (x'=1.6)
    assert v["enters(bike_lane)"][0].tolist() == [1.0, 0.0]
    assert v["exits(bike_lane)"][0].tolist() == [0.0, 0.0]
    assert v["crosses(bike_lane)"][0].tolist() == [1.0, 0.0]
    assert v["intersects(bike_lane)"][0].tolist() == [1.0, 1.0]
    # stepping over the solid line at y=0 crosses it; running along it does not
    traj, hist = straight([5.0, 0.5], [0.0, -10.0], steps=1)
    assert values(feats, traj, hist, ["crosses(solid_line)"])["crosses(solid_line)"].item() == 1.0
    traj, hist = straight([5.0, 0.05], [10.0, 0.0], steps=1)
    v = values(
        feats,
        traj,
        hist,
        ["crosses(solid_line)", "intersects(solid_line)", "over(solid_line)", "follows(solid_line)"],
    )
    assert v["crosses(solid_line)"].item() == 0.0
    assert v["intersects(solid_line)"].item() == 1.0 and v["over(solid_line)"].item() == 1.0
    assert v["follows(solid_line)"].item() == pytest.approx(1.0)


def test_follows_is_clamped_cosine_and_zero_when_standing() -> None:
    feats = synthetic_features()
    traj, hist = straight([3.0, 4.0], [5.0, 5.0])  # 45 degrees to the +x centerline
    v = values(feats, traj, hist, ["follows(bike_lane_centerline)", "opposes(bike_lane_centerline)"])
    np.testing.assert_allclose(v["follows(bike_lane_centerline)"], np.cos(np.pi / 4), atol=1e-12)
    np.testing.assert_allclose(v["opposes(bike_lane_centerline)"], 0.0)
    traj, hist = straight([3.0, 4.0], [0.0, 0.0])
    v = values(
        feats,
        traj,
        hist,
        [
            "follows(bike_lane_centerline)",
            "opposes(bike_lane_centerline)",
            "faces(bike_lane)",
            "yaw_rate",
            "speed",
        ],
    )
    for key in (
        "follows(bike_lane_centerline)",
        "opposes(bike_lane_centerline)",
        "faces(bike_lane)",
        "yaw_rate",
        "speed",
    ):
        np.testing.assert_allclose(v[key], 0.0, err_msg=key)


def test_placement_uncertainty_matches_gaussian_closed_form() -> None:
    """On the edge x=10 over is a coin flip; 3 m outside, distance ~ Normal(3, std) and P(over)=0."""
    std = 0.3
    feats = synthetic_features(std=std)
    cfg = StarMapConfig(num_samples=4000, seed=1, placement_std={"bike_lane": std})
    traj = np.array([[[10.0, 5.0], [13.0, 5.0], [10.0 + std, 5.0]]])
    hist = np.array([[10.0, 5.0], [10.0, 5.0]])
    v = StarMap(cfg).sources(feats, traj, ["over(bike_lane)", "distance(bike_lane)"], history=hist)
    p = v["over(bike_lane)"][0]
    assert abs(p[0] - 0.5) < 0.03
    assert p[1] == 0.0
    assert abs(p[2] - norm.cdf(-1.0)) < 0.03  # one std outside the edge
    d = v["distance(bike_lane)"]
    assert abs(d.mean[0, 1] - 3.0) < 0.02 and abs(d.std[0, 1] - std) < 0.02


def test_absent_features_take_documented_defaults() -> None:
    feats = synthetic_features()
    traj, hist = straight([4.0, 5.0], [10.0, 0.0])
    keys = [atom_key(r, "bus_lane") for r in RELATIONS] + [atom_key(r, "bus") for r in RELATIONS]
    cfg = StarMapConfig(num_samples=4)
    v = StarMap(cfg).sources(feats, traj, keys, history=hist)
    for key in keys:
        if key.startswith("distance"):
            assert isinstance(v[key], Normal)
            np.testing.assert_allclose(v[key].mean, cfg.absent_distance)
            np.testing.assert_allclose(v[key].std, 0.0)
        else:
            np.testing.assert_allclose(v[key], 0.0, err_msg=key)


def test_agents_are_discs_moving_at_constant_velocity() -> None:
    # a vehicle 6 m ahead, driving away at 5 m/s; the focal state moves at 10 m/s: gap closes 0.5 m per step
    feats = synthetic_features(agents={"vehicle": ([[6.0, 5.0]], [[5.0, 0.0]])})
    cfg = StarMapConfig(num_samples=3, agent_std=0.0, agent_std_growth=0.0)
    traj, hist = straight([0.0, 5.0], [10.0, 0.0], steps=4)
    v = StarMap(cfg).sources(
        feats,
        traj,
        ["distance(vehicle)", "approaches(vehicle)", "follows(vehicle)", "faces(vehicle)", "over(vehicle)"],
        history=hist,
    )
    r = cfg.agent_radius["vehicle"]
    expected = [(6.0 + 5.0 * 0.1 * (t + 1)) - 1.0 * t - r for t in range(4)]  # state t is future step t+1
    np.testing.assert_allclose(v["distance(vehicle)"].mean[0], expected, atol=1e-12)
    np.testing.assert_allclose(v["distance(vehicle)"].std, 0.0, atol=1e-12)
    np.testing.assert_allclose(v["approaches(vehicle)"], 1.0)
    np.testing.assert_allclose(v["follows(vehicle)"], 1.0)
    np.testing.assert_allclose(v["faces(vehicle)"], 1.0)
    np.testing.assert_allclose(v["over(vehicle)"], 0.0)


def test_agent_uncertainty_grows_with_horizon() -> None:
    feats = synthetic_features(agents={"vehicle": ([[20.0, 5.0]], [[0.0, 0.0]])})
    cfg = StarMapConfig(num_samples=2000, agent_std=0.2, agent_std_growth=0.5)
    traj = np.tile(np.array([[0.0, 5.0]]), (1, 30, 1))
    v = StarMap(cfg).sources(feats, traj, ["distance(vehicle)"], history=np.array([[0.0, 5.0], [0.0, 5.0]]))
    std = v["distance(vehicle)"].std[0]
    expected = cfg.agent_std + cfg.agent_std_growth * cfg.dt * np.arange(1, 31)
    np.testing.assert_allclose(std, expected, rtol=0.08)
    assert np.all(np.diff(std[::5]) > 0)


@pytest.mark.parametrize("std", [0.0, 0.5])
def test_synthetic_agreement_with_reference(std: float) -> None:
    feats = synthetic_features(
        std=std, agents={"pedestrian": ([[5.0, 6.0], [12.0, 1.0]], [[1.0, 0.0], [0.0, -1.0]])}
    )
    cfg = StarMapConfig(num_samples=5, seed=2, placement_std={f: std for f in MAP_FEATURES})
    smap = StarMap(cfg)
    starts = np.array([[1.0, 5.0], [9.8, 9.9], [10.2, 5.0], [5.0, 0.1], [-1.0, -1.0], [5.0, 5.5]])
    traj, hist = probe_trajectories(starts, seed=4, steps=5)
    for k in range(len(traj)):
        for feature in ("bike_lane", "bike_lane_centerline", "solid_line", "pedestrian", "bus_lane"):
            keys = [atom_key(r, feature) for r in RELATIONS]
            fast = smap.sources(feats, traj[k : k + 1], keys, history=hist[k])
            for key in keys:
                ref = reference_relation_samples(smap, feats, key, traj[k : k + 1], hist[k])
                got = fast[key].mean if isinstance(fast[key], Normal) else fast[key]
                np.testing.assert_allclose(got, ref.mean(-1), atol=1e-7, err_msg=f"{key} mode {k}")


def test_approaches_with_the_papers_vertex_metric() -> None:
    """The two metrics differ when moving parallel to a long edge: its corner gets closer, the edge does not."""
    feats = synthetic_features()
    traj, hist = straight(
        [5.0, -20.0], [0.0, 10.0], steps=3
    )  # towards the bottom edge (0,0)-(10,0) at its midpoint
    geometry = values(feats, traj, hist, ["approaches(bike_lane)"])["approaches(bike_lane)"]
    np.testing.assert_allclose(geometry, 1.0)
    cfg = StarMapConfig(
        num_samples=4, placement_std={f: 0.0 for f in MAP_FEATURES}, approach_metric="vertices"
    )
    vertex = values(feats, traj, hist, ["approaches(bike_lane)"], cfg)["approaches(bike_lane)"]
    np.testing.assert_allclose(vertex, 1.0)  # also closer to the corners (0,0), (10,0) here
    traj, hist = straight([5.0, -20.0], [10.0, 0.0], steps=3)  # passing beneath: vertex (10,0) gets closer
    vertex = values(feats, traj, hist, ["approaches(bike_lane)"], cfg)["approaches(bike_lane)"]
    np.testing.assert_allclose(vertex, 1.0)
    traj, hist = straight(
        [5.0, -20.0], [-10.0, 0.0], steps=3
    )  # moving left: nearest vertex (0,0) gets closer too
    vertex = values(feats, traj, hist, ["approaches(bike_lane)"], cfg)["approaches(bike_lane)"]
    geometry = values(feats, traj, hist, ["approaches(bike_lane)"])["approaches(bike_lane)"]
    np.testing.assert_allclose(vertex, 1.0)
    np.testing.assert_allclose(geometry, 0.0)  # but the distance to the edge stays 20 m


@pytest.mark.parametrize("std", [0.0, 0.5])
def test_vertex_metric_agrees_with_reference(std: float) -> None:
    feats = synthetic_features(std=std)
    cfg = StarMapConfig(
        num_samples=5, seed=2, placement_std={f: std for f in MAP_FEATURES}, approach_metric="vertices"
    )
    smap = StarMap(cfg)
    starts = np.array([[1.0, 5.0], [9.8, 9.9], [10.2, 5.0], [5.0, 0.1], [-1.0, -1.0], [5.0, -20.0]])
    traj, hist = probe_trajectories(starts, seed=7, steps=5)
    for k in range(len(traj)):
        for feature in ("bike_lane", "solid_line"):
            key = f"approaches({feature})"
            fast = smap.sources(feats, traj[k : k + 1], [key], history=hist[k])[key]
            ref = reference_relation_samples(smap, feats, key, traj[k : k + 1], hist[k])
            np.testing.assert_allclose(fast, ref.mean(-1), atol=1e-12, err_msg=f"{key} mode {k}")


def test_follows_with_the_papers_vertex_formula() -> None:
    """Closest vertex v' and next(v') - v': at the last vertex of a line the direction is undefined (0)."""
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # east, then north
    feats = synthetic_features()
    feats.map_features["solid_line"] = MapFeature.line("solid_line", [line], 0.0)
    cfg = StarMapConfig(num_samples=2, placement_std={f: 0.0 for f in MAP_FEATURES}, follows_metric="vertex")
    heading_east = [10.0, 0.0]
    # near (8, 1): closest vertex (10, 0), whose next is (10, 10): north -> following east is cos 90 = 0
    traj, hist = straight([8.0, 1.0], heading_east, steps=1)
    assert values(feats, traj, hist, ["follows(solid_line)"], cfg)[
        "follows(solid_line)"
    ].item() == pytest.approx(0.0)
    # the segment form says the nearest segment runs east: follows = 1
    assert values(feats, traj, hist, ["follows(solid_line)"])["follows(solid_line)"].item() == pytest.approx(
        1.0
    )
    # near (11, 11): closest vertex is the line's last one: next(v) = v, direction undefined -> 0
    traj, hist = straight([11.0, 11.0], [0.0, 10.0], steps=1)
    assert values(feats, traj, hist, ["follows(solid_line)"], cfg)["follows(solid_line)"].item() == 0.0


@pytest.mark.parametrize("std", [0.0, 0.5])
def test_vertex_follows_agrees_with_reference(std: float) -> None:
    feats = synthetic_features(std=std)
    cfg = StarMapConfig(
        num_samples=5, seed=3, placement_std={f: std for f in MAP_FEATURES}, follows_metric="vertex"
    )
    smap = StarMap(cfg)
    starts = np.array([[1.0, 5.0], [9.8, 9.9], [10.2, 5.0], [5.0, 0.1], [-1.0, -1.0], [5.0, 5.5]])
    traj, hist = probe_trajectories(starts, seed=8, steps=5)
    for k in range(len(traj)):
        for key in ("follows(bike_lane)", "opposes(bike_lane_centerline)", "follows(solid_line)"):
            fast = smap.sources(feats, traj[k : k + 1], [key], history=hist[k])[key]
            ref = reference_relation_samples(smap, feats, key, traj[k : k + 1], hist[k])
            np.testing.assert_allclose(fast, ref.mean(-1), atol=1e-9, err_msg=f"{key} mode {k}")
