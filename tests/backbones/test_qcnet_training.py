"""QCNet trained with its own LightningModule on generated folders: upstream checkpoint, resume, then our wrapper."""

from __future__ import annotations

import importlib.util
import os

import pytest
import torch

pytestmark = [
    pytest.mark.skipif(not os.environ.get("TRACS_QCNET_ROOT"),
                       reason="set TRACS_QCNET_ROOT to a ZikangZhou/QCNet checkout to enable (docs/backbones.md)"),
    pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("torch_cluster", "torch_scatter",
                                                                          "torchvision", "pytorch_lightning")),
                       reason="QCNet's training code needs torch-scatter, torch-cluster, torchvision and "
                              "pytorch_lightning (the upstream venv, docs/backbones.md)"),
]


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    from tracs_plugins.sim import SimConfig, generate_dataset

    cfg = SimConfig.from_dict({
        "root": str(tmp_path_factory.mktemp("sim") / "data"), "num_scenarios": 16, "seed": 6,
        "scenarios_per_episode": 8, "splits": {"train": 0.5, "val": 0.5, "test": 0.0}, "workers": 1,
        "demand": {"agents_per_minute": 120, "duration_s": 60, "warmup_s": 20},
    })
    return generate_dataset(cfg, progress=False)


def test_upstream_training_writes_its_checkpoint_resumes_and_feeds_the_wrapper(data_root, tmp_path, monkeypatch,
                                                                               one_torch_thread) -> None:
    from backbones.qcnet_training import CPU_SIZE, train_qcnet
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    out = train_qcnet(data_root, tmp_path / "fit", max_epochs=1, batch_size=4, limit_train_batches=1)
    ckpt = torch.load(out["checkpoint"], map_location="cpu", weights_only=False)
    assert ckpt["hyper_parameters"]["hidden_dim"] == CPU_SIZE["hidden_dim"] and ckpt["epoch"] == 0
    assert "pytorch-lightning_version" in ckpt  # the upstream's own format, written by its trainer
    assert any(k.startswith("decoder.") for k in ckpt["state_dict"])
    # cut off after one epoch: a second call with more epochs resumes from last.ckpt
    # ... also when given relative paths, as the demo's run state records them
    monkeypatch.chdir(tmp_path)
    again = train_qcnet(os.path.relpath(data_root, tmp_path), "fit", max_epochs=2, batch_size=4, limit_train_batches=1)
    last = torch.load(again["last"], map_location="cpu", weights_only=False)
    assert last["global_step"] == 2 * ckpt["global_step"] > 0  # one more epoch of one batch, not two
    # everything after: from the file alone, the checkpoint's hyper-parameters build the model
    wrapper = BackboneWrapper(backbone={"class_path": "backbones.qcnet.QCNetForecaster", "init_args": {}},
                              hooks={"focal_embedding": "decoder.to_pi:input", "scene_embedding": "decoder.to_pi:input"},
                              checkpoint_path=again["last"])
    assert wrapper.backbone.hyper_parameters["hidden_dim"] == CPU_SIZE["hidden_dim"]
    state = {k.removeprefix("backbone."): v for k, v in wrapper.state_dict().items() if k.startswith("backbone.")}
    for key, value in last["state_dict"].items():
        if key in state:
            assert torch.equal(state[key], value), key
