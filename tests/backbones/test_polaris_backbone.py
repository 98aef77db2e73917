"""Polaris through the wrapper, with the real upstream code of both branches (never committed).

Enable: ``git clone https://github.com/LogosRoboticsGroup/Polaris && export TRACS_POLARIS_ROOT=$PWD/Polaris``
(master) and a second checkout of the ``wo_mamba`` branch in ``TRACS_POLARIS_WO_MAMBA_ROOT``, plus
``pip install timm`` (docs/backbones.md, "Polaris"). Mamba and NATTEN run on the pure-PyTorch kernels
of ``backbones.cpu_ops`` here (``cpu_kernels=True``). With a checkout there, a timm that does not import
fails these tests instead of skipping them. Weights are random (seeded).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from upstream_helpers import first_batch, wrap

REPO = Path(__file__).resolve().parents[2]
DOC = "docs/backbones.md"
BRANCHES = {
    "master": ("TRACS_POLARIS_ROOT", "mamba",
               f"set TRACS_POLARIS_ROOT to a LogosRoboticsGroup/Polaris checkout (master) to enable ({DOC})"),
    "wo_mamba": ("TRACS_POLARIS_WO_MAMBA_ROOT", "wo_mamba",
                 f"set TRACS_POLARIS_WO_MAMBA_ROOT to a LogosRoboticsGroup/Polaris checkout (branch wo_mamba) "
                 f"to enable ({DOC})"),
}


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):  # noqa: ANN001, ANN202  (tests/backbones/conftest.py)
    yield


def _forecaster(root: Path, seed: int = 0, **kwargs):
    from backbones.polaris import PolarisForecaster

    torch.manual_seed(seed)
    return PolarisForecaster(upstream_root=str(root), cpu_kernels=True, **kwargs).eval()




def _upstream(root: Path, *modules: str):
    from backbones.polaris import POLARIS_REPO
    from backbones.upstream import import_upstream

    found = import_upstream(POLARIS_REPO, root, list(modules))
    return [found[m] for m in modules]


@pytest.fixture(scope="module", params=list(BRANCHES))
def branch(request) -> tuple[str, Path]:
    env, _, reason = BRANCHES[request.param]
    if not os.environ.get(env):
        pytest.skip(reason)
    try:
        importlib.import_module("timm.models.layers")
    except Exception as exc:  # the checkout is there: a broken timm is a failure, not a skip
        pytest.fail(f"Polaris' layers import timm, which does not import here ({type(exc).__name__}: {exc}); "
                    f"`pip install timm` with a torchvision built for this torch ({DOC}, 'Polaris')")
    return request.param, Path(os.environ[env])


@pytest.fixture(scope="module")
def polaris(branch):
    return _forecaster(branch[1])


@pytest.fixture(scope="module")
def synthetic_batch(synthetic_root):
    return first_batch(synthetic_root, 3)


def test_branch_is_detected(branch, polaris) -> None:
    assert polaris.branch == BRANCHES[branch[0]][1] and polaris.kernels in ("real", "cpu")
    keys = polaris.state_dict()
    if polaris.branch == "mamba":  # VideoMamba's fork: bidirectional by default (bimamba)
        assert "net.hist_embed_mamba.0.mixer.A_b_log" in keys and "net.norm_f.weight" in keys
    else:  # natten 0.17: no relative positional bias unless rel_pos_bias=True, which Polaris does not pass
        assert "net.hist_embed.levels.0.blocks.0.attn.qkv.weight" in keys
        assert not [k for k in keys if k.endswith(".rpb")]


@pytest.mark.parametrize("source", ["real", "synthetic"])
def test_forecast_contract(source, polaris, request) -> None:
    root = request.getfixturevalue("real_root" if source == "real" else "synthetic_root")
    batch = first_batch(root, 1 if source == "real" else 3)
    wrapper = wrap(polaris, "polaris", allow_random_weights=True)
    try:
        with torch.no_grad():
            forecast, _, out = wrapper.forecast(batch)
    finally:
        wrapper._hooks.remove()  # the backbone is shared by this module's tests
    b = len(batch["scenario_id"])
    assert forecast.trajectories.shape == (b, 6, 60, 2) and forecast.trajectories.dtype == torch.float64
    torch.testing.assert_close(forecast.probabilities.sum(-1), torch.ones(b))
    assert forecast.focal_embedding.shape == (b, 128) and forecast.scene_embedding.shape == (b, 128)
    assert torch.isfinite(forecast.trajectories).all() and torch.isfinite(forecast.scene_embedding).all()
    assert forecast.track_id == [str(t) for t in batch["track_id"]]
    other = forecast.other_agents
    a = out.raw["upstream_batch"]["x_key_valid_mask"].shape[1] - 1
    assert other.positions.shape == (b, max(a, 1), 60, 2) and other.valid.shape == other.agent_class.shape
    assert bool(other.valid.any()) and set(other.agent_class[~other.valid].tolist()) <= {-1}
    assert int(other.agent_class.max()) < 5  # indices into AGENT_CLASSES


@pytest.mark.parametrize("source", ["real", "synthetic"])
def test_global_frame_is_the_upstream_submission_conversion(source, branch, polaris, request) -> None:
    from backbones.polaris import PolarisAdapter

    (submission,) = _upstream(branch[1], "src.utils.submission_av2")
    batch = request.getfixturevalue("synthetic_batch") if source == "synthetic" else \
        first_batch(request.getfixturevalue("real_root"), 1)
    with torch.no_grad():
        out = PolarisAdapter()(polaris, batch)
    data, up = out.raw["upstream_batch"], out.raw["upstream"]
    traj, prob = submission.SubmissionAv2().format_data(data, up["y_hat_new_new"], up["pi_new_new"], inference=True)
    assert out.trajectories.dtype == torch.float64
    np.testing.assert_allclose(out.trajectories.numpy(), traj, rtol=0, atol=1e-5)
    np.testing.assert_allclose(torch.softmax(out.logits.double(), -1).numpy(), prob, rtol=0, atol=1e-7)
    # the other agents: offsets from their own position (x_centers, polar) through the same conversion
    (dataset,) = _upstream(branch[1], "src.datamodule.av2_dataset")
    centers = dataset.polar_to_cartesian(data["x_centers"][:, 1:])
    others, _ = submission.SubmissionAv2().format_data(
        data, up["y_hat_others"] + centers[:, :, None, :], up["pi_new_new"], inference=True)
    valid = out.other_agents.valid.numpy()
    width = others.shape[1]
    np.testing.assert_allclose(out.other_agents.positions.numpy()[:, :width][valid[:, :width]],
                               others[valid[:, :width]], rtol=1e-6, atol=1e-4)  # their offsets + centres are summed in float32
    # Polaris' frame is the batch's agent frame (its origin rounded to float32 by their extractor)
    torch.testing.assert_close(data["origin"], batch["origin"].double(), rtol=0, atol=1e-3)
    c, s = torch.cos(data["theta"]), torch.sin(data["theta"])
    rotation = torch.stack([c, -s, s, c], -1).reshape(-1, 2, 2)
    torch.testing.assert_close(rotation.float(), batch["rotation"].float(), rtol=0, atol=1e-5)


def test_hooks_leave_outputs_bit_identical(polaris, synthetic_batch) -> None:
    from backbones.polaris import PolarisAdapter

    assert not any(m._forward_hooks or m._forward_pre_hooks for m in polaris.modules())
    with torch.no_grad():
        plain = PolarisAdapter()(polaris, synthetic_batch)  # no hook on the backbone yet
    seen = {}
    handle = polaris.net.wo_time_decoder.register_forward_pre_hook(lambda m, args: seen.update(encoding=args[0]))
    wrapper = wrap(polaris, "polaris", allow_random_weights=True)
    try:
        with torch.no_grad():
            forecast, _, hooked = wrapper.forecast(synthetic_batch)
    finally:
        wrapper._hooks.remove()
        handle.remove()
    for key in ("y_hat_new_new", "pi_new_new", "y_hat_new", "pi_new", "y_hat", "pi", "y_hat_others"):
        assert torch.equal(plain.raw["upstream"][key], hooked.raw["upstream"][key]), key
    assert torch.equal(plain.trajectories, hooked.trajectories) and torch.equal(plain.logits, hooked.logits)
    assert torch.equal(plain.other_agents.positions, hooked.other_agents.positions)
    # the focal latent is row 0 of what the decoder reads (its mode query); the scene latent the mean of
    # the valid agent rows
    encoding = seen["encoding"]
    assert torch.equal(forecast.focal_embedding, encoding[:, 0])
    mask = hooked.raw["upstream_batch"]["x_key_valid_mask"]
    mean = torch.stack([encoding[i, : mask.shape[1]][mask[i]].mean(0) for i in range(mask.shape[0])])
    torch.testing.assert_close(forecast.scene_embedding, mean)


def test_relative_embedding_runs_before_forward(polaris, synthetic_batch) -> None:
    data = polaris.make_batch(list(synthetic_batch["scenario_dir"]))
    with pytest.raises(KeyError, match="relative_embed"), torch.no_grad():
        polaris.net(dict(data))  # their collate does not make it: Trainer.relative_embedding does
    with torch.no_grad():
        polaris(data)
    tokens = data["x_key_valid_mask"].shape[1] + data["lane_key_valid_mask"].shape[1]
    assert data["relative_embed"].shape == (len(synthetic_batch["scenario_id"]), tokens, tokens, 5)


def _without_compute_on_step(monkeypatch) -> None:
    """Their metrics pass ``compute_on_step`` (torchmetrics 0.10, their pin); torchmetrics >= 1.0 rejects it."""
    import torchmetrics

    original = torchmetrics.Metric.__init__
    if "compute_on_step" in inspect.signature(original).parameters:
        return

    def init(self, *args, compute_on_step=None, **kwargs):
        original(self, *args, **kwargs)

    monkeypatch.setattr(torchmetrics.Metric, "__init__", init)


def test_upstream_lightning_checkpoint_loads_unchanged(branch, synthetic_batch, tmp_path, monkeypatch) -> None:
    import pytorch_lightning

    root = branch[1]
    backbone = _forecaster(root, seed=7)  # first: makes the branch's kernels importable (cpu_kernels)
    (trainer_forecast,) = _upstream(root, "src.model.trainer_forecast")
    config = yaml.safe_load((root / "conf/model/model_forecast.yaml").read_text())["target"]["model"]
    _without_compute_on_step(monkeypatch)
    torch.manual_seed(123)
    upstream = trainer_forecast.Trainer(model=dict(config))
    upstream.freeze()  # eval, no gradients, as the wrapper freezes ours: the decoder's cross-attention
    # (nn.MultiheadAttention) differs at ~5e-6 between frozen and trainable weights, even under no_grad
    trainer = pytorch_lightning.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                                        enable_progress_bar=False, enable_model_summary=False,
                                        default_root_dir=tmp_path)
    trainer.strategy.connect(upstream)
    path = tmp_path / "polaris_upstream.ckpt"
    trainer.save_checkpoint(path)
    saved = torch.load(path, map_location="cpu", weights_only=False)
    assert "pytorch-lightning_version" in saved and all(k.startswith("net.") for k in saved["state_dict"])

    # the branch's own layers: the Mamba mixer (bidirectional), or natten's attention (qkv, proj; no rpb)
    key = ("net.hist_embed_mamba.0.mixer.x_proj_b.weight" if backbone.branch == "mamba"
           else "net.hist_embed.levels.0.blocks.0.attn.qkv.weight")
    assert not torch.equal(backbone.state_dict()[key], saved["state_dict"][key])
    wrapper = wrap(backbone, "polaris", checkpoint_path=str(path))
    assert wrapper.weights_source == str(path)
    try:
        with torch.no_grad():
            forecast, _, out = wrapper.forecast(synthetic_batch)
            data = backbone.make_batch(list(synthetic_batch["scenario_dir"]))
            theirs = upstream(upstream.relative_embedding(data))  # their test_step: bound method, then forward
    finally:
        wrapper._hooks.remove()
    assert torch.equal(backbone.state_dict()[key], saved["state_dict"][key])
    for name in ("y_hat_new_new", "pi_new_new", "y_hat_others"):
        assert torch.equal(out.raw["upstream"][name], theirs[name]), name
    traj, prob = upstream.submission_handler.format_data(data, theirs["y_hat_new_new"], theirs["pi_new_new"],
                                                         inference=True)
    np.testing.assert_allclose(out.trajectories.numpy(), traj, rtol=0, atol=1e-5)
    np.testing.assert_allclose(forecast.probabilities.double().numpy(), prob, rtol=0, atol=1e-6)


def test_preprocessing_is_cached_per_scenario(branch, synthetic_root, tmp_path, monkeypatch) -> None:
    from tracs_plugins.lightning.datamodule import AV2DataModule

    backbone = _forecaster(branch[1], preprocess_cache_dir=str(tmp_path / "cache"))
    calls = []
    extract = backbone.extractor.get_data
    monkeypatch.setattr(backbone.extractor, "get_data", lambda path: calls.append(path) or extract(path))
    wrapper = wrap(backbone, "polaris", allow_random_weights=True)
    dm = AV2DataModule(synthetic_root, batch_size=2, test_subset=4)
    dm.setup("test")
    outputs = []
    try:
        for _ in range(2):  # two epochs
            with torch.no_grad():
                outputs.append([wrapper.forecast(batch)[0].trajectories for batch in dm.test_dataloader()])
            assert backbone.preprocess_cache.misses == 4 and len(calls) == 4
    finally:
        wrapper._hooks.remove()
    for first, second in zip(*outputs, strict=True):
        assert torch.equal(first, second)
    fresh = _forecaster(branch[1], preprocess_cache_dir=str(tmp_path / "cache"))  # another run: from disk

    def refuse(path):
        raise AssertionError(f"extractor called again for {path}")

    monkeypatch.setattr(fresh.extractor, "get_data", refuse)
    dirs = [str(synthetic_root / "test" / sid) for sid in dm.scenario_ids("test")]
    again = fresh.make_batch(dirs)
    assert fresh.preprocess_cache.misses == 0 and again["track_id"] == ["focal"] * len(dirs)


def test_focal_mismatch_and_model_choice_are_clear_errors(branch, polaris, synthetic_batch) -> None:
    from backbones.polaris import PolarisAdapter, PolarisForecaster

    batch = dict(synthetic_batch, track_id=["someone-else"] + list(synthetic_batch["track_id"][1:]))
    with pytest.raises(ValueError, match="has track_id 'focal' but the batch row 0 has 'someone-else'"):
        PolarisAdapter().run(polaris, batch)
    with pytest.raises(ValueError, match="StreamModelForecast"):
        PolarisForecaster(upstream_root=str(branch[1]), cpu_kernels=True,
                          model_config="conf/model/stream_model_forecast.yaml")
    with pytest.raises(ValueError, match="model arguments among"):
        PolarisForecaster(upstream_root=str(branch[1]), cpu_kernels=True, model_overrides={"embed_dimm": 64})


def test_time_axis_other_than_av2_is_rejected() -> None:
    from backbones.polaris import PolarisForecaster

    for kwargs in ({"num_future_steps": 30}, {"num_history_steps": 20}, {"dt": 0.2}):
        with pytest.raises(ValueError, match="time axis to be Polaris"):
            PolarisForecaster(**kwargs)


def _real_kernel_installed(package: str) -> bool:
    module = sys.modules.get(package)
    if module is not None:
        return not getattr(module, "__tracs_cpu__", False)  # the mark of backbones.cpu_ops' stand-in
    return importlib.util.find_spec(package) is not None


def test_missing_kernels_need_cpu_kernels_opt_in(branch, polaris) -> None:
    from backbones.polaris import PolarisForecaster
    from backbones.upstream import UpstreamError

    package = "mamba_ssm" if polaris.branch == "mamba" else "natten"
    if _real_kernel_installed(package):
        pytest.skip(f"the real {package} is installed")
    with pytest.raises(UpstreamError, match="cpu_kernels: true"):
        PolarisForecaster(upstream_root=str(branch[1]), cpu_kernels=False)


def test_config_builds_the_wrapper(branch, synthetic_root, tmp_path) -> None:
    from backbones.polaris import HOOKS, PolarisAdapter, PolarisForecaster
    from tracs_plugins.lightning.cli import TracsCLI
    from tracs_plugins.lightning.datamodule import AV2DataModule
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    cli = TracsCLI(BackboneWrapper, AV2DataModule, run=False, args=[
        "--config", str(REPO / "configs/backbone/polaris.yaml"), "--data.root", str(synthetic_root),
        "--model.backbone.init_args.upstream_root", str(branch[1]),
        "--model.backbone.init_args.cpu_kernels", "true",
        "--model.backbone.init_args.preprocess_cache_dir", str(tmp_path / "cache"),
        "--tracking.save_dir", str(tmp_path / "runs"), "--tracking.wandb", "false"])
    assert isinstance(cli.model.backbone, PolarisForecaster) and isinstance(cli.model.adapter, PolarisAdapter)
    assert cli.model.hook_paths == HOOKS and cli.model.backbone.num_future_steps == 60
    assert cli.model.backbone.branch == BRANCHES[branch[0]][1]


def test_missing_checkout_is_a_clear_error(monkeypatch, tmp_path) -> None:
    from backbones.polaris import PolarisForecaster, detect_branch
    from backbones.upstream import UpstreamError

    monkeypatch.delenv("TRACS_POLARIS_ROOT", raising=False)
    with pytest.raises(UpstreamError, match="TRACS_POLARIS_ROOT"):
        PolarisForecaster()
    with pytest.raises(UpstreamError, match="is not a LogosRoboticsGroup/Polaris checkout"):
        PolarisForecaster(upstream_root=str(tmp_path))
    (tmp_path / "src" / "model").mkdir(parents=True)
    (tmp_path / "src" / "model" / "model_forecast.py").write_text("import torch\n")
    with pytest.raises(UpstreamError, match="neither branch"):
        detect_branch(tmp_path)


def test_tracs_test_runs_the_callback_end_to_end(branch, real_root, tmp_path) -> None:
    import pandas as pd

    from tracs_plugins.lightning.cli import main

    config = yaml.safe_load((REPO / "configs" / "backbone" / "polaris.yaml").read_text())
    config["trainer"].update(accelerator="cpu", enable_progress_bar=False)
    config["trainer"]["callbacks"][0]["init_args"].update(scoring_workers=0, w=1.0)
    config["model"]["backbone"]["init_args"].update(upstream_root=str(branch[1]), cpu_kernels=True,
                                                    preprocess_cache_dir=str(tmp_path / "pre"))
    config["model"]["allow_random_weights"] = True
    config["data"].update(root=str(real_root), num_workers=0)
    config["tracking"] = {"save_dir": str(tmp_path / "runs"), "wandb": False}
    path = tmp_path / "polaris.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["test", "--config", str(path)]) == 0
    metrics = pd.read_csv(next((tmp_path / "runs").rglob("metrics.csv")))
    assert any(c.startswith("tracs/") for c in metrics.columns)
    assert any(c.startswith("test/minFDE6") for c in metrics.columns)
