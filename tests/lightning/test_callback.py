"""TraCSCallback in ``trainer.test``: files, logged metrics, exactness against a direct computation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger
from tracs_standins import StandinScorer, ToyForecaster, have_real_scorer

from tracs_plugins.lightning import postprocess
from tracs_plugins.lightning.callback import TraCSCallback
from tracs_plugins.lightning.datamodule import AV2DataModule
from tracs_plugins.lightning.results import ScenarioResults

REPO = Path(__file__).resolve().parents[2]
RULES = REPO / "configs" / "rules" / "all.resin"


@pytest.fixture
def rules_file(tmp_path: Path) -> Path:
    """The project's rules when they exist, else a one-line program (only its path is checked then)."""
    if RULES.is_file():
        return RULES
    path = tmp_path / "ok.resin"
    path.write_text("ok.\n")
    return path


@pytest.fixture
def scorer(monkeypatch: pytest.MonkeyPatch):
    """The real scorer where it exists; the stand-in otherwise."""
    if have_real_scorer() and RULES.is_file():
        return None
    monkeypatch.setattr(postprocess, "_make_scorer", lambda spec: StandinScorer())
    return StandinScorer()


def _trainer(tmp_path: Path, callback: TraCSCallback, loggers: list | None = None) -> pl.Trainer:
    return pl.Trainer(
        accelerator="cpu",
        devices=1,
        logger=loggers if loggers is not None else [CSVLogger(tmp_path / "logs", name="csv")],
        callbacks=[callback],
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )


def _direct(dm: AV2DataModule, model: ToyForecaster, w: float) -> dict[str, np.ndarray]:
    """Base and fused bMinADE1 per scenario computed without the callback."""
    from tracs_plugins.lightning.postprocess import ScoringSpec, SymbolicStage
    from tracs_plugins.metrics.functional import forecast_metrics
    from tracs_plugins.scoring import fuse

    stage = SymbolicStage(ScoringSpec((str(RULES),)), scorer=postprocess._make_scorer(ScoringSpec((str(RULES),))))
    out: dict[str, list] = {"scenario_id": [], "base": [], "tracs": []}
    for batch in dm.test_dataloader():
        forecast, truth = model.forecast(batch)
        scenes = [dm.scene(s, "test") for s in forecast.scenario_id]
        sym = stage.run(scenes, forecast).symbolic
        p = forecast.probabilities.double()
        p = p / p.sum(-1, keepdim=True)
        fused = fuse(p, torch.from_numpy(sym), w)
        traj, gt = forecast.trajectories.double(), truth.positions.double()
        out["scenario_id"] += forecast.scenario_id
        out["base"].append(forecast_metrics(traj, p, gt, 1, on_unnormalized="renormalize")["brier_minADE"].numpy())
        out["tracs"].append(forecast_metrics(traj, fused, gt, 1, on_unnormalized="renormalize")["brier_minADE"].numpy())
    return {"scenario_id": np.array(out["scenario_id"]), "base": np.concatenate(out["base"]), "tracs": np.concatenate(out["tracs"])}


def test_callback_writes_results_and_matches_direct_computation(
    tmp_path: Path, synthetic_root: Path, rules_file: Path, scorer
) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=3)
    model = ToyForecaster()
    cb = TraCSCallback(rules=str(rules_file), w=1.0, output_dir=str(tmp_path / "tracs"), write_submission=True)
    _trainer(tmp_path, cb).test(model, datamodule=dm, verbose=False)

    out = tmp_path / "tracs"
    for name in ("results.parquet", "metrics.json", "metrics.csv", "run_info.json", "submission.parquet"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["delta_by_class.png", "tail_risk.png"]

    results = ScenarioResults.read_parquet(out / "results.parquet")
    ids = dm.scenario_ids("test")
    assert sorted(results["scenario_id"].tolist()) == sorted(ids)
    np.testing.assert_allclose(results["p_fused"].sum(axis=1), 1.0, atol=1e-9)

    direct = _direct(dm, model, w=1.0)
    order = np.argsort(direct["scenario_id"])
    np.testing.assert_allclose(results["base_bMinADE1"], direct["base"][order], rtol=1e-9)
    np.testing.assert_allclose(results["tracs_bMinADE1"], direct["tracs"][order], rtol=1e-9)

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["count/overall"] == len(ids)
    assert math.isclose(metrics["base/bMinADE1/overall"], float(direct["base"].mean()), rel_tol=1e-9)
    assert math.isclose(metrics["tracs/bMinADE1/overall"], float(direct["tracs"].mean()), rel_tol=1e-9)
    # Base arm equals the metrics module's torchmetrics class accumulated over the same forecasts
    from tracs_plugins.metrics import ForecastMetrics

    reference = ForecastMetrics(ks=(1, 6), on_unnormalized="renormalize")
    for batch in dm.test_dataloader():
        forecast, truth = model.forecast(batch)
        reference.update(forecast.trajectories.double(), forecast.probabilities.double(), truth, forecast.agent_class)
    for key, value in reference.compute().items():
        assert metrics[f"base/{key}"] == pytest.approx(float(value), rel=1e-6, nan_ok=True) or (
            metrics[f"base/{key}"] is None and math.isnan(float(value))
        ), key
    # re-weighting moves only probabilities: the k=6 geometric metrics cannot change
    assert metrics["base/minADE6/overall"] == metrics["tracs/minADE6/overall"]
    assert metrics["gate_rate/overall"] == 1.0
    # logged to the Lightning loggers as well
    logged = cb.metrics
    assert set(metrics) == set(logged)
    csv = (tmp_path / "logs" / "csv" / "version_0" / "metrics.csv").read_text().splitlines()[0]
    assert "tracs/base/bMinADE1/overall" in csv.split(",")

    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    sub = ChallengeSubmission.from_parquet(out / "submission.parquet")
    assert sorted(sub.predictions) == sorted(ids)
    sid = results["scenario_id"][0]
    probs, trajs = sub.predictions[sid]
    # av2 stores the modes sorted by probability: compare as sets of (probability, endpoint)
    order = np.argsort(-results["p_fused"][0], kind="stable")
    np.testing.assert_allclose(probs, results["p_fused"][0][order], atol=1e-6)
    assert trajs[results["track_id"][0]].shape == (6, 60, 2)


def test_zero_weight_leaves_every_metric_unchanged(tmp_path: Path, synthetic_root: Path, rules_file: Path, scorer) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=4)
    cb = TraCSCallback(rules=str(rules_file), w=0.0, output_dir=str(tmp_path / "out"), plots=False)
    _trainer(tmp_path, cb).test(ToyForecaster(), datamodule=dm, verbose=False)
    for key, value in cb.metrics.items():
        if key.startswith("base/"):
            other = cb.metrics["tracs/" + key[len("base/") :]]
            assert value == pytest.approx(other, rel=1e-12, nan_ok=True), key
    assert cb.metrics["gate_rate/overall"] == 0.0


def test_real_scenario_with_wandb_offline(tmp_path: Path, real_root: Path, rules_file: Path, scorer, monkeypatch) -> None:
    from lightning.pytorch.loggers import WandbLogger

    monkeypatch.setenv("WANDB_MODE", "offline")
    dm = AV2DataModule(real_root, batch_size=1)
    cb = TraCSCallback(rules=str(rules_file), w=1.0)
    wandb_logger = WandbLogger(save_dir=str(tmp_path), offline=True, project="tracs-test")
    loggers = [CSVLogger(tmp_path / "logs", name="csv"), wandb_logger]
    from backbones.reference import HOOKS, ReferenceForecaster
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    model = BackboneWrapper(ReferenceForecaster(hidden_dim=32), hooks=HOOKS)  # the real wrapper, untrained
    _trainer(tmp_path, cb, loggers).test(model, datamodule=dm, verbose=False)
    import wandb

    wandb.finish()
    assert cb.output_path is not None and (cb.output_path / "metrics.json").is_file()
    assert cb.metrics["count/overall"] == 1.0
    assert math.isfinite(cb.metrics["tracs/bMinADE1/overall"]) and len(cb.results["p_fused"][0]) == 6
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert runs, f"no offline wandb run under {tmp_path / 'wandb'}"
    assert any(p.suffix == ".wandb" for p in runs[0].iterdir())


def test_bad_configuration_fails_before_any_work(tmp_path: Path, rules_file: Path) -> None:
    with pytest.raises(FileNotFoundError, match="rules file"):
        TraCSCallback(rules=str(tmp_path / "missing.resin"))
    with pytest.raises(ValueError, match="not both"):
        TraCSCallback(rules=str(rules_file), w=1.0, trust_checkpoint=str(rules_file))
    with pytest.raises(ValueError, match="theta"):
        TraCSCallback(rules=str(rules_file), theta=0.5)
    with pytest.raises(FileNotFoundError, match="trust_checkpoint"):
        TraCSCallback(rules=str(rules_file), trust_checkpoint=str(tmp_path / "nope.ckpt"))
    with pytest.raises(ValueError, match="scoring_workers"):
        TraCSCallback(rules=str(rules_file), scoring_workers=-1)
    with pytest.raises(FileNotFoundError, match="data_root"):
        TraCSCallback(rules=str(rules_file), data_root=str(tmp_path / "nowhere"))


def test_wrong_test_step_output_is_named(tmp_path: Path, synthetic_root: Path, rules_file: Path, scorer) -> None:
    class Bad(ToyForecaster):
        def test_step(self, batch, batch_idx):  # noqa: ANN001, ANN201
            return {"loss": torch.zeros(())}

    cb = TraCSCallback(rules=str(rules_file), w=1.0, output_dir=str(tmp_path / "o"))
    with pytest.raises(TypeError, match="BackboneWrapper"):
        _trainer(tmp_path, cb).test(Bad(), datamodule=AV2DataModule(synthetic_root, batch_size=4), verbose=False)


def test_state_key_and_state_dict_roundtrip(rules_file: Path) -> None:
    a = TraCSCallback(rules=str(rules_file), w=1.0)
    b = TraCSCallback(rules=str(rules_file), w=0.5)
    assert a.state_key != b.state_key
    rows = ScenarioResults({"scenario_id": np.array(["s1"], dtype=object), "gate": np.array([1.0])})
    a._parts = [rows]
    state = a.state_dict()
    c = TraCSCallback(rules=str(rules_file), w=1.0)
    c.load_state_dict(state)
    assert ScenarioResults.concat(c._parts)["scenario_id"].tolist() == ["s1"]
    c.load_state_dict({})  # tolerant of missing keys
    assert c._parts == []


@pytest.mark.skipif(not (have_real_scorer() and RULES.is_file()), reason="needs the real scorer (worker processes)")
def test_worker_processes_give_the_inline_results(tmp_path: Path, synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=4)
    runs = {}
    for workers in (0, 1, 2):  # 2: every batch is split into one job per worker and gathered in order
        cb = TraCSCallback(rules=str(RULES), w=1.0, output_dir=str(tmp_path / f"w{workers}"), plots=False,
                           scoring_workers=workers)
        _trainer(tmp_path / f"t{workers}", cb).test(ToyForecaster(), datamodule=dm, verbose=False)
        runs[workers] = cb.results
    for workers in (1, 2):
        np.testing.assert_array_equal(runs[0]["scenario_id"], runs[workers]["scenario_id"])
        np.testing.assert_allclose(runs[0]["p_fused"], runs[workers]["p_fused"], rtol=1e-12)


def test_split_batch_parts_are_gathered_in_order_or_fail() -> None:
    """A batch scored as several worker jobs comes back as one batch, rows in submission order."""
    from concurrent.futures import Future

    from tracs_plugins.lightning.postprocess import SymbolicBatch, _gather, _slice_arrays

    def batch(rows: list[float]) -> SymbolicBatch:
        r = np.asarray(rows)
        return SymbolicBatch(np.stack([r, 1 - r], 1), np.stack([r, r], 1), np.stack([r, r], 1))

    parts = [Future(), Future(), Future()]
    out = _gather(parts)
    parts[2].set_result(batch([0.5]))  # later parts may finish first
    parts[0].set_result(batch([0.1, 0.2]))
    assert not out.done()
    parts[1].set_result(batch([0.3]))
    np.testing.assert_array_equal(out.result().symbolic[:, 0], [0.1, 0.2, 0.3, 0.5])
    failing = [Future(), Future()]
    out = _gather(failing)
    failing[0].set_result(batch([0.1]))
    failing[1].set_exception(RuntimeError("worker died"))
    with pytest.raises(RuntimeError, match="worker died"):
        out.result()
    arrays = {"scenario_id": ["a", "b", "c"], "trajectories": np.arange(3), "other_agents": (np.arange(3), np.arange(3))}
    part = _slice_arrays(arrays, slice(1, 3))
    assert part["scenario_id"] == ["b", "c"] and part["trajectories"].tolist() == [1, 2]
    assert [a.tolist() for a in part["other_agents"]] == [[1, 2], [1, 2]]


def test_yaml_form_through_lightning_cli(tmp_path: Path, synthetic_root: Path) -> None:
    """``tracs test --config`` with the callback in ``trainer.callbacks`` (jsonargparse class_path form)."""
    from tracs_plugins.lightning.cli import main as cli_main

    out = tmp_path / "tracs"
    config = tmp_path / "test.yaml"
    config.write_text(
        f"""
trainer:
  accelerator: cpu
  devices: 1
  enable_progress_bar: false
  callbacks:
    - class_path: tracs_plugins.lightning.callback.TraCSCallback
      init_args:
        rules: {RULES}
        w: 1.0
        output_dir: {out}
        ks: [1, 6]
        plots: false
model:
  backbone:
    class_path: backbones.reference.ReferenceForecaster
    init_args: {{hidden_dim: 32}}
  hooks: {{focal_embedding: focal_head_in, scene_embedding: scene_pool, mode_logits: mode_head}}
data:
  root: {synthetic_root}
  batch_size: 4
tracking:
  save_dir: {tmp_path / "runs"}
  wandb: false
"""
    )
    assert cli_main(["test", "--config", str(config)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["count/overall"] == len(AV2DataModule(synthetic_root).scenario_ids("test"))
    assert (out / "table1.md").is_file() and (out / "results.parquet").is_file()


def _gate_checkpoint(path: Path, latent_dim: int, theta: float) -> Path:
    """A trust-gate checkpoint in the layout `tracs trust fit` writes (random head weights)."""
    from tracs_plugins.trust.features import TRUST_FEATURE_NAMES
    from tracs_plugins.trust.gate import GATE_KEY
    from tracs_plugins.trust.network import TrustHead

    torch.manual_seed(0)
    head = TrustHead(latent_dim=latent_dim)
    hp = {"num_features": len(TRUST_FEATURE_NAMES), "latent_dim": latent_dim, "embedding_dim": 32,
          "hidden": [128, 64], "embedding_dropout": 0.5, "trunk_dropout": [0.3, 0.2]}
    torch.save({"state_dict": {f"head.{k}": v for k, v in head.state_dict().items()}, "hyper_parameters": hp,
                GATE_KEY: {"theta": theta, "policy": "binary", "feature_names": list(TRUST_FEATURE_NAMES)}}, path)
    return path


def test_trust_gate_decides_per_scenario(tmp_path: Path, synthetic_root: Path, rules_file: Path, scorer) -> None:
    from tracs_plugins.trust.gate import TrustGate

    ckpt = _gate_checkpoint(tmp_path / "trust_head.ckpt", latent_dim=2, theta=0.5)
    dm = AV2DataModule(synthetic_root, batch_size=4)

    def run(theta: float | None) -> ScenarioResults:
        cb = TraCSCallback(rules=str(rules_file), trust_checkpoint=str(ckpt), theta=theta,
                           output_dir=str(tmp_path / f"out{theta}"), plots=False)
        _trainer(tmp_path, cb).test(ToyForecaster(), datamodule=dm, verbose=False)
        return cb.results

    open_gate = run(0.0)  # theta override 0: every scenario fused
    assert np.all(open_gate["gate"] == 1.0)
    assert np.all((open_gate["trust"] >= 0) & (open_gate["trust"] <= 1))
    theta = float(np.median(open_gate["trust"]))
    rows = run(theta)
    np.testing.assert_allclose(rows["trust"], open_gate["trust"], rtol=1e-6)
    np.testing.assert_array_equal(rows["gate"], (rows["trust"] >= theta).astype(float))
    closed = rows["gate"] == 0
    assert closed.any() and (~closed).any()
    np.testing.assert_allclose(rows["p_fused"][closed], rows["p_base"][closed], atol=1e-12)
    np.testing.assert_allclose(rows["tracs_bMinADE1"][closed], rows["base_bMinADE1"][closed], atol=1e-12)
    np.testing.assert_allclose(rows["p_fused"][~closed], open_gate["p_fused"][~closed], rtol=1e-9)
    assert TrustGate.from_checkpoint(ckpt).theta == 0.5  # the override did not touch the file
    info = json.loads((tmp_path / "out0.0" / "run_info.json").read_text())
    assert info["theta"] == 0.0 and info["trust_checkpoint"] == str(ckpt)


def test_split_without_ground_truth(tmp_path: Path, synthetic_root: Path, rules_file: Path, scorer) -> None:
    """AV2's real test split has no futures: scores, gates and the submission, but no metrics."""

    class NoTruth(ToyForecaster):
        def test_step(self, batch, batch_idx):  # noqa: ANN001, ANN201
            out = super().test_step(batch, batch_idx)
            return {**out, "truth": None}

    out = tmp_path / "o"
    cb = TraCSCallback(rules=str(rules_file), w=1.0, output_dir=str(out), write_submission=True)
    _trainer(tmp_path, cb).test(NoTruth(), datamodule=AV2DataModule(synthetic_root, batch_size=4), verbose=False)
    assert cb.metrics["count/overall"] == len(cb.results)
    assert not any(k.startswith(("base/", "tracs/")) for k in cb.metrics)
    assert (out / "submission.parquet").is_file() and not (out / "table1.md").exists()
    assert list((out / "plots").glob("*.png")) == []
