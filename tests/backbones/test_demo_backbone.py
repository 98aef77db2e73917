"""DeMo through the wrapper, with the real upstream code from $TRACS_DEMO_ROOT (never committed).

Enable: ``git clone https://github.com/fudan-zvg/DeMo && export TRACS_DEMO_ROOT=$PWD/DeMo`` and
``pip install timm`` (docs/backbones.md, "DeMo"). Mamba runs on the pure-PyTorch kernels of
``backbones.cpu_ops`` here (``cpu_kernels=True``). With the checkout there, a missing timm
fails these tests instead of skipping them. Weights are random (seeded).
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from upstream_helpers import first_batch, wrap

ROOT = os.environ.get("TRACS_DEMO_ROOT")
ENABLE = "set TRACS_DEMO_ROOT to a fudan-zvg/DeMo checkout to enable (docs/backbones.md)"
pytestmark = pytest.mark.skipif(not ROOT, reason=ENABLE)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):  # noqa: ANN001, ANN202  (tests/backbones/conftest.py)
    yield


def _forecaster(seed: int = 0, **kwargs):
    from backbones.demo import DeMoForecaster

    torch.manual_seed(seed)
    return DeMoForecaster(cpu_kernels=True, **kwargs).eval()




def _upstream(*modules: str):
    from backbones.demo import DEMO_REPO
    from backbones.upstream import import_upstream

    found = import_upstream(DEMO_REPO, Path(ROOT), list(modules))
    return [found[m] for m in modules]


@pytest.fixture(scope="module")
def demo():
    return _forecaster()


@pytest.fixture(scope="module")
def synthetic_batch(synthetic_root):
    return first_batch(synthetic_root, 3)


@pytest.mark.parametrize("source", ["real", "synthetic"])
def test_forecast_contract(source, demo, request) -> None:
    root = request.getfixturevalue("real_root" if source == "real" else "synthetic_root")
    batch = first_batch(root, 1 if source == "real" else 3)
    with torch.no_grad():
        forecast, _, out = wrap(demo, "demo", allow_random_weights=True).forecast(batch)
    b = len(batch["scenario_id"])
    assert forecast.trajectories.shape == (b, 6, 60, 2) and forecast.trajectories.dtype == torch.float64
    torch.testing.assert_close(forecast.probabilities.sum(-1), torch.ones(b))
    assert forecast.focal_embedding.shape == (b, 128) and forecast.scene_embedding.shape == (b, 128)
    assert torch.isfinite(forecast.trajectories).all() and torch.isfinite(forecast.scene_embedding).all()
    assert forecast.track_id == [str(t) for t in batch["track_id"]]
    other = forecast.other_agents
    a = out.raw["upstream_batch"]["x_key_valid_mask"].shape[1] - 1
    assert other.positions.shape == (b, a, 60, 2) and other.valid.shape == other.agent_class.shape == (b, a)
    assert bool(other.valid.any()) and set(other.agent_class[~other.valid].tolist()) <= {-1}
    assert int(other.agent_class.max()) < 5  # indices into AGENT_CLASSES


def test_test_split_scenario_without_future(demo, tmp_path) -> None:
    from synthetic_av2 import write_scenario

    write_scenario(tmp_path / "test", 0, np.random.default_rng(3), with_future=False)
    batch = first_batch(tmp_path, 1)
    with torch.no_grad():
        forecast, truth, _ = wrap(demo, "demo", allow_random_weights=True).forecast(batch)
    assert truth is None and forecast.trajectories.shape == (1, 6, 60, 2)
    assert torch.isfinite(forecast.trajectories).all()


def test_global_frame_is_the_upstream_submission_conversion(demo, synthetic_batch) -> None:
    (submission,) = _upstream("src.utils.submission_av2")
    from backbones.demo import DeMoAdapter

    batch = synthetic_batch
    with torch.no_grad():
        out = DeMoAdapter()(demo, batch)
    data, up = out.raw["upstream_batch"], out.raw["upstream"]
    traj, prob = submission.SubmissionAv2().format_data(data, up["new_y_hat"], up["new_pi"], inference=True)
    np.testing.assert_allclose(out.trajectories.numpy(), traj, rtol=0, atol=1e-5)
    np.testing.assert_allclose(torch.softmax(out.logits.double(), -1).numpy(), prob, rtol=0, atol=1e-7)
    # the other agents: their own offsets (relative to x_centers) through the same conversion
    others, _ = submission.SubmissionAv2().format_data(
        data, up["y_hat_others"] + data["x_centers"][:, 1:, None, :], up["new_pi"], inference=True)
    valid = out.other_agents.valid.numpy()
    np.testing.assert_allclose(out.other_agents.positions.numpy()[valid], others[valid], rtol=0, atol=1e-3)
    # DeMo's frame is the batch's agent frame (its origin is rounded to float32 by their extractor)
    torch.testing.assert_close(data["origin"], batch["origin"].double(), rtol=0, atol=1e-3)
    c, s = torch.cos(data["theta"]), torch.sin(data["theta"])
    rotation = torch.stack([c, -s, s, c], -1).reshape(-1, 2, 2)
    torch.testing.assert_close(rotation.float(), batch["rotation"].float(), rtol=0, atol=1e-5)


def test_hooks_leave_outputs_bit_identical(demo, synthetic_batch) -> None:
    from backbones.demo import DeMoAdapter

    with torch.no_grad():
        plain = DeMoAdapter()(demo, synthetic_batch)  # no hook on the backbone yet
    seen = {}
    handle = demo.net.time_decoder.register_forward_pre_hook(lambda m, args: seen.update(encoding=args[1]))
    wrapper = wrap(demo, "demo", allow_random_weights=True)
    try:
        with torch.no_grad():
            forecast, _, hooked = wrapper.forecast(synthetic_batch)
    finally:
        wrapper._hooks.remove()
        handle.remove()
    for key in ("new_y_hat", "new_pi", "y_hat", "pi", "y_hat_others", "dense_predict"):
        assert torch.equal(plain.raw["upstream"][key], hooked.raw["upstream"][key]), key
    assert torch.equal(plain.trajectories, hooked.trajectories) and torch.equal(plain.logits, hooked.logits)
    assert torch.equal(plain.other_agents.positions, hooked.other_agents.positions)
    # the focal latent is row 0 of what the decoder reads; the scene latent the mean of valid agent rows
    encoding = seen["encoding"]
    assert torch.equal(forecast.focal_embedding, encoding[:, 0])
    mask = hooked.raw["upstream_batch"]["x_key_valid_mask"]
    mean = torch.stack([encoding[i, : mask.shape[1]][mask[i]].mean(0) for i in range(mask.shape[0])])
    torch.testing.assert_close(forecast.scene_embedding, mean)


def test_upstream_lightning_checkpoint_loads_unchanged(demo, synthetic_batch, tmp_path, monkeypatch) -> None:
    import pytorch_lightning
    import torchmetrics

    (trainer_forecast,) = _upstream("src.model.trainer_forecast")
    # Their metrics pass `compute_on_step`, which torchmetrics >= 1.0 rejects (they pin 0.10.2). Metric
    # states are not persistent, so stand-ins leave the checkpoint's layout as their training writes it.
    for name in ("minADE", "minFDE", "MR", "brier_minFDE"):
        monkeypatch.setattr(trainer_forecast, name, lambda **_: torchmetrics.MeanMetric())
    config = yaml.safe_load((Path(ROOT) / "conf/model/model_forecast.yaml").read_text())["target"]["model"]
    torch.manual_seed(123)
    upstream = trainer_forecast.Trainer(model=dict(config)).eval()
    # frozen as the wrapper runs every backbone: CPU linear kernels differ in the last bits between
    # weights with and without requires_grad (2e-6 here), even under no_grad
    upstream.requires_grad_(False)
    trainer = pytorch_lightning.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                                        enable_progress_bar=False, enable_model_summary=False,
                                        default_root_dir=tmp_path)
    trainer.strategy.connect(upstream)
    path = tmp_path / "demo_upstream.ckpt"
    trainer.save_checkpoint(path)
    saved = torch.load(path, map_location="cpu", weights_only=False)
    assert "pytorch-lightning_version" in saved and all(k.startswith("net.") for k in saved["state_dict"])

    backbone = _forecaster(seed=7)
    key = "net.time_decoder.predictor_dense.score.2.weight"
    assert not torch.equal(backbone.state_dict()[key], saved["state_dict"][key])
    wrapper = wrap(backbone, "demo", checkpoint_path=str(path))
    assert wrapper.weights_source == str(path)
    try:
        with torch.no_grad():
            forecast, _, out = wrapper.forecast(synthetic_batch)
            data = out.raw["upstream_batch"]
            theirs = upstream(data)  # their Trainer.forward, as in their test_step
    finally:
        wrapper._hooks.remove()
    assert torch.equal(out.raw["upstream"]["new_y_hat"], theirs["new_y_hat"])
    assert torch.equal(out.raw["upstream"]["new_pi"], theirs["new_pi"])
    traj, prob = upstream.submission_handler.format_data(data, theirs["new_y_hat"], theirs["new_pi"], inference=True)
    np.testing.assert_allclose(out.trajectories.numpy(), traj, rtol=0, atol=1e-5)
    np.testing.assert_allclose(forecast.probabilities.double().numpy(), prob, rtol=0, atol=1e-6)


def test_preprocessing_is_cached_per_scenario(synthetic_root, tmp_path, monkeypatch) -> None:
    dirs = [str(p) for p in sorted((synthetic_root / "test").iterdir())[:3]]
    backbone = _forecaster(preprocess_cache_dir=str(tmp_path / "cache"))
    calls = []
    extract = backbone.extractor.get_data
    monkeypatch.setattr(backbone.extractor, "get_data", lambda path: calls.append(path) or extract(path))
    first = backbone.make_batch(dirs)
    assert backbone.preprocess_cache.misses == 3 and len(calls) == 3
    second = backbone.make_batch(dirs)  # the second epoch
    assert backbone.preprocess_cache.misses == 3 and len(calls) == 3
    fresh = _forecaster(preprocess_cache_dir=str(tmp_path / "cache"))  # another run: read from disk

    def refuse(path):
        raise AssertionError(f"extractor called again for {path}")

    monkeypatch.setattr(fresh.extractor, "get_data", refuse)
    third = fresh.make_batch(dirs)
    assert fresh.preprocess_cache.misses == 0
    for key, value in first.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, second[key]) and torch.equal(value, third[key]), key


def test_focal_mismatch_and_time_axis_are_clear_errors(demo, synthetic_batch) -> None:
    from backbones.demo import DeMoAdapter, DeMoForecaster

    batch = dict(synthetic_batch, track_id=["someone-else"] + list(synthetic_batch["track_id"][1:]))
    with pytest.raises(ValueError, match="focal agent .* track_id 'focal' but the batch row 0 has 'someone-else'"):
        DeMoAdapter().run(demo, batch)
    with pytest.raises(ValueError, match="num_future_steps"):
        DeMoForecaster(cpu_kernels=True, num_future_steps=30)
    with pytest.raises(ValueError, match="model arguments among"):
        DeMoForecaster(cpu_kernels=True, model_overrides={"embed_dimm": 64})


def _real_mamba_installed() -> bool:
    module = sys.modules.get("mamba_ssm")
    if module is not None:
        return not getattr(module, "__tracs_cpu__", False)  # the mark of backbones.cpu_ops' stand-in
    return importlib.util.find_spec("mamba_ssm") is not None


@pytest.mark.skipif(_real_mamba_installed(), reason="the real mamba_ssm is installed")
def test_missing_mamba_needs_cpu_kernels_opt_in(demo) -> None:
    from backbones.demo import DeMoForecaster
    from backbones.upstream import UpstreamError

    with pytest.raises(UpstreamError, match="cpu_kernels: true"):
        DeMoForecaster(cpu_kernels=False)


def test_config_builds_the_wrapper(synthetic_root, tmp_path) -> None:
    from backbones.demo import HOOKS, DeMoAdapter, DeMoForecaster
    from tracs_plugins.lightning.cli import TracsCLI
    from tracs_plugins.lightning.datamodule import AV2DataModule
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    cli = TracsCLI(BackboneWrapper, AV2DataModule, run=False, args=[
        "--config", str(REPO / "configs/backbone/demo.yaml"), "--data.root", str(synthetic_root),
        "--model.backbone.init_args.cpu_kernels", "true",
        "--model.backbone.init_args.preprocess_cache_dir", str(tmp_path / "cache"),
        "--tracking.save_dir", str(tmp_path / "runs"), "--tracking.wandb", "false"])
    assert isinstance(cli.model.backbone, DeMoForecaster) and isinstance(cli.model.adapter, DeMoAdapter)
    assert cli.model.hook_paths == HOOKS and cli.model.backbone.num_future_steps == 60
