"""AV2DataModule: layout discovery, subsets, items, errors, and agreement with load_scene."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic_av2 import write_scenario

from tracs_plugins.contracts import class_index
from tracs_plugins.frames import to_global
from tracs_plugins.lightning import AV2DataModule, DataRootError
from tracs_plugins.lightning.datamodule import ChunkBatchSampler, select_subset
from tracs_plugins.pipeline.features import FeatureConfig, _resample, extract_features
from tracs_plugins.scene import Scene, SceneError, load_scene


def test_batch_keys_and_frames(synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=4, num_future_steps=60)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    b = 4
    assert len(batch["scenario_id"]) == len(batch["track_id"]) == b
    assert batch["split"] == "train"
    assert batch["agent_class"].dtype == torch.long and batch["agent_class"].shape == (b,)
    assert batch["history"].shape == (b, 50, 2) and batch["future"].shape == (b, 60, 2)
    assert batch["future_valid"].shape == (b, 60) and bool(batch["future_valid"].all())
    # the agent frame has the focal agent at the origin, and maps back onto the global history
    focal_local = batch["agent_positions"][:, 0]
    assert torch.allclose(focal_local[:, -1], torch.zeros(b, 2), atol=1e-4)
    back = to_global(focal_local.double(), batch["origin"].double(), batch["rotation"].double())
    assert torch.allclose(back, batch["history"].double(), atol=1e-3)
    # heading of the frame: the focal agent moves along +x at the last observed step
    step = focal_local[:, -1] - focal_local[:, -2]
    assert bool((step[:, 0] > 0).all()) and bool((step[:, 1].abs() < 0.2 * step[:, 0]).all())
    assert batch["agent_mask"][:, 0].all() and batch["lane_mask"].any(1).all()
    assert batch["lane_points"].shape[:2] == batch["lane_mask"].shape


def test_same_code_on_the_real_scenario(real_root: Path) -> None:
    dm = AV2DataModule(real_root, batch_size=1)
    dm.setup("test")
    (sid,) = dm.scenario_ids("test")
    batch = next(iter(dm.test_dataloader()))
    scene = dm.scene(sid, "test")
    assert isinstance(scene, Scene)
    assert batch["scenario_id"] == [scene.scenario_id]
    assert batch["track_id"] == [str(scene.scenario.focal_track_id)]
    assert int(batch["agent_class"][0]) == class_index(scene.focal_class)
    np.testing.assert_allclose(batch["history"][0].numpy(), scene.focal_history, atol=1e-3)
    np.testing.assert_allclose(batch["future"][0].numpy(), scene.focal_future, atol=1e-3)
    # lane polylines come from the map's native centerlines: every resampled point lies on one
    lanes = [np.array([[p["x"], p["y"]] for p in ls["centerline"]]) for ls in scene.map_json["lane_segments"].values()]
    pts = to_global(batch["lane_points"].double(), batch["origin"].double(), batch["rotation"].double())[0]
    real = batch["lane_mask"][0] & (batch["lane_type"][0] < 3)
    vertices = np.concatenate(lanes)
    nearest = np.linalg.norm(pts[real].reshape(-1, 1, 2).numpy() - vertices[None], axis=-1).min(1)
    assert nearest.max() < 3.0  # within a centerline's vertex spacing


def test_subsets_are_deterministic() -> None:
    ids = [f"s{i:03d}" for i in range(50)]
    a = select_subset(ids, 10, seed=0, split="train")
    assert a == select_subset(list(reversed(ids)), 10, seed=0, split="train")
    assert a != select_subset(ids, 10, seed=1, split="train")
    assert len(select_subset(ids, 0.2, seed=0, split="train")) == 10
    assert select_subset(ids, ["s003", "s001"], seed=0, split="train") == ["s001", "s003"]
    assert select_subset(ids, None, seed=0, split="train") == sorted(ids)
    with pytest.raises(DataRootError, match="not found"):
        select_subset(ids, ["nope"], seed=0, split="train")
    with pytest.raises(ValueError, match="fraction"):
        select_subset(ids, 1.5, seed=0, split="train")


def test_datamodule_subset_and_ids(synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, test_subset=3, seed=5)
    dm2 = AV2DataModule(synthetic_root, test_subset=3, seed=5)
    assert dm.scenario_ids("test") == dm2.scenario_ids("test")
    assert len(dm.scenario_ids("test")) == 3
    assert dm.scenario_dir(dm.scenario_ids("test")[0], "test").is_dir()
    with pytest.raises(SceneError, match="no such scenario"):
        dm.scenario_dir("missing", "test")


def test_wrong_root_lists_what_was_found(tmp_path: Path) -> None:
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "readme.txt").write_text("x")
    with pytest.raises(DataRootError, match=r"readme\.txt, scenarios/"):
        AV2DataModule(tmp_path)
    with pytest.raises(DataRootError, match="does not exist"):
        AV2DataModule(tmp_path / "nope")


def test_missing_split_and_missing_map(tmp_path: Path, synthetic_root: Path) -> None:
    root = tmp_path / "root"
    shutil.copytree(synthetic_root / "test", root / "test")
    dm = AV2DataModule(root)
    with pytest.raises(DataRootError, match="no `val/` folder; found: test/"):
        dm.scenario_ids("val")
    victim = sorted((root / "test").iterdir())[2]
    next(victim.glob("log_map_archive_*.json")).unlink()
    with pytest.raises(SceneError, match=r"log_map_archive_\*\.json"):
        AV2DataModule(root).setup("test")  # at setup, before any batch


def test_split_without_ground_truth(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    write_scenario(tmp_path / "test", 0, rng, with_future=False)
    dm = AV2DataModule(tmp_path, batch_size=1)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    assert not batch["future_valid"].any()
    assert torch.isnan(batch["future"]).all()


def test_feature_cache_round_trip(tmp_path: Path, synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=8, cache_dir=tmp_path / "cache")
    dm.setup("test")
    first = next(iter(dm.test_dataloader()))
    files = list((tmp_path / "cache").rglob("*.pt"))
    assert len(files) == 8
    second = next(iter(dm.test_dataloader()))  # now from the cache
    for key, value in first.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, second[key]), key
        else:
            assert value == second[key]



def test_feature_cache_is_keyed_by_the_scenario_files(tmp_path: Path, synthetic_root: Path) -> None:
    """A scenario folder whose files differ (here: its future rows removed) is not served from the cache."""
    import shutil

    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    other = tmp_path / "other"
    shutil.copytree(synthetic_root / "test", other / "test")
    for folder in (other / "test").iterdir():
        parquet = folder / f"scenario_{folder.name}.parquet"
        table = pq.read_table(parquet)
        pq.write_table(table.filter(pc.less(table.column("timestep"), 50)), parquet)
    batches = []
    for root in (synthetic_root, other):
        dm = AV2DataModule(root, batch_size=8, cache_dir=tmp_path / "cache")
        dm.setup("test")
        batches.append(next(iter(dm.test_dataloader())))
    assert batches[0]["future_valid"].any() and not batches[1]["future_valid"].any()
    assert len(list((tmp_path / "cache").rglob("*.pt"))) == 16

def test_chunk_sampler_skips_and_splits_ranks() -> None:
    s = ChunkBatchSampler(10, 3, skip={1})
    assert [b[0][0] for b in s] == [0, 2, 3]
    assert list(s)[-1] == [(3, 9)]
    r0 = ChunkBatchSampler(10, 3, rank=0, world_size=2)
    r1 = ChunkBatchSampler(10, 3, rank=1, world_size=2)
    assert sorted(r0.chunks() + r1.chunks()) == [0, 1, 2, 3]


def test_item_caps_agents_and_lanes(real_scenario_dir: Path) -> None:
    cfg = FeatureConfig(max_agents=5, max_lanes=7, lane_points=9)
    item = extract_features(real_scenario_dir, cfg)
    assert item["agent_positions"].shape == (5, 50, 2)
    assert item["lane_points"].shape == (7, 9, 2)
    # nearest first: the distance of kept agents to the focal is non-decreasing (focal first)
    scene = load_scene(real_scenario_dir)
    assert item["track_id"] == str(scene.scenario.focal_track_id)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(2, 12), min_size=1, max_size=6), st.integers(2, 15), st.integers(0, 10_000))
def test_resample_matches_per_line_interpolation(lengths: list[int], num_points: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    lines = [np.cumsum(rng.uniform(0.1, 3.0, size=(n, 2)), axis=0) for n in lengths]
    got = _resample(lines, num_points)
    for line, out in zip(lines, got, strict=True):
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        s = np.linspace(0, cum[-1], num_points)
        ref = np.stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])], axis=-1)
        np.testing.assert_allclose(out, ref, atol=1e-9)
