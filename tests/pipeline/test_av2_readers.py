"""The one AV2 reader (``tracs_plugins.av2io``) and what is built on it equal av2's own loaders.

``load_scene`` must build exactly the av2 objects av2's loaders build, and the batch
features must hold exactly the positions av2's loader gives for the same tracks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
from av2.map.map_api import ArgoverseStaticMap

from tracs_plugins.frames import to_local
from tracs_plugins.pipeline.features import FeatureConfig, extract_features
from tracs_plugins.scene import (
    SceneError,
    find_scenario_files,
    load_scene,
    read_scenario_parquet,
    static_map_from_json,
)


def _assert_same_scenario(sa, sb) -> None:  # noqa: ANN001
    assert (sa.scenario_id, sa.focal_track_id, sa.city_name, sa.map_id, sa.slice_id) == (
        sb.scenario_id, sb.focal_track_id, sb.city_name, sb.map_id, sb.slice_id)
    np.testing.assert_array_equal(sa.timestamps_ns, sb.timestamps_ns)
    assert [t.track_id for t in sa.tracks] == [t.track_id for t in sb.tracks]
    for ta, tb in zip(sa.tracks, sb.tracks, strict=True):
        assert (ta.object_type, ta.category) == (tb.object_type, tb.category)
        assert ta.object_states == tb.object_states


def _assert_same_map(ma, mb) -> None:  # noqa: ANN001
    assert ma.log_id == mb.log_id
    for name in ("vector_drivable_areas", "vector_lane_segments", "vector_pedestrian_crossings"):
        da, db = getattr(ma, name), getattr(mb, name)
        assert list(da) == list(db), name
        for key in da:
            fa, fb = vars(da[key]), vars(db[key])
            assert fa.keys() == fb.keys()
            for field, va in fa.items():
                vb = fb[field]
                if hasattr(va, "xyz"):  # Polyline boundaries and crossing edges
                    np.testing.assert_array_equal(va.xyz, vb.xyz)
                elif isinstance(va, np.ndarray):
                    np.testing.assert_array_equal(va, vb)
                else:
                    assert va == vb, (name, key, field)
    assert (ma.raster_drivable_area_layer, ma.raster_roi_layer, ma.raster_ground_height_layer) == (
        mb.raster_drivable_area_layer, mb.raster_roi_layer, mb.raster_ground_height_layer)


def _assert_equal_to_av2(scenario_dir: Path) -> None:
    parquet, map_path = find_scenario_files(scenario_dir)
    scene = load_scene(scenario_dir)
    _assert_same_scenario(scene.scenario, load_argoverse_scenario_parquet(parquet))
    _assert_same_map(scene.static_map, ArgoverseStaticMap.from_json(map_path))
    assert scene.map_json == json.loads(map_path.read_text())


def test_equal_to_av2_on_the_real_scenario(real_scenario_dir: Path) -> None:
    _assert_equal_to_av2(real_scenario_dir)


def test_equal_to_av2_on_synthetic_scenarios(synthetic_root: Path) -> None:
    for d in sorted((synthetic_root / "test").iterdir())[:4]:
        _assert_equal_to_av2(d)


def test_static_map_equal_to_av2_on_the_dummy_map(dummy_map_dir: Path) -> None:
    path = next(dummy_map_dir.glob("log_map_archive_*.json"))
    _assert_same_map(static_map_from_json(json.loads(path.read_text()), path), ArgoverseStaticMap.from_json(path))


def test_read_scenario_parquet_is_the_scene_loaders_decoder(real_scenario_dir: Path) -> None:
    _assert_same_scenario(
        read_scenario_parquet(find_scenario_files(real_scenario_dir)[0]), load_scene(real_scenario_dir).scenario
    )


def _av2_positions(track, steps: int) -> np.ndarray:  # noqa: ANN001 - av2 Track
    pos = np.full((steps, 2), np.nan)
    for state in track.object_states:
        if 0 <= state.timestep < steps:
            pos[state.timestep] = state.position
    return pos


def _assert_features_match_av2(scenario_dir: Path, config: FeatureConfig) -> None:
    """Focal history/future and every kept agent's history, against av2's loader's tracks."""
    parquet, _ = find_scenario_files(scenario_dir)
    scenario = load_argoverse_scenario_parquet(parquet)
    item = extract_features(scenario_dir, config)
    h, steps = config.num_history_steps, config.num_history_steps + config.num_future_steps
    tracks = {t.track_id: t for t in scenario.tracks}
    focal = _av2_positions(tracks[scenario.focal_track_id], steps)
    assert item["scenario_id"] == scenario.scenario_id and item["track_id"] == scenario.focal_track_id
    np.testing.assert_allclose(item["history"], focal[:h], rtol=1e-6)
    np.testing.assert_array_equal(item["future_valid"], ~np.isnan(focal[h:, 0]))
    np.testing.assert_allclose(item["future"][item["future_valid"]], focal[h:][item["future_valid"]], rtol=1e-6)
    np.testing.assert_allclose(item["origin"], focal[h - 1])
    # every kept agent row is some av2 track's history in the focal frame (focal first)
    local = {tid: to_local(np.nan_to_num(_av2_positions(t, steps)[:h]), item["origin"], item["rotation"].astype(float))
             for tid, t in tracks.items()}
    np.testing.assert_allclose(item["agent_positions"][0][item["agent_valid"][0]],
                               local[scenario.focal_track_id][item["agent_valid"][0]], atol=1e-3)
    for row, valid in zip(item["agent_positions"], item["agent_valid"], strict=True):
        assert any(np.allclose(row[valid], traj[valid], atol=1e-3) for traj in local.values())


def test_features_match_av2_on_the_real_scenario(real_scenario_dir: Path) -> None:
    _assert_features_match_av2(real_scenario_dir, FeatureConfig())


def test_features_match_av2_on_synthetic_scenarios(synthetic_root: Path) -> None:
    for d in sorted((synthetic_root / "train").iterdir())[:4]:
        _assert_features_match_av2(d, FeatureConfig(max_agents=8))


def test_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "s"
    bad.mkdir()
    (bad / "scenario_x.parquet").write_bytes(b"junk")
    with pytest.raises(SceneError, match="map"):
        load_scene(bad)  # no map file: named before the parquet is read
    (bad / "log_map_archive_x.json").write_text("{}")
    with pytest.raises(SceneError, match="not an AV2 scenario parquet"):
        load_scene(bad)


def test_gc_state_is_restored(tmp_path: Path, real_scenario_dir: Path) -> None:
    """Decoding pauses the cyclic GC; it is back on afterwards, also after a failure."""
    import gc

    assert gc.isenabled()
    load_scene(real_scenario_dir)
    assert gc.isenabled()
    bad = tmp_path / "s"
    bad.mkdir()
    (bad / "scenario_x.parquet").write_bytes(b"junk")
    (bad / "log_map_archive_x.json").write_text("{}")
    with pytest.raises(SceneError):
        load_scene(bad)
    assert gc.isenabled()
    gc.disable()
    try:
        load_scene(real_scenario_dir)
        assert not gc.isenabled()  # a caller's choice to keep it off is kept
    finally:
        gc.enable()
