"""PredictionCacheWriter: chunks + manifest, resume without recomputation, SIGKILL mid-run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
import yaml

from backbones.constant_velocity import ConstantVelocityForecaster
from tracs_plugins.cache import CacheError, iter_chunks, load_cache, read_manifest
from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.lightning import AV2DataModule, BackboneWrapper, PredictionCacheWriter

REPO = Path(__file__).resolve().parents[2]
HOOKS = {"focal_embedding": "focal_head_in", "scene_embedding": "scene_pool", "mode_logits": "mode_head"}


def _predict(root: Path, cache: Path, batch_size: int = 3, backbone: torch.nn.Module | None = None) -> pl.Trainer:
    dm = AV2DataModule(root, batch_size=batch_size, predict_split="val")
    wrapper = BackboneWrapper(backbone or ConstantVelocityForecaster(), hooks=HOOKS)
    trainer = pl.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False, accelerator="cpu",
                         devices=1, callbacks=[PredictionCacheWriter(cache)])
    trainer.predict(wrapper, datamodule=dm, return_predictions=False)
    return trainer


def test_cache_holds_every_scenario(synthetic_root: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _predict(synthetic_root, cache)
    cached = load_cache(cache)
    ids = AV2DataModule(synthetic_root).scenario_ids("val")
    assert sorted(cached.forecast.scenario_id) == ids
    assert cached.forecast.trajectories.shape == (8, 6, 60, 2)
    assert bool(cached.truth.valid.all())
    manifest = read_manifest(cache)
    assert manifest["backbone"] == "backbones.constant_velocity.ConstantVelocityForecaster"
    assert manifest["latent_dim"] == 6 and manifest["split"] == "val" and manifest["num_scenarios"] == 8
    assert manifest["complete"] is True and len(manifest["chunks"]) == 3  # ceil(8 / 3)


class _OthersForecaster(ConstantVelocityForecaster):
    """The constant-velocity backbone plus made-up other-agent predictions: batch of B -> B + 1 agents."""

    def forward(self, batch):  # noqa: ANN001, ANN201
        out = super().forward(batch)
        b = out["trajectories"].shape[0]
        a = b + 1
        steps = torch.arange(1, self.num_future_steps + 1, dtype=torch.float32)
        positions = torch.stack([steps, -steps], -1).expand(b, a, -1, -1) + torch.arange(a, dtype=torch.float32)[
            None, :, None, None]
        out["other_agents"] = OtherAgentsForecast(positions.clone(), torch.ones(b, a, dtype=torch.bool),
                                                  torch.zeros(b, a, dtype=torch.long))
        return out


def test_cache_keeps_the_backbones_other_agents(synthetic_root: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _predict(synthetic_root, cache, batch_size=3, backbone=_OthersForecaster())
    cached = load_cache(cache)
    oa = cached.forecast.other_agents
    assert oa is not None and tuple(oa.positions.shape) == (8, 4, 60, 2)  # batches of 3, 3, 2: A = 4, 4, 3
    assert oa.valid[:6].all() and oa.valid[6:, :3].all() and not oa.valid[6:, 3].any()
    assert (oa.agent_class[6:, 3] == -1).all() and (oa.positions[6:, 3] == 0).all()
    assert torch.equal(oa.positions[0, 2, :2], torch.tensor([[3.0, 1.0], [4.0, 0.0]]))
    # another backbone (without other agents) resuming into this folder is refused before it mixes chunks
    (cache / "chunk_00001.pt").unlink()
    with pytest.raises(CacheError, match="other settings"):
        _predict(synthetic_root, cache, batch_size=3)


def test_resume_skips_finished_chunks(synthetic_root: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _predict(synthetic_root, cache)
    stats = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in cache.glob("chunk_*.pt")}
    (cache / "chunk_00001.pt").unlink()
    calls: list[list[str]] = []
    backbone = ConstantVelocityForecaster()
    backbone.register_forward_pre_hook(lambda m, args: calls.append(list(args[0]["scenario_id"])))
    _predict(synthetic_root, cache, backbone=backbone)
    ids = AV2DataModule(synthetic_root).scenario_ids("val")
    assert calls == [ids[3:6]]  # only chunk 1 was loaded and recomputed
    for name, stat in stats.items():
        if name != "chunk_00001.pt":
            assert (cache / name).stat().st_ino == stat[0] and (cache / name).stat().st_mtime_ns == stat[1]
    assert len(load_cache(cache)) == 8


def test_resume_with_other_settings_is_refused(synthetic_root: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _predict(synthetic_root, cache, batch_size=3)
    with pytest.raises(CacheError, match="batch_size: cache 3 vs run 4"):
        _predict(synthetic_root, cache, batch_size=4)


def test_sigkill_half_way_then_resume(synthetic_root: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    calls = tmp_path / "calls.txt"
    config = {
        "trainer": {"accelerator": "cpu", "devices": 1, "enable_progress_bar": False,
                    "callbacks": [{"class_path": "tracs_plugins.lightning.PredictionCacheWriter",
                                   "init_args": {"cache_dir": str(cache)}}]},
        "model": {"backbone": {"class_path": "slow_backbone.SlowForecaster",
                               "init_args": {"delay": 0.6, "calls_file": str(calls)}},
                  "hooks": HOOKS},
        "data": {"root": str(synthetic_root), "batch_size": 1, "predict_split": "val"},
        "tracking": {"save_dir": str(tmp_path / "runs"), "wandb": False},
    }
    cfg = tmp_path / "predict.yaml"
    cfg.write_text(yaml.safe_dump(config))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(Path(__file__).parent)]),
           "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "tracs_plugins.cli", "predict", "--config", str(cfg)]
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    while len(list(cache.glob("chunk_*.pt"))) < 3:
        assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
        assert time.monotonic() < deadline, "predict did not start writing chunks"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in cache.glob("chunk_*.pt")}
    assert 3 <= len(first) < 8, "the run must be killed half-way"
    finished_first: set[str] = set()
    for _, chunk in iter_chunks(cache):  # every chunk on disk is complete and readable
        assert len(chunk["scenario_id"]) == 1
        finished_first |= set(chunk["scenario_id"])
    calls.unlink()

    done = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    recomputed = calls.read_text().split()
    cached_ids = {c["scenario_id"][0] for _, c in iter_chunks(cache)}
    assert not finished_first & set(recomputed), "finished chunks were recomputed"
    assert len(recomputed) == 8 - len(first)
    for name, stat in first.items():
        assert (cache / name).stat().st_ino == stat[0] and (cache / name).stat().st_mtime_ns == stat[1]
    assert len(cached_ids) == 8 and not list(cache.glob(".chunk_*"))
    assert read_manifest(cache)["complete"] is True


def test_ddp_predict_matches_one_process(synthetic_root: Path, tmp_path: Path) -> None:
    single = tmp_path / "single"
    _predict(synthetic_root, single)
    ddp = tmp_path / "ddp"
    script = Path(__file__).with_name("ddp_predict_run.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(script), str(synthetic_root), str(ddp)], env=env, cwd=tmp_path,
                          capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    a, b = load_cache(single), load_cache(ddp)
    assert a.forecast.scenario_id == b.forecast.scenario_id  # chunks interleave ranks back into split order
    torch.testing.assert_close(a.forecast.trajectories, b.forecast.trajectories)
    manifest = read_manifest(ddp)
    assert manifest["complete"] is True and manifest["num_chunks"] == 3
