"""Generated folders: av2 loads and renders them; files are deterministic and resumable."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sim_helpers import tiny_config

from tracs_plugins.sim import generate_dataset
from tracs_plugins.sim.dataset import MANIFEST_NAME
from tracs_plugins.vocabulary import AGENT_CLASSES


def _manifest(root: Path) -> dict:
    return json.loads((root / MANIFEST_NAME).read_text())


def _folders(root: Path) -> list[Path]:
    return sorted(p for split in ("train", "val", "test") for p in (root / split).iterdir())


def test_every_folder_loads_with_av2(sim_root: Path) -> None:
    from av2.datasets.motion_forecasting.data_schema import TrackCategory
    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
    from av2.map.map_api import ArgoverseStaticMap

    from tracs_plugins.scene import load_scene

    manifest = _manifest(sim_root)
    folders = _folders(sim_root)
    assert len(folders) == manifest["num_scenarios"] == 20
    for folder in folders:
        sid = folder.name
        entry = manifest["scenarios"][sid]
        assert folder.parent.name == entry["split"]
        scenario = load_argoverse_scenario_parquet(folder / f"scenario_{sid}.parquet")
        static = ArgoverseStaticMap.from_json(folder / f"log_map_archive_{sid}.json")
        assert scenario.scenario_id == sid and len(scenario.timestamps_ns) == 110
        assert np.allclose(np.diff(scenario.timestamps_ns), 1e8)
        focal = [t for t in scenario.tracks if t.category == TrackCategory.FOCAL_TRACK]
        assert [t.track_id for t in focal] == [scenario.focal_track_id == entry["focal_track_id"] and entry["focal_track_id"]]
        assert focal[0].object_type.value == entry["focal_class"]
        assert [s.timestep for s in focal[0].object_states] == list(range(110))
        for track in scenario.tracks:
            steps = [s.timestep for s in track.object_states]
            assert steps == sorted(set(steps)) and 0 <= steps[0] and steps[-1] < 110
            assert all(s.observed == (s.timestep < 50) for s in track.object_states)
            if track.category == TrackCategory.SCORED_TRACK:
                assert len(steps) == 110
        assert len({t.track_id for t in scenario.tracks}) == len(scenario.tracks)
        assert len(static.vector_lane_segments) > 0 and len(static.vector_drivable_areas) > 0
        scene = load_scene(folder)
        assert scene.focal_class == entry["focal_class"] and scene.num_future_steps == 60
        # the focal agent lies inside the cropped map
        xy = scene.focal_positions
        lane_xy = np.concatenate([ls.polygon_boundary[:, :2] for ls in static.vector_lane_segments.values()])
        assert lane_xy[:, 0].min() <= xy[:, 0].min() and xy[:, 0].max() <= lane_xy[:, 0].max()


def test_av2_visualisation_renders(sim_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import av2.datasets.motion_forecasting.viz.scenario_visualization as av2viz

    from tracs_plugins.sim.viz import render_frame, render_video

    monkeypatch.setattr(av2viz, "_OBS_DURATION_TIMESTEPS", 2)  # av2 renders 110 frames; 3 suffice here
    monkeypatch.setattr(av2viz, "_PRED_DURATION_TIMESTEPS", 1)
    manifest = _manifest(sim_root)
    folders = {manifest["scenarios"][f.name]["focal_class"]: f for f in _folders(sim_root)}
    video = render_video(next(iter(folders.values())), tmp_path / "scene.mp4")
    assert video.is_file() and video.stat().st_size > 1000
    for cls, folder in folders.items():
        png = render_frame(folder, tmp_path / f"{cls}.png")
        assert png.stat().st_size > 5000


def test_manifest_counts(sim_root: Path) -> None:
    m = _manifest(sim_root)
    assert m["splits"] == {"train": 12, "val": 4, "test": 4}
    assert {e["kind"] for e in m["episodes"]} == {"grid", "spider", "rand"}
    for split, n in m["splits"].items():
        assert sum(m["focal_class_counts"][split].values()) == n
        assert len(list((sim_root / split).iterdir())) == n
    per_episode: dict[int, dict[str, int]] = {}
    for s in m["scenarios"].values():
        counts = per_episode.setdefault(s["episode"], dict.fromkeys(AGENT_CLASSES, 0))
        counts[s["focal_class"]] += 1
    for counts in per_episode.values():  # uniform focal mix: every episode balanced to within one
        assert max(counts.values()) - min(counts.values()) <= 1, counts
    assert sum(m["track_counts_by_type"].values()) == sum(sum(s["tracks_by_type"].values()) for s in m["scenarios"].values())
    injected = {}
    for s in m["scenarios"].values():
        for v in s["injected"].values():
            injected[v] = injected.get(v, 0) + 1
    assert injected == m["violations"]["tracks_injected"]


def _read_all(root: Path) -> dict[str, tuple[pd.DataFrame, str]]:
    out = {}
    for folder in _folders(root):
        sid = folder.name
        out[sid] = (pd.read_parquet(folder / f"scenario_{sid}.parquet"),
                    (folder / f"log_map_archive_{sid}.json").read_text())
    return out


def test_deterministic_across_runs_and_workers(sim_root: Path, tmp_path: Path) -> None:
    again = generate_dataset(tiny_config(tmp_path / "again", workers=2), progress=False)
    a, b = _read_all(sim_root), _read_all(again)
    assert a.keys() == b.keys()
    for sid in a:
        pd.testing.assert_frame_equal(a[sid][0], b[sid][0])
        assert a[sid][1] == b[sid][1]
    ma, mb = _manifest(sim_root), _manifest(again)
    ma["config"].pop("root"), mb["config"].pop("root"), ma["config"].pop("workers"), mb["config"].pop("workers")
    assert ma == mb and len(ma["data_digest"]) == 64  # the same bytes: the same digest


def test_the_data_digest_is_the_scenarios_bytes(sim_root: Path, tmp_path: Path) -> None:
    import shutil

    from tracs_plugins.sim.dataset import data_digest

    manifest = _manifest(sim_root)
    splits = {sid: s["split"] for sid, s in manifest["scenarios"].items()}
    assert data_digest(sim_root, splits) == manifest["data_digest"]
    copy = tmp_path / "copy"
    shutil.copytree(sim_root, copy)
    assert data_digest(copy, splits) == manifest["data_digest"]  # where the data lie does not count
    sid, split = sorted(splits.items())[0]
    parquet = copy / split / sid / f"scenario_{sid}.parquet"
    data = bytearray(parquet.read_bytes())
    data[len(data) // 2] ^= 1
    parquet.write_bytes(bytes(data))
    assert data_digest(copy, splits) != manifest["data_digest"]  # one bit of one scenario
    assert data_digest(copy, dict(sorted(splits.items())[1:])) != manifest["data_digest"]  # one scenario fewer


def test_resume_skips_finished_work_and_restores_missing(sim_root: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import tracs_plugins.sim.dataset as dataset

    root = tmp_path / "copy"
    shutil.copytree(sim_root, root)
    before = _read_all(root)

    def boom(*args, **kwargs):
        raise AssertionError("a finished episode was simulated again")

    monkeypatch.setattr(dataset, "run_episode", boom)
    generate_dataset(tiny_config(root), progress=False)  # every episode has its record: nothing reruns
    monkeypatch.undo()
    victims = _folders(root)[:2]
    shutil.rmtree(victims[0])  # a deleted folder: its episode reruns although its record exists
    episode = _manifest(root)["scenarios"][victims[1].name]["episode"]
    (root / ".sim" / "episodes" / f"episode_{episode:05d}.json").unlink()  # an interrupted episode
    generate_dataset(tiny_config(root), progress=False)
    after = _read_all(root)
    assert after.keys() == before.keys()
    for victim in victims:
        pd.testing.assert_frame_equal(before[victim.name][0], after[victim.name][0])
        assert before[victim.name][1] == after[victim.name][1]


def test_other_config_in_same_root_is_refused(sim_root: Path, tmp_path: Path) -> None:
    from tracs_plugins.sim import SimError

    root = tmp_path / "copy2"
    shutil.copytree(sim_root, root)
    with pytest.raises(SimError, match="another config"):
        generate_dataset(tiny_config(root, seed=8), progress=False)


def test_fast_writer_matches_av2_serializer(episode, tmp_path: Path) -> None:
    from tracs_plugins.sim.mapconv import AV2Map
    from tracs_plugins.sim.scenario import build_scenario, scenario_table, write_scenario
    from tracs_plugins.sim.windows import candidate_windows, choose_ego, select_windows, track_categories

    cfg = episode.cfg.window
    cands = candidate_windows(episode.traj, episode.agent_class, cfg, 200)
    av2_map = AV2Map(episode.net)
    for window in select_windows(cands, 3, cfg, np.random.default_rng(0)):
        kept, cats = track_categories(episode.traj, window, cfg)
        ids = np.array([str(episode.traj.agent_ids[a]) for a in kept], dtype=object)
        ego = choose_ego(episode.traj, window, kept, episode.agent_class, cfg)
        ids[ego], cats[ego] = "AV", 1
        args = (episode.traj, window, kept, cats, episode.agent_class, cfg, "sid", "sumo", ids)
        write_scenario(tmp_path / "fast", "sid", scenario_table(*args), av2_map, (0, 0, 1, 1))
        write_scenario(tmp_path / "av2", "sid", build_scenario(*args), av2_map, (0, 0, 1, 1))
        fast = pd.read_parquet(tmp_path / "fast" / "scenario_sid.parquet")
        ref = pd.read_parquet(tmp_path / "av2" / "scenario_sid.parquet")
        pd.testing.assert_frame_equal(fast, ref, check_exact=True)
        assert (fast["track_id"] == "AV").any()
        import pyarrow.parquet as pq

        assert pq.read_schema(tmp_path / "fast" / "scenario_sid.parquet").remove_metadata() == pq.read_schema(
            tmp_path / "av2" / "scenario_sid.parquet").remove_metadata()


def test_user_network_file(tmp_path: Path) -> None:
    from tracs_plugins.scene import load_scene
    from tracs_plugins.sim.config import NetworkConfig
    from tracs_plugins.sim.network import build_network

    net = build_network(NetworkConfig(), "spider", 5, tmp_path / "net", midblock=True)  # mid-block nodes kept
    cfg = tiny_config(tmp_path / "out", num_scenarios=3, scenarios_per_episode=3, splits={"train": 1},
                      network={"net_file": str(net)})
    root = generate_dataset(cfg, progress=False)
    m = _manifest(root)
    assert m["num_scenarios"] == 3 and {s["network"] for s in m["scenarios"].values()} == {"user"}
    for folder in (root / "train").iterdir():
        assert load_scene(folder).num_steps == 110


def test_every_scenario_has_an_ego_track_as_av2_does(sim_root: Path) -> None:
    """AV2 scenarios hold the recording vehicle as track ``AV`` (unscored, a vehicle, seen now)."""
    seen = 0
    for parquet in sorted(sim_root.glob("*/*/scenario_*.parquet")):
        df = pd.read_parquet(parquet)
        ego = df[df["track_id"] == "AV"]
        if ego.empty:  # only where the window holds no other vehicle observed at the last history step
            now = df[(df["timestep"] == 49) & (df["object_type"] == "vehicle") & (df["object_category"] != 3)]
            assert now.empty, parquet
            continue
        seen += 1
        assert set(ego["object_type"]) == {"vehicle"} and set(ego["object_category"]) == {1}
        assert 49 in set(ego["timestep"]) and ego["track_id"].iloc[0] != df["focal_track_id"].iloc[0]
        # the most-observed such vehicle: no other non-focal vehicle seen at step 49 has more steps
        steps = df[(df["object_type"] == "vehicle") & (df["object_category"] != 3)].groupby("track_id").size()
        now_ids = set(df[(df["timestep"] == 49)]["track_id"])
        assert steps["AV"] == max(n for t, n in steps.items() if t in now_ids)
    assert seen > 0
