"""BackboneWrapper: Forecast contract, hooks equal direct calls, freezing, checkpoints, errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from torch import nn

from backbones.constant_velocity import ConstantVelocityForecaster
from backbones.reference import HOOKS, ReferenceForecaster
from tracs_plugins.adapters import BackboneAdapter, BackboneCheckpointError, HookPathError
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.frames import to_global
from tracs_plugins.lightning import AV2DataModule, BackboneWrapper


def _trainer(**kw: Any) -> pl.Trainer:
    return pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                      enable_model_summary=False, accelerator="cpu", devices=1, **kw)


def _small_reference() -> ReferenceForecaster:
    return ReferenceForecaster(hidden_dim=32, num_heads=2)


@pytest.fixture(scope="module")
def dm(synthetic_root: Path) -> AV2DataModule:
    return AV2DataModule(synthetic_root, batch_size=4, train_subset=8, val_subset=4, test_subset=8)


class Collect(pl.Callback):
    """Keep every test/predict output, and whether the backbone was in eval mode then."""

    def __init__(self) -> None:
        self.outputs: list[dict] = []
        self.training_flags: list[bool] = []

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self.outputs.append(outputs)
        self.training_flags.append(any(m.training for m in pl_module.backbone.modules()))

    def on_predict_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self.on_test_batch_end(trainer, pl_module, outputs, batch, batch_idx, dataloader_idx)


def test_test_step_returns_the_forecast_contract(dm: AV2DataModule) -> None:
    wrapper = BackboneWrapper(ConstantVelocityForecaster(), hooks={"focal_embedding": "focal_head_in",
                                                                   "scene_embedding": "scene_pool"})
    cb = Collect()
    results = _trainer(callbacks=[cb]).test(wrapper, datamodule=dm, verbose=False)
    assert "test/bMinFDE6/overall" in results[0] and "test/minADE6/balanced" in results[0]
    out = cb.outputs[0]
    forecast, truth, batch = out["forecast"], out["truth"], out["batch"]
    assert isinstance(forecast, Forecast) and isinstance(truth, GroundTruth)
    assert forecast.scenario_id == batch["scenario_id"]
    torch.testing.assert_close(forecast.probabilities.sum(-1), torch.ones(4))
    # trajectories are global: the same as mapping the backbone's agent-frame output, in float64
    # (city coordinates have ~1e-3 m float32 steps)
    local = ConstantVelocityForecaster()(batch)["trajectories"]
    assert forecast.trajectories.dtype == torch.float64 and truth.positions.dtype == torch.float64
    torch.testing.assert_close(forecast.trajectories,
                               to_global(local.double(), batch["origin"].double(), batch["rotation"].double()))
    torch.testing.assert_close(truth.positions, batch["future"].double())
    assert len(cb.outputs) == 2  # 8 scenarios, batch 4


def test_hook_outputs_equal_direct_calls(dm: AV2DataModule) -> None:
    backbone = _small_reference()
    wrapper = BackboneWrapper(backbone, hooks=HOOKS, allow_random_weights=True)
    inputs: dict[str, tuple] = {}
    for name, path in HOOKS.items():  # record what each hooked module receives (test-side hooks)
        backbone.get_submodule(path).register_forward_pre_hook(
            lambda m, args, name=name: inputs.__setitem__(name, args))
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    with torch.no_grad():
        forecast, _, _ = wrapper.forecast(batch)
        direct = {name: backbone.get_submodule(path)(*inputs[name]) for name, path in HOOKS.items()}
    torch.testing.assert_close(forecast.focal_embedding, direct["focal_embedding"])
    torch.testing.assert_close(forecast.scene_embedding, direct["scene_embedding"])
    torch.testing.assert_close(forecast.probabilities, torch.softmax(direct["mode_logits"], -1))
    # the scene latent is the mean over the scene's agents
    assert forecast.scene_embedding.shape == (4, 32) and forecast.focal_embedding.shape == (4, 32)


def test_frozen_backbone_is_unchanged_and_gets_no_gradient(dm: AV2DataModule) -> None:
    backbone = _small_reference()
    before = {k: v.clone() for k, v in backbone.state_dict().items()}
    wrapper = BackboneWrapper(backbone, hooks=HOOKS, allow_random_weights=True)
    cb = Collect()
    trainer = _trainer(callbacks=[cb])
    trainer.test(wrapper, datamodule=dm, verbose=False)
    trainer.predict(wrapper, datamodule=dm)
    assert all(not p.requires_grad and p.grad is None for p in backbone.parameters())
    assert cb.training_flags and not any(cb.training_flags)
    for key, value in backbone.state_dict().items():
        assert torch.equal(value, before[key]), key
    out = cb.outputs[-1]["forecast"]
    assert not out.trajectories.requires_grad and not out.focal_embedding.requires_grad
    wrapper.train()  # Lightning toggles train(); the frozen backbone stays in eval
    assert not backbone.training
    with pytest.raises(RuntimeError, match="model.trainable: true"):
        _trainer(max_epochs=1).fit(wrapper, datamodule=dm)


def test_fit_trains_then_tests_frozen(dm: AV2DataModule, tmp_path: Path) -> None:
    backbone = _small_reference()
    before = {k: v.clone() for k, v in backbone.state_dict().items()}
    wrapper = BackboneWrapper(backbone, hooks=HOOKS, trainable=True)
    trainer = _trainer(max_epochs=1, limit_train_batches=2, default_root_dir=tmp_path)
    trainer.fit(wrapper, datamodule=dm)
    assert any(not torch.equal(v, before[k]) for k, v in backbone.state_dict().items())
    assert "val/bMinFDE6/overall" in trainer.callback_metrics and "val/minADE6/overall" in trainer.callback_metrics
    trainer.test(wrapper, datamodule=dm, verbose=False)
    assert not any(p.requires_grad for p in backbone.parameters())


def test_random_weights_are_refused_where_nothing_trained_them(dm: AV2DataModule, tmp_path: Path) -> None:
    from tracs_plugins.adapters import MissingWeightsError

    untrained = BackboneWrapper(_small_reference(), hooks=HOOKS)
    assert untrained.weights_source == "random initialisation"
    for run in (_trainer().test, _trainer().predict):
        with pytest.raises(MissingWeightsError, match="allow_random_weights"):
            run(untrained, datamodule=dm)
    # a backbone without parameters has nothing to train
    from backbones.constant_velocity import HOOKS as CV_HOOKS
    from backbones.constant_velocity import ConstantVelocityForecaster

    cv = BackboneWrapper(ConstantVelocityForecaster(), hooks=CV_HOOKS)
    assert cv.weights_source == "none needed (no parameters)"
    _trainer().test(cv, datamodule=dm, verbose=False)
    # weights from a checkpoint, or restored by Lightning's ckpt_path, are fine
    torch.save(untrained.backbone.state_dict(), tmp_path / "w.pt")
    loaded = BackboneWrapper(_small_reference(), hooks=HOOKS, checkpoint_path=str(tmp_path / "w.pt"))
    assert loaded.weights_source == str(tmp_path / "w.pt")
    _trainer().test(loaded, datamodule=dm, verbose=False)
    trainer = _trainer()
    trainer.strategy.connect(loaded)
    trainer.save_checkpoint(tmp_path / "full.ckpt")
    restored = BackboneWrapper(_small_reference(), hooks=HOOKS)
    _trainer().test(restored, datamodule=dm, ckpt_path=str(tmp_path / "full.ckpt"), verbose=False)
    assert restored.weights_source.startswith("restored by Lightning")


def test_unknown_hook_path_lists_close_names() -> None:
    with pytest.raises(HookPathError, match=r"'focal_head_inn'.*focal_head_in"):
        BackboneWrapper(_small_reference(), hooks={"focal_embedding": "focal_head_inn"})
    with pytest.raises(HookPathError, match="scene_pool"):
        BackboneWrapper(_small_reference(), hooks={"scene_embedding": "encoder.scene_pool"})
    with pytest.raises(ValueError, match="hook names"):
        BackboneWrapper(_small_reference(), hooks={"latent": "scene_pool"})


def test_checkpoint_round_trip_and_wrong_backbone(tmp_path: Path) -> None:
    trained = BackboneWrapper(_small_reference(), hooks=HOOKS, trainable=True)
    ckpt = tmp_path / "ref.ckpt"
    torch.save({"state_dict": trained.state_dict(), "hyper_parameters": dict(trained.hparams)}, ckpt)
    loaded = BackboneWrapper(_small_reference(), hooks=HOOKS, checkpoint_path=str(ckpt))
    for key, value in trained.backbone.state_dict().items():
        assert torch.equal(value, loaded.backbone.state_dict()[key])
    plain = tmp_path / "plain.pt"
    torch.save(trained.backbone.state_dict(), plain)
    BackboneWrapper(_small_reference(), hooks=HOOKS, checkpoint_path=str(plain))
    with pytest.raises(BackboneCheckpointError, match=r"shape mismatches.*written for backbones\.reference"):
        BackboneWrapper(ReferenceForecaster(hidden_dim=64, num_heads=2), hooks=HOOKS, checkpoint_path=str(ckpt))
    with pytest.raises(BackboneCheckpointError, match=r"unexpected keys"):
        BackboneWrapper(ConstantVelocityForecaster(), checkpoint_path=str(ckpt))
    with pytest.raises(BackboneCheckpointError, match="not found"):
        BackboneWrapper(ConstantVelocityForecaster(), checkpoint_path=str(tmp_path / "none.ckpt"))


class UpstreamModel(pl.LightningModule):
    """An upstream-style LightningModule: tuple output, per-agent embeddings, global frame."""

    def __init__(self, k: int = 3, t: int = 60) -> None:
        super().__init__()
        self.k, self.t = k, t
        self.encoder = nn.Linear(4, 8)
        self.decoder = nn.ModuleDict({"mode_head": nn.Linear(8, k)})

    def forward(self, agents: torch.Tensor, origin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        emb = self.encoder(agents)  # [B, A, 8] every agent
        logits = self.decoder["mode_head"](emb[:, 0])
        traj = origin[:, None, None, :] + torch.zeros(agents.shape[0], self.k, self.t, 2)
        return traj, logits


class UpstreamAdapter(BackboneAdapter):
    def run(self, backbone: nn.Module, batch: dict) -> dict:
        agents = torch.cat([batch["agent_positions"][:, :, -1], batch["agent_positions"][:, :, -2]], dim=-1)
        traj, logits = backbone(agents, batch["origin"].float())
        return {"trajectories": traj, "logits": logits}

    def select(self, name: str, value: torch.Tensor, batch: dict) -> torch.Tensor:
        if name == "focal_embedding":
            return value[:, 0]
        if name == "scene_embedding":
            m = batch["agent_mask"].float()[..., None]
            return (value * m).sum(1) / m.sum(1)
        return value


def test_upstream_lightning_module_with_adapter(dm: AV2DataModule) -> None:
    model = UpstreamModel()
    wrapper = BackboneWrapper(model, adapter=UpstreamAdapter(frame="global"),
                              hooks={"focal_embedding": "encoder", "scene_embedding": "encoder",
                                     "mode_logits": "decoder.mode_head"})
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    forecast, _, _ = wrapper.forecast(batch)
    assert forecast.trajectories.shape == (4, 3, 60, 2) and forecast.focal_embedding.shape == (4, 8)
    torch.testing.assert_close(forecast.trajectories[:, 0, 0], batch["origin"].float().double())
    with pytest.raises(TypeError, match="BackboneAdapter subclass"):
        BackboneWrapper(model, hooks={"focal_embedding": "encoder"}).forecast(batch)


def test_missing_latent_is_explained(dm: AV2DataModule) -> None:
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))

    class NoLatents(nn.Module):
        frame = "agent"

        def forward(self, b: dict) -> dict:
            return {"trajectories": torch.zeros(4, 2, 60, 2), "logits": torch.zeros(4, 2)}

    with pytest.raises(KeyError, match=r"hooks: \{focal_embedding"):
        BackboneWrapper(NoLatents()).forecast(batch)


def test_backbone_from_class_path_dict() -> None:
    wrapper = BackboneWrapper({"class_path": "backbones.constant_velocity.ConstantVelocityForecaster",
                               "init_args": {"num_future_steps": 30}})
    assert wrapper.backbone.num_future_steps == 30
    assert wrapper.hparams["backbone_class"] == "backbones.constant_velocity.ConstantVelocityForecaster"
    with pytest.raises(ImportError, match="cannot be imported"):
        BackboneWrapper("backbones.nope.Model")


@pytest.mark.parametrize("backbone", ["reference", "constant_velocity"])
def test_real_scenario_runs_through_the_wrapper(real_root: Path, backbone: str) -> None:
    model = _small_reference() if backbone == "reference" else ConstantVelocityForecaster()
    cb = Collect()
    results = _trainer(callbacks=[cb]).test(BackboneWrapper(model, hooks=HOOKS, allow_random_weights=True), datamodule=AV2DataModule(real_root),
                                            verbose=False)
    assert all(torch.isfinite(torch.tensor(v)) for k, v in results[0].items() if "overall" in k)
    forecast = cb.outputs[0]["forecast"]
    assert forecast.agent_type == ["vehicle"] and forecast.trajectories.shape == (1, 6, 60, 2)
    # predictions start near the focal agent's last observed position (global frame)
    start = forecast.trajectories[0, :, 0]
    last = cb.outputs[0]["batch"]["history"][0, -1]
    assert float((start - last).norm(dim=-1).min()) < (50.0 if backbone == "reference" else 3.0)


def test_input_hook_captures_what_enters_a_module(dm: AV2DataModule) -> None:
    """``path:input`` records a module's first input (QCNet's mode queries enter ``decoder.to_pi``)."""
    backbone = _small_reference()
    hooks = {"focal_embedding": "mode_head:input", "scene_embedding": "scene_pool", "mode_logits": "mode_head"}
    seen: dict[str, torch.Tensor] = {}
    backbone.mode_head.register_forward_pre_hook(lambda m, args: seen.__setitem__("x", args[0]))
    wrapper = BackboneWrapper(backbone, hooks=hooks, adapter=_MeanOverModes(), allow_random_weights=True)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    with torch.no_grad():
        forecast, _, _ = wrapper.forecast(batch)
    assert batch["scenario_dir"] == [str(dm.scenario_dir(i, "test")) for i in batch["scenario_id"]]
    torch.testing.assert_close(forecast.focal_embedding, seen["x"].mean(1) if seen["x"].ndim == 3 else seen["x"])
    with pytest.raises(HookPathError, match="closest module names"):
        BackboneWrapper(_small_reference(), hooks={"focal_embedding": "mode_haed:input"})


class _MeanOverModes(BackboneAdapter):
    def select(self, name, value, batch):
        return value.mean(1) if value.ndim == 3 else value


def test_other_agents_from_the_adapter_reach_the_forecast(dm: AV2DataModule) -> None:
    from tracs_plugins.contracts import OtherAgentsForecast

    class WithOthers(BackboneAdapter):
        def run(self, backbone, batch):
            out = dict(backbone(batch))
            b = len(batch["scenario_id"])
            out["other_agents"] = OtherAgentsForecast(torch.zeros(b, 2, 60, 2), torch.ones(b, 2, dtype=torch.bool),
                                                      torch.zeros(b, 2, dtype=torch.long))
            return out

    wrapper = BackboneWrapper(_small_reference(), hooks=HOOKS, adapter=WithOthers(frame="agent"),
                              allow_random_weights=True)
    dm.setup("test")
    with torch.no_grad():
        forecast, _, _ = wrapper.forecast(next(iter(dm.test_dataloader())))
    assert forecast.other_agents is not None and forecast.other_agents.positions.shape[1:] == (2, 60, 2)

    class Wrong(WithOthers):
        def run(self, backbone, batch):
            return {**super().run(backbone, batch), "other_agents": "nope"}

    with pytest.raises(TypeError, match="OtherAgentsForecast"):
        BackboneWrapper(_small_reference(), hooks=HOOKS, adapter=Wrong(frame="agent"),
                        allow_random_weights=True).forecast(next(iter(dm.test_dataloader())))
