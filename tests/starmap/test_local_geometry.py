"""Query-local geometry (``MapFeature.local``) gives what the whole type's union gives.

``over``/``distance``/``approaches``/``enters``/``exits`` of an area type are computed against
the union of only the members near the queried states (inside tests) or only the members'
edges that can be nearest (distances); the whole union is built only for the other relations.
These tests compare that path with the same feature given as its whole union (a
``MapFeature`` without members, which the relations then use as before), on the real scene
and on synthetic members: adjacent boxes whose shared edges are queried exactly (std 0),
self-intersecting and degenerate rings (``make_valid``), many small members.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from tracs_plugins.sources import Normal
from tracs_plugins.starmap import MapFeature, SceneFeatures, StarMap, StarMapConfig
from tracs_plugins.starmap.agents import AgentStates
from tracs_plugins.starmap.geometry import AREA
from tracs_plugins.starmap.members import Members
from tracs_plugins.vocabulary import AGENT_CLASSES, MAP_FEATURES, atom_key

from .helpers import probe_trajectories

LOCAL_RELATIONS = ("over", "distance", "approaches", "enters", "exits")
AREAS = ("drivable_area", "vehicle_lane", "bike_lane", "intersection", "crossing")


def _whole(mf: MapFeature) -> MapFeature:
    """The same area type given as its whole union (no members): the relations' old path."""
    return MapFeature(mf.name, AREA, mf.geometry, mf.components, mf.edges, mf.directions, mf.std)


def _assert_same(a: dict, b: dict, atol: float = 1e-9) -> None:
    for key, x in a.items():
        y = b[key]
        pairs = [(x.mean, y.mean), (x.std, y.std)] if isinstance(x, Normal) else [(x, y)]
        for u, v in pairs:
            np.testing.assert_allclose(u, v, rtol=0, atol=atol, err_msg=key)


@pytest.mark.parametrize("std", [0.2, 1.5])
def test_real_scene_local_equals_whole_union(real_scene, std: float) -> None:
    config = StarMapConfig(
        num_samples=8, seed=4, placement_std={f: std for f in StarMapConfig().placement_std}
    )
    smap = StarMap(config)
    feats = smap.features(real_scene)
    rng = np.random.default_rng(1)
    starts = [real_scene.focal_history[-1]]
    for name in AREAS:
        edges = feats.map_features[name].edges
        starts += list(edges[rng.integers(len(edges), size=3), :2] + rng.normal(0, 0.5, (3, 2)))
    traj, hist = probe_trajectories(np.asarray(starts), seed=2, steps=12)
    whole = SceneFeatures(
        feats.scenario_id, dict(feats.map_features), feats.agents, feats.focal_class, feats.history
    )
    for name in AREAS:
        whole.map_features[name] = _whole(feats.map_features[name])
    keys = [atom_key(r, f) for r in LOCAL_RELATIONS for f in AREAS]
    for k in range(len(traj)):  # one mode at a time (small boxes) and all at once (a large one)
        _assert_same(
            smap.sources(feats, traj[k : k + 1], keys, history=hist[k]),
            smap.sources(whole, traj[k : k + 1], keys, history=hist[k]),
        )
    _assert_same(
        smap.sources(feats, traj, keys, history=hist[0]), smap.sources(whole, traj, keys, history=hist[0])
    )


def test_rule_atoms_never_build_a_whole_union(real_scene) -> None:
    """The seven rules' map atoms (over/distance of areas) stay on the local path."""
    from tracs_plugins.starmap.features import clear_map_cache

    clear_map_cache()
    real_scene._cache.clear()
    smap = StarMap(StarMapConfig(num_samples=8))
    feats = smap.features(real_scene)
    fut = real_scene.focal_future[None]
    atoms = [
        "over(drivable_area)",
        "over(bike_lane)",
        "distance(bike_lane)",
        "over(intersection)",
        "distance(crossing)",
    ]
    smap.sources(feats, fut, atoms)
    for name in ("drivable_area", "bike_lane", "intersection", "crossing"):
        assert feats.map_features[name]._full is None, name  # no union_all of the whole type
    clear_map_cache()
    real_scene._cache.clear()


SQUARES = [
    shapely.box(0, 0, 10, 3),
    shapely.box(0, 3, 10, 6),
    shapely.box(10, 0, 20, 3),
    shapely.box(30, 30, 31, 31),
]
BOWTIE = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])
SPIKE = shapely.Polygon([(0, 0), (10, 0), (10, 10), (5, 10), (5, 15), (5, 10), (0, 10)])
CASES = {
    "adjacent": SQUARES,
    "overlapping": [shapely.box(0, 0, 10, 3), shapely.box(5, 1, 15, 5), shapely.box(2, -2, 3, 8)],
    "bowtie only": [BOWTIE],
    "bowtie and box": [BOWTIE, shapely.box(12, 0, 14, 2)],
    "spike": [SPIKE, shapely.box(20, 0, 22, 2)],
    "degenerate only": [shapely.Polygon([(0, 0), (5, 0), (10, 0)])],
    "many": [shapely.box(x, y, x + 1, y + 1) for x in range(-2, 20) for y in range(-3, 8, 2)],
}


def _synthetic(members: Members | list, std: float, whole: bool) -> SceneFeatures:
    feats = {}
    for name in MAP_FEATURES:
        if name in AREAS:
            mf = MapFeature.area(name, members, [np.array([[0.0, 5.0], [10.0, 5.0]])], std)
            feats[name] = _whole(mf) if whole else mf
        else:
            feats[name] = MapFeature.line(name, [], std)
    empty = {c: np.zeros((0, 2)) for c in AGENT_CLASSES}
    agents = AgentStates(empty, empty, {c: np.zeros(0) for c in AGENT_CLASSES})
    return SceneFeatures("synthetic", feats, agents, "vehicle", np.zeros((2, 2)))


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("std", [0.0, 0.4])
@pytest.mark.parametrize("as_rings", [False, True])
def test_synthetic_members_local_equals_whole_union(case: str, std: float, as_rings: bool) -> None:
    polys = CASES[case]

    def members() -> Members | list:
        if not as_rings:  # shapely polygons (MapFeature.area's list form)
            return list(polys)
        rings = [np.asarray(p.exterior.coords)[:-1] for p in polys]  # the path lanes and crossings take
        return Members.from_rings(np.concatenate(rings), np.array([len(r) for r in rings]))

    config = StarMapConfig(num_samples=6, seed=5, placement_std={f: std for f in MAP_FEATURES})
    smap = StarMap(config)
    gx, gy = np.meshgrid(np.arange(-2.0, 22.0, 1.0), np.arange(-3.0, 9.0, 1.0))
    on_grid = np.stack([gx, gy], -1).reshape(8, -1, 2)  # on box edges and shared edges exactly
    rng = np.random.default_rng(3)
    for traj in (on_grid, rng.uniform([-3, -4], [22, 10], (5, 12, 2))):
        hist = np.stack([traj[0, 0] - [0.2, 0.1], traj[0, 0] - [0.1, 0.05]])
        keys = [atom_key(r, f) for r in LOCAL_RELATIONS for f in ("bike_lane", "crossing")]
        local = smap.sources(_synthetic(members(), std, whole=False), traj, keys, history=hist)
        whole = smap.sources(_synthetic(members(), std, whole=True), traj, keys, history=hist)
        _assert_same(local, whole)
