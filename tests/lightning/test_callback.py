"""TraCSCallback in ``trainer.test``: files, logged metrics, and its numbers by an independent route.

The expected values never come from the functions the callback calls: metrics from av2's own
per-mode functions, eq. 4 written out in NumPy, eq. 3 from a program whose P(C | x_t) is a
closed form of the candidate states.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger
from tracs_standins import ToyForecaster

from tracs_plugins.lightning.callback import TraCSCallback
from tracs_plugins.lightning.datamodule import AV2DataModule
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RunResult

REPO = Path(__file__).resolve().parents[2]
RULES = REPO / "tracs_plugins" / "resources" / "rules" / "all.resin"
assert RULES.is_file(), f"the shipped rules are part of the package: {RULES}"
#: eq. 3's clamp of P(C) before the log (the callback's default).
EPS = 1e-6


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


def _av2_metrics(traj: np.ndarray, probs: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """One scenario's AV2 metrics at k = 1 and 6 from av2's own per-mode functions (the reference route).

    AV2 conventions: the k most probable modes; among them the best by endpoint error; its ADE
    and FDE, missed at > 2 m, and the Brier terms (1 - p)^2 of that mode.
    """
    from av2.datasets.motion_forecasting.eval import metrics as av2

    out = {}
    for k in (1, 6):
        top = np.argsort(-probs, kind="stable")[:k]
        fde = av2.compute_fde(traj[top], gt)
        best = int(np.argmin(fde))
        ade = av2.compute_ade(traj[top], gt)
        b_ade = av2.compute_brier_ade(traj[top], gt, probs[top])
        b_fde = av2.compute_brier_fde(traj[top], gt, probs[top])
        missed = av2.compute_is_missed_prediction(traj[top], gt, miss_threshold_m=2.0)
        out.update({f"minADE{k}": ade[best], f"minFDE{k}": fde[best], f"MR{k}": float(missed[best]),
                    f"bMinADE{k}": b_ade[best], f"bMinFDE{k}": b_fde[best]})
    return out


def _expected(dm: AV2DataModule, model: ToyForecaster) -> dict[str, dict[str, object]]:
    """Per scenario: the backbone's trajectories, probabilities and future, straight from the model."""
    out: dict[str, dict[str, object]] = {}
    for batch in dm.test_dataloader():
        forecast, truth = model.forecast(batch)
        p = forecast.probabilities.double().numpy()
        for i, sid in enumerate(forecast.scenario_id):
            out[sid] = {"traj": forecast.trajectories[i].double().numpy(), "p": p[i] / p[i].sum(),
                        "gt": truth.positions[i].double().numpy(), "cls": int(forecast.agent_class[i])}
    return out


def _log_linear_pool(p_base: np.ndarray, p_symbolic: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Eq. 4 written out: p ∝ exp(log p_neural + w (log p_symbolic - log(1/K)))."""
    k = p_base.shape[1]
    logits = np.log(p_base) + w[:, None] * (np.log(p_symbolic) - np.log(1.0 / k))
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def test_callback_writes_results_and_matches_an_independent_computation(tmp_path: Path, synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=3)
    model = ToyForecaster()
    cb = TraCSCallback(rules=str(RULES), w=1.0, output_dir=str(tmp_path / "tracs"), write_submission=True)
    _trainer(tmp_path, cb).test(model, datamodule=dm, verbose=False)

    out = tmp_path / "tracs"
    for name in ("results.parquet", "result.json", "metrics.csv", "run_info.json", "submission.parquet",
                 "table1.md", "table1.csv", "table1.tex"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == ["delta_by_class.png", "tail_risk.png"]

    results = ScenarioResults.read_parquet(out / "results.parquet")
    ids = dm.scenario_ids("test")
    assert sorted(results["scenario_id"].tolist()) == sorted(ids)
    expected = _expected(dm, model)
    rows = [expected[s] for s in results["scenario_id"]]

    # the Base arm is the backbone's own probabilities; eq. 4 holds row by row
    np.testing.assert_allclose(results["p_base"], np.stack([r["p"] for r in rows]), rtol=1e-6)
    np.testing.assert_allclose(results["p_symbolic"].sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(results["p_fused"], _log_linear_pool(results["p_base"], results["p_symbolic"],
                                                                    results["gate"]), rtol=1e-9, atol=1e-12)
    # every per-scenario metric of both arms against av2's functions
    for arm, probs in (("base", results["p_base"]), ("tracs", results["p_fused"])):
        for i, r in enumerate(rows):
            for name, value in _av2_metrics(r["traj"], probs[i], r["gt"]).items():
                assert results[f"{arm}_{name}"][i] == pytest.approx(value, rel=1e-6, abs=1e-9), (arm, name, i)

    metrics = RunResult.read(out / "result.json").flat()
    assert metrics["count/overall"] == len(ids)
    for arm in ("base", "tracs"):
        assert metrics[f"{arm}/bMinADE1/overall"] == pytest.approx(float(results[f"{arm}_bMinADE1"].mean()), rel=1e-12)
    # re-weighting moves only probabilities: the k=6 geometric metrics cannot change
    assert metrics["base/minADE6/overall"] == metrics["tracs/minADE6/overall"]
    assert metrics["gate_rate/overall"] == 1.0
    # logged to the Lightning loggers as well
    assert set(metrics) == set(cb.metrics)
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


#: P(C | x_t) is a closed form of the state's speed: 0.9 below 20 km/h, 0.3 at or above.
SPEED_RULE = """
speed <- source("/sensors/speed", Number).
slow <- P(0.9) if speed < 20.
slow <- P(0.3) if speed >= 20.
slow -> target("/landscape").
"""


def test_trajectory_scores_are_eq3_of_the_states_compliance(tmp_path: Path, synthetic_root: Path) -> None:
    """Eq. 3 end to end with a program whose P(C | x_t) is known in closed form (speed from the states)."""
    rules = tmp_path / "speed.resin"
    rules.write_text(SPEED_RULE)
    dm = AV2DataModule(synthetic_root, batch_size=4)
    model = ToyForecaster()
    cb = TraCSCallback(rules=str(rules), w=1.0, output_dir=str(tmp_path / "o"), plots=False)
    _trainer(tmp_path, cb).test(model, datamodule=dm, verbose=False)
    results = cb.results
    assert results is not None
    for batch in dm.test_dataloader():
        forecast, _ = model.forecast(batch)
        history = batch["history"].double().numpy()
        for i, sid in enumerate(forecast.scenario_id):
            traj = forecast.trajectories[i].double().numpy()  # [K, T, 2]
            joined = np.concatenate([np.repeat(history[i, -1:][None], traj.shape[0], 0), traj], axis=1)
            speed_kmh = np.linalg.norm(np.diff(joined, axis=1), axis=-1) / dm.dt * 3.6  # backward difference
            p_state = np.where(speed_kmh < 20.0, 0.9, 0.3)
            score = np.exp(np.log(np.clip(p_state, EPS, 1.0)).mean(axis=1))  # geometric mean over time
            row = int(np.flatnonzero(results["scenario_id"] == sid)[0])
            np.testing.assert_allclose(results["p_symbolic"][row], score / score.sum(), rtol=1e-9)
            np.testing.assert_allclose(results["min_point_probability"][row], p_state.min(axis=1), rtol=1e-12)
    assert len(np.unique(np.round(results["p_symbolic"], 6))) > 1  # both branches of the rule were hit


def test_zero_weight_leaves_every_metric_unchanged(tmp_path: Path, synthetic_root: Path) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=4)
    cb = TraCSCallback(rules=str(RULES), w=0.0, output_dir=str(tmp_path / "out"), plots=False)
    _trainer(tmp_path, cb).test(ToyForecaster(), datamodule=dm, verbose=False)
    for key, value in cb.metrics.items():
        if key.startswith("base/"):
            other = cb.metrics["tracs/" + key[len("base/") :]]
            assert value == pytest.approx(other, rel=1e-12, nan_ok=True), key
    assert cb.metrics["gate_rate/overall"] == 0.0


def test_real_scenario_with_wandb_offline(tmp_path: Path, real_root: Path, monkeypatch) -> None:
    from lightning.pytorch.loggers import WandbLogger

    monkeypatch.setenv("WANDB_MODE", "offline")
    dm = AV2DataModule(real_root, batch_size=1)
    cb = TraCSCallback(rules=str(RULES), w=1.0)
    wandb_logger = WandbLogger(save_dir=str(tmp_path), offline=True, project="tracs-test")
    loggers = [CSVLogger(tmp_path / "logs", name="csv"), wandb_logger]
    from backbones.reference import HOOKS, ReferenceForecaster
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    model = BackboneWrapper(ReferenceForecaster(hidden_dim=32), hooks=HOOKS, allow_random_weights=True)  # untrained
    _trainer(tmp_path, cb, loggers).test(model, datamodule=dm, verbose=False)
    import wandb

    wandb.finish()
    assert cb.output_path is not None and (cb.output_path / "result.json").is_file()
    assert cb.metrics["count/overall"] == 1.0
    assert math.isfinite(cb.metrics["tracs/bMinADE1/overall"]) and len(cb.results["p_fused"][0]) == 6
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert runs, f"no offline wandb run under {tmp_path / 'wandb'}"
    assert any(p.suffix == ".wandb" for p in runs[0].iterdir())
    # the run's settings are the trackers' hyper-parameters, and Table 1 is logged as a table
    import yaml

    hparams = yaml.load(next((tmp_path / "logs" / "csv").rglob("hparams.yaml")).read_text(),
                        Loader=yaml.UnsafeLoader)  # our own file; the wrapper's hparams hold tuples
    assert hparams["tracs.rules"] and hparams["tracs.eps"] == cb.eps and "tracs.starmap.num_samples" in hparams
    assert hparams["tracs.backbone"] and hparams["tracs.metric_convention"] == cb.metric_convention
    assert hparams["tracs.scoring.rules_digest"] == cb.result.scoring["rules_digest"]  # the typed result's spec
    record = next(p for p in runs[0].iterdir() if p.suffix == ".wandb").read_bytes()  # offline: config in the log
    assert b"tracs.starmap.num_samples" in record and b"tracs.backbone" in record
    assert b"tracs.scoring.rules_digest" in record and b"tracs/tracs/bMinADE1/overall" in record
    assert list(runs[0].rglob("*table1*.table.json")), "Table 1 was not logged as a wandb table"


def test_bad_configuration_fails_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="rules file"):
        TraCSCallback(rules=str(tmp_path / "missing.resin"))
    with pytest.raises(ValueError, match="not both"):
        TraCSCallback(rules=str(RULES), w=1.0, trust_checkpoint=str(RULES))
    with pytest.raises(ValueError, match="theta"):
        TraCSCallback(rules=str(RULES), theta=0.5)
    with pytest.raises(FileNotFoundError, match="trust_checkpoint"):
        TraCSCallback(rules=str(RULES), trust_checkpoint=str(tmp_path / "nope.ckpt"))
    with pytest.raises(ValueError, match="scoring_workers"):
        TraCSCallback(rules=str(RULES), scoring_workers=-1)
    with pytest.raises(FileNotFoundError, match="data_root"):
        TraCSCallback(rules=str(RULES), data_root=str(tmp_path / "nowhere"))


def test_wrong_test_step_output_is_named(tmp_path: Path, synthetic_root: Path) -> None:
    class Bad(ToyForecaster):
        def test_step(self, batch, batch_idx):  # noqa: ANN001, ANN201
            return {"loss": torch.zeros(())}

    cb = TraCSCallback(rules=str(RULES), w=1.0, output_dir=str(tmp_path / "o"))
    with pytest.raises(TypeError, match="BackboneWrapper"):
        _trainer(tmp_path, cb).test(Bad(), datamodule=AV2DataModule(synthetic_root, batch_size=4), verbose=False)


def test_state_key_and_state_dict_roundtrip() -> None:
    a = TraCSCallback(rules=str(RULES), w=1.0)
    b = TraCSCallback(rules=str(RULES), w=0.5)
    assert a.state_key != b.state_key
    rows = ScenarioResults({"scenario_id": np.array(["s1"], dtype=object), "gate": np.array([1.0])})
    a._parts = [rows]
    state = a.state_dict()
    c = TraCSCallback(rules=str(RULES), w=1.0)
    c.load_state_dict(state)
    assert ScenarioResults.concat(c._parts)["scenario_id"].tolist() == ["s1"]
    c.load_state_dict({})  # tolerant of missing keys
    assert c._parts == []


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
  allow_random_weights: true
data:
  root: {synthetic_root}
  batch_size: 4
tracking:
  save_dir: {tmp_path / "runs"}
  wandb: false
"""
    )
    assert cli_main(["test", "--config", str(config)]) == 0
    metrics = RunResult.read(out / "result.json").flat()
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


def test_trust_gate_decides_per_scenario(tmp_path: Path, synthetic_root: Path) -> None:
    from tracs_plugins.trust.gate import TrustGate

    ckpt = _gate_checkpoint(tmp_path / "trust_head.ckpt", latent_dim=2, theta=0.5)
    dm = AV2DataModule(synthetic_root, batch_size=4)

    def run(theta: float | None) -> ScenarioResults:
        cb = TraCSCallback(rules=str(RULES), trust_checkpoint=str(ckpt), theta=theta,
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


def test_split_without_ground_truth(tmp_path: Path, synthetic_root: Path) -> None:
    """AV2's real test split has no futures: scores, gates and the submission, but no metrics."""

    class NoTruth(ToyForecaster):
        def test_step(self, batch, batch_idx):  # noqa: ANN001, ANN201
            out = super().test_step(batch, batch_idx)
            return {**out, "truth": None}

    out = tmp_path / "o"
    cb = TraCSCallback(rules=str(RULES), w=1.0, output_dir=str(out), write_submission=True)
    _trainer(tmp_path, cb).test(NoTruth(), datamodule=AV2DataModule(synthetic_root, batch_size=4), verbose=False)
    assert cb.metrics["count/overall"] == len(cb.results)
    assert not any(k.startswith(("base/", "tracs/")) for k in cb.metrics)
    assert (out / "submission.parquet").is_file() and not (out / "table1.md").exists()
    assert list((out / "plots").glob("*.png")) == []
