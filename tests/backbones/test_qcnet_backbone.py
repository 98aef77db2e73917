"""QCNet through the wrapper, with the real upstream code from $TRACS_QCNET_ROOT (never committed).

Enable: ``git clone https://github.com/ZikangZhou/QCNet && export TRACS_QCNET_ROOT=$PWD/QCNet`` and
``pip install --no-build-isolation torch-scatter torch-cluster`` (docs/backbones.md, "QCNet").
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest
import torch
import yaml
from upstream_helpers import first_batch, wrap

ROOT = os.environ.get("TRACS_QCNET_ROOT")
ENABLE = ("set TRACS_QCNET_ROOT to a ZikangZhou/QCNet checkout to enable (docs/backbones.md, 'QCNet')")
pytestmark = [
    pytest.mark.skipif(not ROOT, reason=ENABLE),
    pytest.mark.skipif(importlib.util.find_spec("torch_cluster") is None
                       or importlib.util.find_spec("torch_scatter") is None,
                       reason="QCNet needs torch-scatter and torch-cluster: pip install --no-build-isolation "
                              "torch-scatter torch-cluster (docs/backbones.md, 'QCNet')"),
]

REPO = Path(__file__).resolve().parents[2]


def _forecaster(seed: int = 0, **kwargs):
    from backbones.qcnet import QCNetForecaster

    torch.manual_seed(seed)
    return QCNetForecaster(**kwargs).eval()




@pytest.fixture(scope="module")
def qcnet():
    return _forecaster()


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory):
    from tracs_plugins.sim import SimConfig, generate_dataset

    cfg = SimConfig.from_dict({
        "root": str(tmp_path_factory.mktemp("sim") / "data"), "num_scenarios": 30, "seed": 5,
        "scenarios_per_episode": 15, "splits": {"train": 0.0, "val": 0.5, "test": 0.5}, "workers": 1,
        "demand": {"agents_per_minute": 120, "duration_s": 60, "warmup_s": 20},
    })
    return generate_dataset(cfg, progress=False)


@pytest.mark.parametrize("source", ["real", "sim"])
def test_forecast_contract(source, qcnet, request) -> None:
    root = request.getfixturevalue("real_root" if source == "real" else "sim_root")
    split = "test" if source == "real" else "val"
    batch = first_batch(root, 1 if source == "real" else 3, split)
    wrapper = wrap(qcnet, "qcnet", allow_random_weights=True)
    with torch.no_grad():
        forecast, _, out = wrapper.forecast(batch)
    b = len(batch["scenario_id"])
    assert forecast.trajectories.shape == (b, 6, 60, 2)
    torch.testing.assert_close(forecast.probabilities.sum(-1), torch.ones(b))
    assert forecast.focal_embedding.shape == (b, 128) and forecast.scene_embedding.shape == (b, 128)
    assert torch.isfinite(forecast.trajectories).all()
    other = forecast.other_agents
    assert other is not None and other.positions.shape[0] == b and other.positions.shape[2:] == (60, 2)
    assert other.valid.any()
    # global frame: QCNet's own input says where the focal agent was last seen, and so does ours
    data = qcnet.make_batch(batch["scenario_dir"])
    focal = data["agent"]["category"] == 3
    torch.testing.assert_close(data["agent"]["position"][focal, 49, :2].double(), batch["history"][:, -1].double(),
                               rtol=0, atol=1e-3)
    # the scene latent is a mean of mode queries over agents; the focal latent one of them
    assert not torch.equal(forecast.focal_embedding, forecast.scene_embedding)


def test_global_frame_inverts_the_upstreams_target_builder(qcnet, sim_root) -> None:
    """Upstream ``TargetBuilder`` maps the observed future into each agent's frame; ours maps it back."""
    from torch_geometric.data import HeteroData

    from backbones.qcnet import QCNET_REPO, agent_frame_to_global
    from backbones.upstream import import_upstream

    transforms = import_upstream(QCNET_REPO, qcnet.root, ["transforms"])["transforms"]
    folder = sorted((sim_root / "val").iterdir())[0]
    class TargetBuilder(transforms.TargetBuilder):  # PyG >= 2.5 makes `forward` abstract; QCNet defines __call__
        def forward(self, data):
            return transforms.TargetBuilder.__call__(self, data)

    data = TargetBuilder(50, 60)(HeteroData(qcnet.training_item(folder, "val")))
    agent = data["agent"]
    local = agent["target"][..., :2].double()[:, None]  # [N, 1, T, 2]
    back = agent_frame_to_global(local, agent["position"].double(), agent["heading"].double(), 50)[:, 0]
    observed = agent["predict_mask"][:, 50:]
    truth = agent["position"][:, 50:, :2].double()
    torch.testing.assert_close(back[observed], truth[observed], rtol=0, atol=1e-5)


def test_hooks_leave_outputs_bit_identical(qcnet, real_root) -> None:
    from backbones.qcnet import HOOKS
    from tracs_plugins.adapters import LatentHooks

    batch = first_batch(real_root, 1, "test")
    data = qcnet.make_batch(batch["scenario_dir"])
    with torch.no_grad():
        plain = qcnet(data.clone())
        hooks = LatentHooks(qcnet, HOOKS)
        try:
            hooked = qcnet(data.clone())
        finally:
            hooks.remove()
    assert set(hooks.outputs) == {"focal_embedding", "scene_embedding"}
    for key in ("loc_refine_pos", "pi", "scale_refine_pos"):
        assert torch.equal(plain[key], hooked[key]), key


@pytest.mark.parametrize("source", ["real", "sim"])
def test_latents_are_the_mode_queries_entering_to_pi(source, qcnet, request) -> None:
    """Table 3's latents: what ``to_pi`` (and the refinement heads) read, captured here by our own pre-hook.

    Focal = the focal row's mean over its K queries; scene = the mean of those over the agents
    that have a row at step 49 (read from the parquet here, independently of the adapter).
    """
    import pyarrow.parquet as pq

    root = request.getfixturevalue("real_root" if source == "real" else "sim_root")
    batch = first_batch(root, 1 if source == "real" else 2, "test")
    wrapper = wrap(qcnet, "qcnet", allow_random_weights=True)
    captured: list[torch.Tensor] = []
    handle = qcnet.decoder.to_pi.register_forward_pre_hook(lambda _m, args: captured.append(args[0].detach()))
    try:
        with torch.no_grad():
            forecast, _, _ = wrapper.forecast(batch)
    finally:
        handle.remove()
    assert len(captured) == 1
    data = qcnet.make_batch(batch["scenario_dir"])
    agent = data["agent"]
    queries = captured[0].mean(dim=1)  # [N, D]
    ids = [i for graph_ids in agent["id"] for i in graph_ids] if isinstance(agent["id"][0], list) else agent["id"]
    for g, folder in enumerate(batch["scenario_dir"]):
        table = pq.read_table(Path(folder) / f"scenario_{Path(folder).name}.parquet").to_pandas()
        now = set(table.loc[table["timestep"] == 49, "track_id"].astype(str))
        rows = torch.nonzero(agent["batch"] == g).squeeze(-1)
        focal = rows[agent["category"][rows] == 3]
        observed = torch.tensor([str(ids[int(r)]) in now for r in rows])
        assert torch.equal(forecast.focal_embedding[g], queries[focal[0]].float())
        torch.testing.assert_close(forecast.scene_embedding[g], queries[rows[observed]].mean(0).float(),
                                   rtol=1e-6, atol=1e-6)


def test_lightning_checkpoint_loads_and_gives_identical_outputs(qcnet, real_root, tmp_path) -> None:
    """A Lightning checkpoint of QCNet's parameter layout (``encoder.``/``decoder.`` keys) loads unchanged."""
    import lightning.pytorch as pl

    class UpstreamLayout(pl.LightningModule):  # QCNet's own module needs torchvision (see the next test)
        def __init__(self, model):
            super().__init__()
            self.encoder, self.decoder = model.encoder, model.decoder

    source = _forecaster(seed=1)
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu")
    trainer.strategy.connect(UpstreamLayout(source))
    ckpt = tmp_path / "qcnet.ckpt"
    trainer.save_checkpoint(ckpt)
    batch = first_batch(real_root, 1, "test")
    loaded = wrap(_forecaster(seed=2), "qcnet", checkpoint_path=str(ckpt))
    reference = wrap(source, "qcnet", allow_random_weights=True)
    with torch.no_grad():
        a, b = loaded.forecast(batch)[0], reference.forecast(batch)[0]
    assert torch.equal(a.trajectories, b.trajectories) and torch.equal(a.probabilities, b.probabilities)


@pytest.mark.skipif(importlib.util.find_spec("torchvision") is None,
                    reason="QCNet's LightningModule imports torchvision (losses/focal_loss.py), which does not "
                           "install beside a CPU torch here; install a matching torchvision to enable")
def test_upstream_lightning_module_checkpoint_loads(real_root, tmp_path) -> None:
    import pytorch_lightning as upstream_pl

    from backbones.qcnet import AV2_REQUIRED, QCNET_REPO, upstream_defaults
    from backbones.upstream import import_upstream, resolve_root, upstream_context

    root = resolve_root(QCNET_REPO, None)
    predictors = import_upstream(QCNET_REPO, root, ["predictors"])["predictors"]
    torch.manual_seed(3)
    hp = {**upstream_defaults(root), **AV2_REQUIRED, "num_historical_steps": 50, "num_future_steps": 60,
          "lr": 5e-4, "weight_decay": 1e-4, "T_max": 64, "submission_dir": str(tmp_path),
          "submission_file_name": "s"}
    with upstream_context(QCNET_REPO, root):  # PyG looks the layers' modules up by name
        module = predictors.QCNet(**hp)
    trainer = upstream_pl.Trainer(logger=False, enable_checkpointing=False, accelerator="cpu")
    trainer.strategy.connect(module)
    ckpt = tmp_path / "upstream.ckpt"
    trainer.save_checkpoint(ckpt)
    batch = first_batch(real_root, 1, "test")
    wrapper = wrap(_forecaster(seed=4), "qcnet", checkpoint_path=str(ckpt))
    data = wrapper.backbone.make_batch(batch["scenario_dir"])
    with torch.no_grad(), upstream_context(QCNET_REPO, root):
        ours, theirs = wrapper.backbone(data.clone()), module.eval()(data.clone())
    assert torch.equal(ours["loc_refine_pos"], theirs["loc_refine_pos"]) and torch.equal(ours["pi"], theirs["pi"])


def test_preprocessing_is_cached_per_scenario(sim_root, tmp_path) -> None:
    model = _forecaster(preprocess_cache_dir=str(tmp_path / "pre"))
    folders = [str(p) for p in sorted((sim_root / "val").iterdir())[:2]]
    model.make_batch(folders)
    model.make_batch(folders)
    assert model.preprocess_cache.misses == 2
    fresh = _forecaster(preprocess_cache_dir=str(tmp_path / "pre"))  # a new process: read from disk
    fresh.make_batch(folders)
    assert fresh.preprocess_cache.misses == 0
    assert len(list((tmp_path / "pre").rglob("*.pt"))) == 2


def test_a_relative_scenario_folder_gives_the_same_input(qcnet, sim_root, monkeypatch) -> None:
    """The upstream joins raw_dir with the map path its glob returns: a relative folder must not double."""
    folder = sorted((sim_root / "val").iterdir())[0]
    absolute = qcnet.preprocess(folder)
    monkeypatch.chdir(sim_root)
    relative = _forecaster().preprocess(Path("val") / folder.name)  # a fresh model: nothing cached
    for key in ("position", "heading", "valid_mask"):
        assert torch.equal(relative["agent"][key], absolute["agent"][key]), key
    assert torch.equal(relative["map_point"]["position"], absolute["map_point"]["position"])


def test_missing_checkout_is_a_clear_error(monkeypatch, tmp_path) -> None:
    from backbones.qcnet import QCNetForecaster
    from backbones.upstream import UpstreamError

    monkeypatch.delenv("TRACS_QCNET_ROOT")
    with pytest.raises(UpstreamError, match="TRACS_QCNET_ROOT"):
        QCNetForecaster()
    with pytest.raises(UpstreamError, match="is not a ZikangZhou/QCNet checkout"):
        QCNetForecaster(upstream_root=str(tmp_path))


def _cli_config(tmp_path: Path, root: Path, **data) -> Path:
    config = yaml.safe_load((REPO / "configs" / "backbone" / "qcnet.yaml").read_text())
    config["trainer"].update(accelerator="cpu", enable_progress_bar=False)
    config["trainer"]["callbacks"][0]["init_args"].update(scoring_workers=0, w=1.0)
    config["model"]["backbone"]["init_args"]["preprocess_cache_dir"] = str(tmp_path / "pre")
    config["model"]["allow_random_weights"] = True
    config["data"].update(root=str(root), num_workers=0, **data)
    config["tracking"] = {"save_dir": str(tmp_path / "runs"), "wandb": False}
    path = tmp_path / "qcnet.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.mark.parametrize("source", ["real", "sim"])
def test_tracs_test_runs_the_callback_end_to_end(source, tmp_path, request) -> None:
    import pandas as pd

    from tracs_plugins.lightning.cli import main

    root = request.getfixturevalue("real_root" if source == "real" else "sim_root")
    config = _cli_config(tmp_path, root, test_subset=None if source == "real" else 4)
    assert main(["test", "--config", str(config)]) == 0
    results = list((tmp_path / "runs").rglob("tracs/*scenarios*.csv")) or list((tmp_path / "runs").rglob("*.csv"))
    assert results
    metrics = pd.read_csv(next((tmp_path / "runs").rglob("metrics.csv")))
    assert any(c.startswith("tracs/") for c in metrics.columns)


def test_predict_cache_trains_the_trust_head(sim_root, tmp_path) -> None:
    from tracs_plugins.lightning.cli import main
    from tracs_plugins.lightning.trust_cli import main as trust_main

    config = _cli_config(tmp_path, sim_root)
    for split in ("val", "test"):
        overlay = tmp_path / f"predict_{split}.yaml"
        overlay.write_text(yaml.safe_dump({
            "trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.PredictionCacheWriter",
                                       "init_args": {"cache_dir": str(tmp_path / "cache" / split)}}]},
            "data": {"predict_split": split}}))
        assert main(["predict", "--config", str(config), "--config", str(overlay)]) == 0
    manifest = yaml.safe_load((tmp_path / "cache" / "val" / "manifest.json").read_text())
    assert manifest["latent_dim"] == 128 and manifest["backbone"].endswith("QCNetForecaster")
    trust = tmp_path / "trust.yaml"
    trust.write_text(yaml.safe_dump({"max_epochs": 2, "batch_size": 8, "grid_size": 20}))
    rc = trust_main(["fit", "--val-cache", str(tmp_path / "cache" / "val"), "--test-cache",
                     str(tmp_path / "cache" / "test"), "--data-root", str(sim_root), "--rules", "all",
                     "--out", str(tmp_path / "trust"), "--config", str(trust), "--scoring-workers", "0"])
    assert rc == 0
    assert (tmp_path / "trust" / "trust_head.ckpt").is_file()
