"""Fitting end to end on synthetic caches: outputs, checkpoint, determinism, bad input."""

from __future__ import annotations

import io
import json

import pytest
import torch

from tracs_plugins.cache import CacheError, load_cache
from tracs_plugins.files import atomic_write_bytes
from tracs_plugins.lightning.trust_cli import main
from tracs_plugins.lightning.trust_fit import fit_trust
from tracs_plugins.lightning.trust_module import split_folds
from tracs_plugins.trust.config import DEFAULT_THRESHOLDS, TrustConfig
from tracs_plugins.trust.features import TRUST_FEATURE_NAMES, TrustInputError
from tracs_plugins.trust.gate import GATE_KEY, TrustGate
from tracs_plugins.trust.inputs import join_inputs, load_symbolic_file


def test_paper_defaults():
    c = TrustConfig()
    assert (c.lr, c.weight_decay, c.batch_size, c.max_epochs) == (1e-3, 1e-4, 256, 500)
    assert (c.plateau_factor, c.plateau_patience, c.min_lr) == (0.5, 15, 1e-6)
    assert (c.early_stop_patience, c.early_stop_min_delta, c.grid_size, c.val_fraction) == (30, 1e-5, 1000, 0.1)
    assert c.thresholds == DEFAULT_THRESHOLDS and c.policy == "binary"
    with pytest.raises(ValueError, match="select_by"):
        TrustConfig(select_by="mean")


def test_split_is_seeded_disjoint_and_sized_like_the_paper():
    tr, va = split_folds(24_988, 0.1, seed=0)
    assert (len(tr), len(va)) == (22_490, 2_498)
    assert not set(tr.tolist()) & set(va.tolist())
    assert torch.equal(split_folds(100, 0.1, 5)[1], split_folds(100, 0.1, 5)[1])
    assert not torch.equal(split_folds(100, 0.1, 5)[1], split_folds(100, 0.1, 6)[1])
    with pytest.raises(TrustInputError, match="too few"):
        split_folds(9, 0.1, 0)


def _inputs(synthetic_caches, name="val"):
    cache, sym, _ = synthetic_caches[name]
    return join_inputs(cache, load_symbolic_file(sym))


@pytest.fixture(scope="module")
def fitted(synth, tmp_path_factory):
    """One short fit shared by the tests that only inspect its result: (fit, inputs)."""
    root = tmp_path_factory.mktemp("fitted")
    data = synth.split(400, seed=1)
    inputs = join_inputs(synth.write_cache(root / "cache", data),
                         load_symbolic_file(synth.write_symbolic(root / "s.pt", data)))
    config = TrustConfig(max_epochs=6, batch_size=64, early_stop_patience=3, plateau_patience=1, grid_size=200)
    return fit_trust(inputs, config, root / "run"), inputs


def test_fit_restores_best_epoch_and_saves_theta(fitted):
    fit, inputs = fitted
    val_losses = [(r["epoch"], r["val_loss"]) for r in fit.curves if "val_loss" in r]
    assert len(val_losses) == fit.epochs_run
    best_epoch, best_loss = min(val_losses, key=lambda e: e[1])
    assert fit.best_epoch == best_epoch and fit.best_val_loss == pytest.approx(best_loss)
    assert any("lr" in r for r in fit.curves)  # LearningRateMonitor logged
    ckpt = torch.load(fit.checkpoint, map_location="cpu", weights_only=False)
    info = ckpt[GATE_KEY]
    assert info["theta"] == fit.sweep.theta and info["theta"] in DEFAULT_THRESHOLDS
    assert info["feature_names"] == list(TRUST_FEATURE_NAMES) and info["latent_dim"] == 8
    assert (info["n_train"], info["n_val"]) == (360, 40)
    gate = TrustGate.from_checkpoint(fit.checkpoint)
    assert gate.theta == fit.sweep.theta and gate.latent_dim == 8
    # the restored weights are the best epoch's: its val loss is reproduced from the checkpoint
    fold = inputs.subset(fit.val_index)
    w_hat = gate.predict(fold.features().float(), fold.latents)
    bce = torch.nn.functional.binary_cross_entropy(w_hat, fit.targets[fit.val_index])
    assert float(bce) == pytest.approx(fit.best_val_loss, rel=1e-4)
    w = gate.gate(fold.features().float(), fold.latents)
    assert torch.equal(w, (w_hat >= gate.theta).float())


def test_same_seed_same_checkpoint(synthetic_caches, fast_config, tmp_path):
    inputs = _inputs(synthetic_caches)
    a = fit_trust(inputs, fast_config, tmp_path / "a")
    b = fit_trust(inputs, fast_config, tmp_path / "b")
    assert a.best_val_loss == b.best_val_loss and a.best_epoch == b.best_epoch and a.sweep.rows == b.sweep.rows
    sa, sb = a.gate.head.state_dict(), b.gate.head.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_cli_fit_writes_results_and_plots(synthetic_caches, tmp_path, capsys):
    import yaml

    cfg = tmp_path / "fast.yaml"
    cfg.write_text(yaml.safe_dump({"max_epochs": 4, "batch_size": 64, "grid_size": 100}))
    (vc, vs, _), (tc, ts, _) = synthetic_caches["val"], synthetic_caches["test"]
    out = tmp_path / "out"
    rc = main(["fit", "--val-cache", str(vc), "--test-cache", str(tc), "--symbolic-val", str(vs),
               "--symbolic-test", str(ts), "--out", str(out), "--config", str(cfg), "--seed", "3"])
    assert rc == 0, capsys.readouterr().err
    for name in ("trust_head.ckpt", "test_results.json", "test_results.csv", "test_results.md",
                 "test_scenarios.csv", "sweep_internal.csv", "sweep_test.csv", "summary.json",
                 "learning_curves.png", "sweep_internal.png", "sweep_test.png", "table1/table1.md",
                 "table1/table1.tex", "table1/table1.csv"):
        assert (out / name).is_file(), name
    assert (out / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((out / "test_results.json").read_text())
    assert set(results["metrics"]) == {"base", "fusion_ungated", "gated_binary", "gated_continuous"}
    assert sum(results["counts"].values()) == 300
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["seed"] == 3 and summary["config"]["max_epochs"] == 4
    assert summary["n_test"] == 300 and summary["theta"] == results["theta"]
    # Base is exactly the backbone: its bMinADE1 is the test sweep's baseline
    assert results["metrics"]["base"]["bMinADE1/overall"] == pytest.approx(results["sweep"]["base_overall"])
    # gated binary at the saved theta is the test sweep's row for that theta
    row = next(r for r in results["sweep"]["rows"] if r["policy"] == "binary" and r["theta"] == results["theta"])
    assert results["metrics"]["gated_binary"]["bMinADE1/overall"] == pytest.approx(row["overall"])
    md = (out / "test_results.md").read_text()
    assert "| bus |" in md and "Gated fusion (binary)" in md

    # evaluate the saved gate on the test cache again: the same numbers
    rc = main(["evaluate", "--checkpoint", str(out / "trust_head.ckpt"), "--cache", str(tc),
               "--symbolic", str(ts), "--out", str(tmp_path / "ev")])
    assert rc == 0
    again = json.loads((tmp_path / "ev" / "eval_results.json").read_text())
    assert again["metrics"] == results["metrics"]


def test_too_few_scenarios_is_a_clear_error(synth, tmp_path, capsys):
    d = synth.split(8, seed=4)
    cache = synth.write_cache(tmp_path / "c", d)
    sym = synth.write_symbolic(tmp_path / "s.pt", d)
    rc = main(["fit", "--val-cache", str(cache), "--test-cache", str(cache), "--symbolic-val", str(sym),
               "--symbolic-test", str(sym), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "too few" in capsys.readouterr().err


def test_cache_without_latents_is_a_clear_error(synth, tmp_path):
    d = synth.split(20, seed=5)
    d["focal_embedding"] = torch.zeros(20, 0)
    d["scene_embedding"] = torch.zeros(20, 0)
    cache = synth.write_cache(tmp_path / "c", d)
    with pytest.raises(TrustInputError, match="latents are empty"):
        join_inputs(cache, load_symbolic_file(synth.write_symbolic(tmp_path / "s.pt", d)))
    # a chunk that lacks the latent keys altogether
    chunk = {k: v for k, v in synth.split(5, seed=6).items() if k not in ("focal_embedding", "symbolic", "origin")}
    buffer = io.BytesIO()
    torch.save(chunk, buffer)
    atomic_write_bytes(tmp_path / "bad" / "chunk_00000.pt", buffer.getvalue())
    with pytest.raises(CacheError, match="focal_embedding"):
        load_cache(tmp_path / "bad")


def test_mismatched_latent_size_is_a_clear_error(synth, fitted, tmp_path, capsys):
    fit, _ = fitted
    d = synth.split(30, seed=7, d=12)
    cache = synth.write_cache(tmp_path / "c12", d)
    sym = synth.write_symbolic(tmp_path / "s12.pt", d)
    rc = main(["evaluate", "--checkpoint", str(fit.checkpoint), "--cache", str(cache), "--symbolic", str(sym),
               "--out", str(tmp_path / "ev")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "12" in err and "8" in err and "fit a trust head" in err
    inputs = join_inputs(cache, load_symbolic_file(sym))
    with pytest.raises(TrustInputError, match="do not fit this gate"):
        fit.gate.predict(inputs.features().float(), inputs.latents)


def test_features_must_be_made_like_at_fit_time(fitted):
    from dataclasses import replace

    from tracs_plugins.trust.evaluate import evaluate_gate

    fit, inputs = fitted
    assert fit.gate.use_focal_origin
    with pytest.raises(TrustInputError, match="focal origins"):
        evaluate_gate(fit.gate, replace(inputs, origin=None))


def test_symbolic_scores_must_cover_the_cache(synth, tmp_path):
    d = synth.split(20, seed=8)
    cache = synth.write_cache(tmp_path / "c", d)
    partial = dict(d, scenario_id=d["scenario_id"][:10], symbolic=d["symbolic"][:10], origin=d["origin"][:10])
    with pytest.raises(TrustInputError, match="no symbolic scores"):
        join_inputs(cache, load_symbolic_file(synth.write_symbolic(tmp_path / "s.pt", partial)))


def test_not_a_gate_checkpoint(tmp_path):
    path = tmp_path / "x.ckpt"
    torch.save({"state_dict": {}}, path)
    with pytest.raises(TrustInputError, match="not a trust-gate checkpoint"):
        TrustGate.from_checkpoint(path)


def test_default_yaml_is_the_paper_config():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "configs" / "trust" / "default.yaml"
    assert TrustConfig.from_yaml(path) == TrustConfig()
    with pytest.raises(ValueError, match="unknown key 'learning_rate'.*valid keys: .*lr"):
        TrustConfig.from_dict({"learning_rate": 1.0})


def test_a_missing_data_root_is_refused_before_cached_scores_are_reused(synth, tmp_path, capsys):
    d = synth.split(8, seed=4)
    cache = synth.write_cache(tmp_path / "c", d)
    sym = synth.write_symbolic(tmp_path / "s.pt", d)
    rc = main(["fit", "--val-cache", str(cache), "--test-cache", str(cache), "--symbolic-val", str(sym),
               "--symbolic-test", str(sym), "--data-root", str(tmp_path / "nonexistent"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "nonexistent is no folder" in err[0]
    assert not (tmp_path / "o").exists()  # nothing started
