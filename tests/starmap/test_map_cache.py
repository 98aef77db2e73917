"""The map-digest LRU of static features gives exactly what building them per scene gives."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import tracs_plugins.starmap.features as features_module
from tracs_plugins.scene import load_scene
from tracs_plugins.sources import Normal
from tracs_plugins.starmap import StarMap, StarMapConfig
from tracs_plugins.vocabulary import MAP_FEATURES

ATOMS = ["over(vehicle_lane)", "distance(intersection)", "enters(crossing)", "follows(focal_lane)",
         "approaches(drivable_area)", "over(bike_lane)", "speed"]


@pytest.fixture()
def two_copies(tmp_path: Path, real_scenario_dir: Path) -> list[Path]:
    """The real scenario in two folders: byte-identical maps, so the second hits the cache."""
    out = []
    for name in ("a", "b"):
        shutil.copytree(real_scenario_dir, tmp_path / name)
        out.append(tmp_path / name)
    return out


def _candidates(scene) -> np.ndarray:  # noqa: ANN001
    hist = scene.focal_history
    v = hist[-1] - hist[-2]
    t = np.arange(1, 61)[None, :, None]
    return hist[-1] + t * v * np.array([0.5, 1.0, 1.5])[:, None, None]


def _sources(scene, config: StarMapConfig) -> dict:  # noqa: ANN001
    return StarMap(config).sources(scene, _candidates(scene), ATOMS)


def _assert_same_sources(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], Normal):
            np.testing.assert_array_equal(a[key].mean, b[key].mean)
            np.testing.assert_array_equal(a[key].std, b[key].std)
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_cache_hit_equals_building_per_scene(two_copies: list[Path], monkeypatch: pytest.MonkeyPatch) -> None:
    config = StarMapConfig(num_samples=8)
    features_module.clear_map_cache()
    first, second = (load_scene(d) for d in two_copies)
    assert first.map_digest == second.map_digest is not None
    cached = [_sources(first, config), _sources(second, config)]
    assert len(features_module._MAP_CACHE) == 1  # the second scene reused the first's map part
    monkeypatch.setattr(features_module, "MAP_CACHE_SIZE", 0)
    fresh = _sources(load_scene(two_copies[1]), config)
    for got in cached:
        _assert_same_sources(got, fresh)


def test_focal_lane_is_per_scene_on_a_shared_map(two_copies: list[Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """Same map, another focal agent position: the cached map part must not carry the focal lane."""
    config = StarMapConfig(num_samples=8)
    features_module.clear_map_cache()
    first, second = (load_scene(d) for d in two_copies)
    moved = first.focal_positions.copy()
    lane = next(iter(first.static_map.vector_lane_segments.values()))
    centre = np.asarray(lane.polygon_boundary[:, :2]).mean(axis=0)  # inside another lane
    moved[: first.num_history_steps] += centre - moved[first.num_history_steps - 1]
    second.__dict__["focal_positions"] = moved  # overrides the cached_property
    fa = StarMap(config).features(first)
    fb = StarMap(config).features(second)
    monkeypatch.setattr(features_module, "MAP_CACHE_SIZE", 0)
    third = load_scene(two_copies[1])
    third.__dict__["focal_positions"] = moved
    ref = StarMap(config).features(third)
    assert fb.focal_lane_id == ref.focal_lane_id != fa.focal_lane_id  # the test moves the focal lane
    np.testing.assert_array_equal(fb.map_features["focal_lane"].edges, ref.map_features["focal_lane"].edges)
    assert set(fb.map_features) == set(MAP_FEATURES)
    assert fa.map_features is not fb.map_features  # each scene owns its dict
    for name in MAP_FEATURES:
        if name != "focal_lane":
            assert fa.map_features[name] is fb.map_features[name]  # shared, built once


def test_a_copy_with_another_map_does_not_reuse_the_cache(real_scenario_dir: Path) -> None:
    """``dataclasses.replace(scene, static_map=...)`` (as users edit maps) drops the digest."""
    import dataclasses

    features_module.clear_map_cache()
    scene = load_scene(real_scenario_dir)
    StarMap(StarMapConfig(num_samples=2)).features(scene)
    assert scene.map_digest is not None and len(features_module._MAP_CACHE) == 1
    empty_map = dataclasses.replace(scene.static_map, vector_lane_segments={})
    copy = dataclasses.replace(scene, _cache={}, static_map=empty_map)
    assert copy.map_digest is None
    feats = StarMap(StarMapConfig(num_samples=2)).features(copy)
    assert not feats.map_features["vehicle_lane"].present
    same_map = dataclasses.replace(scene, _cache={})
    assert same_map.map_digest is None  # conservative: a copy never claims the digest


def test_lru_is_bounded(tmp_path: Path, real_scenario_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(features_module, "MAP_CACHE_SIZE", 2)
    features_module.clear_map_cache()
    scene = load_scene(real_scenario_dir)
    for i in range(4):
        scene.set_map_digest(f"digest{i}")
        scene._cache.clear()
        StarMap(StarMapConfig(num_samples=2)).features(scene)
    assert [k[0] for k in features_module._MAP_CACHE] == ["digest2", "digest3"]
    features_module.clear_map_cache()
