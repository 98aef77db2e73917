"""Fast path == slow shapely reference, for every relation and feature type, on the real AV2 scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tracs_plugins.sources import Normal
from tracs_plugins.starmap import StarMap, StarMapConfig
from tracs_plugins.vocabulary import AGENT_FEATURES, FEATURE_TYPES, RELATIONS, atom_key

from .helpers import probe_trajectories
from .reference import reference_kinematics, reference_relation_samples

# wide placement noise so that states near boundaries get fractional probabilities
CONFIG = StarMapConfig(
    num_samples=6,
    seed=3,
    placement_std={f: 0.6 for f in StarMapConfig().placement_std},
    agent_std=0.5,
)


@pytest.fixture(scope="module")
def setup(real_scene):
    smap = StarMap(CONFIG)
    feats = smap.features(real_scene)
    rng = np.random.default_rng(0)
    starts = [real_scene.focal_history[-1]]
    for name in (
        "drivable_area",
        "bike_lane",
        "intersection",
        "crossing",
        "solid_line",
        "dashed_line",
        "focal_lane",
    ):
        edges = feats.map_features[name].edges
        pick = edges[rng.integers(len(edges), size=2)]
        starts += list(pick[:, :2] + rng.normal(0, 0.7, (2, 2)))
    for cls in ("vehicle", "pedestrian"):
        pos = feats.agents.last_position[cls]
        starts += list(pos[rng.integers(len(pos), size=2)] + rng.normal(0, 1.5, (2, 2)))
    traj, hist = probe_trajectories(np.asarray(starts), seed=1, steps=6)
    return smap, feats, traj, hist


def _check_feature(setup, feature: str) -> None:
    smap, feats, traj, hist = setup
    for k in range(len(traj)):
        fast = smap.sources(
            feats, traj[k : k + 1], [atom_key(r, feature) for r in RELATIONS], history=hist[k]
        )
        for relation in RELATIONS:
            key = atom_key(relation, feature)
            ref = reference_relation_samples(smap, feats, key, traj[k : k + 1], hist[k])
            if relation == "distance":
                assert isinstance(fast[key], Normal)
                np.testing.assert_allclose(
                    fast[key].mean, ref.mean(-1), atol=1e-7, err_msg=f"{key} mean, mode {k}"
                )
                np.testing.assert_allclose(
                    fast[key].std, ref.std(-1), atol=1e-6, err_msg=f"{key} std, mode {k}"
                )
            else:
                np.testing.assert_allclose(fast[key], ref.mean(-1), atol=1e-7, err_msg=f"{key}, mode {k}")


@pytest.mark.parametrize("feature", FEATURE_TYPES)
def test_every_relation_agrees_with_reference(setup, feature: str) -> None:
    _check_feature(setup, feature)


def test_probe_states_exercise_fractional_and_positive_cases(setup) -> None:
    """Guard against a vacuous agreement: the probe states must hit most relations."""
    smap, feats, traj, hist = setup
    hit = set()
    fractional = 0
    for k in range(len(traj)):
        values = smap.sources(
            feats,
            traj[k : k + 1],
            [atom_key(r, f) for r in RELATIONS if r != "distance" for f in FEATURE_TYPES],
            history=hist[k],
        )
        for key, v in values.items():
            if np.any(v > 0):
                hit.add(key.split("(")[0])
            fractional += int(np.sum((v > 0) & (v < 1)))
    assert {"over", "approaches", "intersects", "follows", "opposes", "faces", "crosses"} <= hit
    assert fractional > 20


def test_kinematics_agree_with_reference(setup) -> None:
    smap, feats, traj, hist = setup
    for k in range(len(traj)):
        fast = smap.sources(feats, traj[k : k + 1], ["speed", "acceleration", "yaw_rate"], history=hist[k])
        ref = reference_kinematics(traj[k : k + 1], hist[k], CONFIG.dt, CONFIG.heading_min_speed)
        for name in ref:
            np.testing.assert_allclose(fast[name], ref[name], atol=1e-8, err_msg=name)


def test_agents_come_from_history_only(real_scene) -> None:
    """Exactly the non-focal tracks of a known class seen in the last observed second are agents."""
    from tracs_plugins.vocabulary import AV2_OBJECT_TYPE_TO_CLASS

    h_last = real_scene.num_history_steps - 1
    expected = {c: 0 for c in AGENT_FEATURES}
    for track in real_scene.scenario.tracks:
        cls = AV2_OBJECT_TYPE_TO_CLASS.get(track.object_type.value)
        seen = [int(s.timestep) for s in track.object_states if int(s.timestep) <= h_last]
        if track.track_id != real_scene.scenario.focal_track_id and cls and seen:
            expected[cls] += int(h_last - max(seen) <= CONFIG.agent_max_staleness_steps)
    feats = StarMap(CONFIG).features(real_scene)
    assert {c: len(v) for c, v in feats.agents.last_position.items()} == expected
    assert sum(expected.values()) > 0


@pytest.mark.parametrize(
    "feature", ["drivable_area", "bike_lane", "vehicle_lane_centerline", "dashed_line", "focal_lane"]
)
def test_papers_literal_vertex_variants_agree_with_reference(setup, feature: str) -> None:
    _, feats, traj, hist = setup
    smap = StarMap(dataclasses.replace(CONFIG, approach_metric="vertices", follows_metric="vertex"))
    keys = [atom_key(r, feature) for r in ("approaches", "follows", "opposes")]
    for k in range(len(traj)):
        fast = smap.sources(feats, traj[k : k + 1], keys, history=hist[k])
        for key in keys:
            ref = reference_relation_samples(smap, feats, key, traj[k : k + 1], hist[k])
            np.testing.assert_allclose(fast[key], ref.mean(-1), atol=1e-7, err_msg=f"{key}, mode {k}")
