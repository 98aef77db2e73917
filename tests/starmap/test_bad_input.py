"""Bad input gives a clear error or the documented default, never a crash inside numpy/shapely."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.scene import Scene, SceneError
from tracs_plugins.sources import Normal
from tracs_plugins.starmap import SceneFeatures, StarMap, StarMapConfig, StarMapError
from tracs_plugins.starmap import cli as starmap_cli
from tracs_plugins.vocabulary import FEATURE_TYPES, MAP_FEATURES, RELATIONS, atom_key

ALL_RELATIONS = [atom_key(r, f) for r in RELATIONS for f in FEATURE_TYPES]
SMALL = StarMapConfig(num_samples=4)


def _copy_scene(scene: Scene, **changes) -> Scene:
    return dataclasses.replace(scene, _cache={}, **changes)


def test_scenario_without_focal_track(real_scene) -> None:
    scenario = dataclasses.replace(
        real_scene.scenario,
        tracks=[t for t in real_scene.scenario.tracks if t.track_id != real_scene.scenario.focal_track_id],
    )
    scene = _copy_scene(real_scene, scenario=scenario)
    scene.__dict__.pop("focal_track", None)
    scene.__dict__.pop("focal_positions", None)
    with pytest.raises(SceneError, match="focal track"):
        StarMap(SMALL).features(scene)


def test_map_without_lanes_crossings_or_drivable_areas(real_scene) -> None:
    empty = dataclasses.replace(
        real_scene.static_map,
        vector_lane_segments={},
        vector_pedestrian_crossings={},
        vector_drivable_areas={},
    )
    scene = _copy_scene(
        real_scene,
        static_map=empty,
        map_json={"lane_segments": {}, "drivable_areas": {}, "pedestrian_crossings": {}},
    )
    smap = StarMap(SMALL)
    feats = smap.features(scene)
    assert not any(feats.map_features[f].present for f in MAP_FEATURES)
    assert feats.focal_lane_id is None
    traj = real_scene.focal_future[None, :10]
    values = smap.sources(feats, traj, [atom_key(r, f) for r in RELATIONS for f in MAP_FEATURES])
    for key, v in values.items():
        if isinstance(v, Normal):
            np.testing.assert_allclose(v.mean, SMALL.absent_distance)
            np.testing.assert_allclose(v.std, 0.0)
        else:
            np.testing.assert_allclose(v, 0.0, err_msg=key)


def test_map_without_native_centerlines_uses_midlines(real_scene, dummy_map_dir: Path) -> None:
    """The av2 dummy map has no `centerline` fields: centerlines come from the lane boundaries."""
    import json

    from av2.map.map_api import ArgoverseStaticMap

    map_path = next(dummy_map_dir.glob("log_map_archive_*.json"))
    static_map = ArgoverseStaticMap.from_json(map_path)
    map_json = json.loads(map_path.read_text())
    scene = _copy_scene(real_scene, static_map=static_map, map_json=map_json)
    feats = StarMap(SMALL).features(scene)
    assert feats.map_features["vehicle_lane_centerline"].present
    values = StarMap(SMALL).sources(feats, real_scene.focal_future[None, :5], ALL_RELATIONS)
    for v in values.values():
        arr = v.mean if isinstance(v, Normal) else v
        assert np.all(np.isfinite(arr))


def test_nan_trajectory_is_a_clear_error(real_scene) -> None:
    traj = np.repeat(real_scene.focal_future[None], 2, axis=0)
    traj[1, 7, 0] = np.nan
    with pytest.raises(StarMapError, match=r"k=1, step t=7"):
        StarMap(SMALL).sources(real_scene, traj, ["over(drivable_area)"])


def test_nan_history_falls_back_to_extrapolation(real_scene) -> None:
    traj = real_scene.focal_future[None, :10]
    values = StarMap(SMALL).sources(
        real_scene, traj, ["speed", "yaw_rate", "approaches(vehicle)"], history=np.full((50, 2), np.nan)
    )
    assert all(np.all(np.isfinite(v)) for v in values.values())


@pytest.mark.parametrize(
    "traj, match",
    [(np.zeros((6, 60)), r"\[K, T, 2\]"), (np.zeros((6, 0, 2)), r"\[K, T, 2\]")],
)
def test_bad_shapes(real_scene, traj, match) -> None:
    with pytest.raises(StarMapError, match=match):
        StarMap(SMALL).sources(real_scene, traj, ["speed"])


def test_unknown_atom_and_wrong_kind(real_scene) -> None:
    traj = real_scene.focal_future[None, :5]
    with pytest.raises(StarMapError, match="not a StaR Map vocabulary atom"):
        StarMap(SMALL).sources(real_scene, traj, ["over(bikelane)"])
    with pytest.raises(StarMapError, match="requested as Probability"):
        StarMap(SMALL).sources(real_scene, traj, {"distance(crossing)": "Probability"})


def test_not_a_scene() -> None:
    with pytest.raises(StarMapError, match="Expected a tracs Scene"):
        SceneFeatures.from_scene("not a scene")


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="placement_std"):
        StarMapConfig(placement_std={"bikelane": 0.1})
    with pytest.raises(ValueError, match="mixed_marks"):
        StarMapConfig(mixed_marks="sometimes")
    with pytest.raises(ValueError, match="num_samples"):
        StarMapConfig(num_samples=0)


def test_cli_reports_non_av2_folder(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "not_av2"
    folder.mkdir()
    (folder / "scenario_x.parquet").write_text("this is not parquet")
    (folder / "log_map_archive_x.json").write_text("{}")
    assert (
        starmap_cli.main(
            [
                "show",
                str(folder),
                "--relation",
                "over",
                "--feature",
                "bike_lane",
                "-o",
                str(tmp_path / "o.png"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "not an AV2 scenario parquet" in err and not (tmp_path / "o.png").exists()


def test_cli_reports_scenario_without_focal_track(
    real_scene, real_scenario_dir: Path, tmp_path: Path, capsys
) -> None:
    from av2.datasets.motion_forecasting.scenario_serialization import serialize_argoverse_scenario_parquet

    folder = tmp_path / real_scenario_dir.name
    folder.mkdir()
    scenario = dataclasses.replace(
        real_scene.scenario,
        tracks=[t for t in real_scene.scenario.tracks if t.track_id != real_scene.scenario.focal_track_id],
    )
    serialize_argoverse_scenario_parquet(folder / f"scenario_{scenario.scenario_id}.parquet", scenario)
    map_file = next(real_scenario_dir.glob("log_map_archive_*.json"))
    shutil.copy(map_file, folder / map_file.name)  # a temporary copy for this test only
    code = starmap_cli.main(
        ["show", str(folder), "--relation", "over", "--feature", "bike_lane", "-o", str(tmp_path / "o.png")]
    )
    assert code == 2
    assert "focal track" in capsys.readouterr().err
