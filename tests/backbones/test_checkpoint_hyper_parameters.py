"""A checkpoint's own hyper-parameters build the model (QCNet, DeMo, Polaris from their checkouts).

Values that change no parameter shape (QCNet's radii and time span, DeMo's ``num_heads``)
used to load into a model built from the defaults without a word. Now the wrapper hands the
checkpoint's ``hyper_parameters`` to the backbone before the weights load: they build it; a
value the config also sets differently is an error naming the key and both values; a
checkpoint without them keeps the upstream defaults with one warning listing them.
"""

from __future__ import annotations

import importlib.util
import logging
import os
from pathlib import Path
from typing import Any

import pytest
import torch
from upstream_helpers import first_batch, wrap

from tracs_plugins.adapters import BackboneCheckpointError

#: QCNet settings that change no parameter shape, away from the README's Argoverse 2 values
QCNET_RADII = {"pl2a_radius": 30.0, "a2a_radius": 25.0, "time_span": 5, "num_t2m_steps": 20,
               "pl2m_radius": 100.0, "a2m_radius": 100.0}


def _need(env: str) -> str:
    root = os.environ.get(env)
    if not root:
        pytest.skip(f"set {env} to enable (docs/backbones.md)")
    return root


def _need_qcnet_builds() -> None:
    _need("TRACS_QCNET_ROOT")
    if importlib.util.find_spec("torch_cluster") is None or importlib.util.find_spec("torch_scatter") is None:
        pytest.skip("QCNet needs torch-scatter and torch-cluster (docs/backbones.md, 'QCNet')")


def _save(module: Any, path: Path) -> Path:
    """Write ``module``'s checkpoint with the upstream's own Lightning (``pytorch_lightning``)."""
    import pytorch_lightning as upstream_pl

    trainer = upstream_pl.Trainer(logger=False, enable_checkpointing=False, accelerator="cpu",
                                  enable_progress_bar=False)
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return path


# ---- QCNet: the upstream's own LightningModule -----------------------------------------------------
@pytest.fixture(scope="module")
def qcnet_checkpoint(tmp_path_factory):
    """A checkpoint written by ``predictors.QCNet`` itself, trained with non-default radii."""
    _need_qcnet_builds()
    if importlib.util.find_spec("torchvision") is None:
        pytest.skip("QCNet's LightningModule imports torchvision (losses/focal_loss.py); install a torchvision "
                    "built for this torch (docs/backbones.md)")
    from backbones.qcnet import AV2_REQUIRED, QCNET_REPO, upstream_defaults
    from backbones.upstream import import_upstream, resolve_root, upstream_context

    root = resolve_root(QCNET_REPO, None)
    predictors = import_upstream(QCNET_REPO, root, ["predictors"])["predictors"]
    tmp = tmp_path_factory.mktemp("qcnet_ckpt")
    hp = {**upstream_defaults(root), **AV2_REQUIRED, **QCNET_RADII, "num_historical_steps": 50,
          "num_future_steps": 60, "lr": 5e-4, "weight_decay": 1e-4, "T_max": 64, "submission_dir": str(tmp),
          "submission_file_name": "s"}
    torch.manual_seed(3)
    with upstream_context(QCNET_REPO, root):  # PyG looks the layers' modules up by name
        module = predictors.QCNet(**hp).eval()
    return _save(module, tmp / "qcnet_radii.ckpt"), module


def _qcnet(**kwargs):
    from backbones.qcnet import QCNetForecaster

    torch.manual_seed(9)  # other weights than the checkpoint's: only loading makes outputs equal
    return QCNetForecaster(**kwargs).eval()


def test_qcnet_checkpoint_radii_build_the_model(qcnet_checkpoint, real_root) -> None:
    from backbones.qcnet import QCNET_REPO
    from backbones.upstream import upstream_context

    path, module = qcnet_checkpoint
    loaded = wrap(_qcnet(), "qcnet", checkpoint_path=str(path))
    for key, value in QCNET_RADII.items():
        assert loaded.backbone.hyper_parameters[key] == value, key
    assert loaded.backbone.decoder.a2m_radius == QCNET_RADII["a2m_radius"]
    stated = wrap(_qcnet(hyper_parameters=QCNET_RADII), "qcnet", checkpoint_path=str(path))
    batch = first_batch(real_root, 1, "test")
    data = loaded.backbone.make_batch(batch["scenario_dir"])
    with torch.no_grad(), upstream_context(QCNET_REPO, loaded.backbone.root):
        ours, theirs = loaded.backbone(data.clone()), module(data.clone())
        a, b = loaded.forecast(batch)[0], stated.forecast(batch)[0]
    assert torch.equal(ours["loc_refine_pos"], theirs["loc_refine_pos"]) and torch.equal(ours["pi"], theirs["pi"])
    assert torch.equal(a.trajectories, b.trajectories) and torch.equal(a.scene_embedding, b.scene_embedding)


def test_qcnet_config_disagreeing_with_the_checkpoint_is_an_error(qcnet_checkpoint) -> None:
    path, _ = qcnet_checkpoint
    with pytest.raises(BackboneCheckpointError, match=r"a2a_radius=25\.0 but the config .* sets a2a_radius=50\.0"):
        wrap(_qcnet(hyper_parameters={"a2a_radius": 50.0}), "qcnet", checkpoint_path=str(path))


def test_qcnet_state_dict_without_hyper_parameters_warns_what_it_assumes(real_root, tmp_path, caplog) -> None:
    _need_qcnet_builds()
    source = _qcnet()
    state = tmp_path / "plain.pt"
    torch.save({f"{k}": v for k, v in source.state_dict().items()}, state)
    with caplog.at_level(logging.WARNING, logger="backbones.upstream"):
        loaded = wrap(_qcnet(), "qcnet", checkpoint_path=str(state))
    warned = [r.getMessage() for r in caplog.records if "records no hyper-parameters" in r.getMessage()]
    assert len(warned) == 1 and "a2a_radius=50.0" in warned[0] and "hidden_dim=128" in warned[0]
    assert loaded.backbone.hyper_parameters["a2a_radius"] == 50.0


def test_qcnet_shape_mismatch_names_the_first_key_with_both_shapes(tmp_path) -> None:
    _need_qcnet_builds()
    small = _qcnet(hyper_parameters={"hidden_dim": 64, "num_heads": 4})
    state = tmp_path / "small.pt"
    torch.save(small.state_dict(), state)
    with pytest.raises(BackboneCheckpointError, match=r"first shape mismatch \S+: checkpoint \(\d+(, \d+)*,?\) vs "
                                                      r"model \(\d+(, \d+)*,?\)"):
        wrap(_qcnet(), "qcnet", checkpoint_path=str(state))


# ---- DeMo and Polaris: their Trainer's hyper-parameters -------------------------------------------
def _trainer_checkpoint(forecaster: Any, model_args: dict[str, Any], path: Path) -> Path:
    """A checkpoint as their ``Trainer`` writes it: ``save_hyperparameters()`` of its arguments, ``net.*`` weights.

    Their ``Trainer`` itself cannot be built beside torchmetrics >= 1.0 (its metrics pass
    ``compute_on_step``), so this module has its signature and does what its ``__init__``
    does before the metrics: record the arguments, pop the model type, build ``net``.
    """
    import pytorch_lightning as upstream_pl

    model_cls = type(forecaster.net)

    class TheirTrainer(upstream_pl.LightningModule):
        def __init__(self, model: dict, pretrained_weights: str | None = None, lr: float = 1e-3,
                     warmup_epochs: int = 10, epochs: int = 60, weight_decay: float = 1e-4) -> None:
            super().__init__()
            self.save_hyperparameters()
            model_type = model.pop("type")
            assert model_type == "ModelForecast"
            self.net = model_cls(**model)

    torch.manual_seed(5)
    return _save(TheirTrainer(model={"type": "ModelForecast", **model_args}), path)


FOCAL_FRAME = {
    # upstream, env var, a value that changes no parameter shape (Polaris' ModelForecast takes only
    # embed_dim, which its layers hard-code elsewhere (3 x 128), drop_path and future_steps)
    "demo": ("backbones.demo", "TRACS_DEMO_ROOT", {"num_heads": 4}),
    "polaris": ("backbones.polaris", "TRACS_POLARIS_ROOT", {"drop_path": 0.1}),
    "polaris_wo_mamba": ("backbones.polaris", "TRACS_POLARIS_WO_MAMBA_ROOT", {"drop_path": 0.1}),
}


def _focal_frame(name: str, **kwargs: Any) -> Any:
    module, env, _ = FOCAL_FRAME[name]
    root = _need(env)
    mod = importlib.import_module(module)
    cls = next(getattr(mod, n) for n in mod.__all__ if n.endswith("Forecaster"))
    torch.manual_seed(9)
    return cls(upstream_root=root, cpu_kernels=True, **kwargs).eval()


@pytest.mark.parametrize("name", list(FOCAL_FRAME))
def test_trainer_checkpoint_model_arguments_build_the_model(name, real_root, tmp_path) -> None:
    changed = FOCAL_FRAME[name][2]
    default = _focal_frame(name)
    path = _trainer_checkpoint(default, {**default.model_args, **changed}, tmp_path / "their.ckpt")
    module = FOCAL_FRAME[name][0].split(".")[1]
    loaded = wrap(_focal_frame(name), module, checkpoint_path=str(path))
    assert {k: loaded.backbone.model_args[k] for k in changed} == changed
    stated = wrap(_focal_frame(name, model_overrides=changed), module, checkpoint_path=str(path))
    batch = first_batch(real_root, 1, "test")
    with torch.no_grad():
        a, b = loaded.forecast(batch)[0], stated.forecast(batch)[0]
    assert torch.equal(a.trajectories, b.trajectories) and torch.equal(a.probabilities, b.probabilities)
    with pytest.raises(BackboneCheckpointError, match=f"{next(iter(changed))}="):
        wrap(_focal_frame(name, model_overrides={k: v * 2 for k, v in changed.items()}), module,
             checkpoint_path=str(path))
