"""One scoring spec from `tracs trust fit` to `TraCSCallback`: the gate records it, the callback checks it.

Real pieces throughout: synthetic AV2 scenes, prediction caches written by
``PredictionCacheWriter`` in ``trainer.predict``, ``tracs trust fit --config <run config>``, and
``trainer.test`` with the callback. The fit uses non-default StaR Map samples, dt and eps, read
from the run config the callback's settings are written in.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
import yaml
from synthetic_av2 import write_dataset
from tracs_standins import ToyForecaster

from tracs_plugins.cache import load_cache, read_manifest
from tracs_plugins.lightning import AV2DataModule, PredictionCacheWriter
from tracs_plugins.lightning.callback import TraCSCallback
from tracs_plugins.lightning.trust_cli import main as trust_main
from tracs_plugins.pipeline.run_config import CALLBACK_ARGUMENTS
from tracs_plugins.pipeline.scoring_pool import ScoringPool
from tracs_plugins.pipeline.scoring_spec import ScoringSpecMismatch, build_scoring_spec, spec_record
from tracs_plugins.trust.gate import GATE_KEY
from tracs_plugins.trust.inputs import load_symbolic_file

#: The fit's non-default settings: StaR Map samples, the data's time step, eq. 3's clamp.
SAMPLES, DT, EPS = 8, 0.2, 1e-3


class _Predicting(ToyForecaster):
    def predict_step(self, batch, batch_idx):  # noqa: ANN001, ANN201
        return self.test_step(batch, batch_idx)


def _trainer(root: Path, callback: pl.Callback) -> pl.Trainer:
    return pl.Trainer(accelerator="cpu", devices=1, logger=False, callbacks=[callback], enable_progress_bar=False,
                      enable_model_summary=False, default_root_dir=root)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A gate fitted by `tracs trust fit --config run.yaml` on 10 val scenarios (3 test scenarios)."""
    tmp = tmp_path_factory.mktemp("gate_spec")
    root = write_dataset(tmp / "data", {"val": 10, "test": 3}, seed=7)
    caches = {}
    for split in ("val", "test"):
        caches[split] = tmp / "cache" / split
        dm = AV2DataModule(root, batch_size=5, predict_split=split, dt=DT)
        _trainer(tmp, PredictionCacheWriter(caches[split])).predict(_Predicting(), datamodule=dm,
                                                                     return_predictions=False)
    run_config = tmp / "run.yaml"
    run_config.write_text(yaml.safe_dump({
        "trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.callback.TraCSCallback",
                                   "init_args": {"rules": "all", "starmap": {"num_samples": SAMPLES}, "eps": EPS}}]},
        "data": {"root": str(root), "dt": DT},
    }))
    trust = tmp / "trust.yaml"
    trust.write_text(yaml.safe_dump({"max_epochs": 2, "batch_size": 64, "grid_size": 50, "early_stop_patience": 1}))
    out = tmp / "trust"
    argv = ["fit", "--val-cache", str(caches["val"]), "--test-cache", str(caches["test"]), "--data-root", str(root),
            "--config", str(run_config), "--config", str(trust), "--out", str(out)]
    assert trust_main(argv) == 0
    return {"root": root, "caches": caches, "checkpoint": out / "trust_head.ckpt", "run_config": run_config,
            "argv": argv, "tmp": tmp}


def _callback(fitted: dict, name: str, **kwargs) -> TraCSCallback:  # noqa: ANN003
    return TraCSCallback(rules="all", trust_checkpoint=str(fitted["checkpoint"]), plots=False,
                         output_dir=str(fitted["tmp"] / name), **kwargs)


def _test(fitted: dict, callback: TraCSCallback, dt: float = DT) -> TraCSCallback:
    dm = AV2DataModule(fitted["root"], batch_size=2, dt=dt)
    _trainer(fitted["tmp"], callback).test(ToyForecaster(), datamodule=dm, verbose=False)
    return callback


def test_the_checkpoint_records_the_spec_of_its_scores(fitted: dict) -> None:
    info = torch.load(fitted["checkpoint"], map_location="cpu", weights_only=True)[GATE_KEY]
    spec = info["scoring_spec"]
    assert (spec["starmap"]["num_samples"], spec["starmap"]["dt"], spec["eps"]) == (SAMPLES, DT, EPS)
    assert spec["num_history_steps"] == read_manifest(fitted["caches"]["val"])["num_history_steps"] == 50
    want = build_scoring_spec("all", {"num_samples": SAMPLES}, EPS, num_history_steps=50, dt=DT)
    assert spec == spec_record(want) and info["metric_convention"] == "av2"


def test_a_callback_with_other_settings_is_refused_naming_the_first(fitted: dict) -> None:
    ckpt = fitted["checkpoint"]
    refusals = {  # callback settings, data dt -> the setting the refusal names, fitted and current value
        "defaults": ({}, 0.1, f"starmap.num_samples={SAMPLES} but this callback scores with starmap.num_samples=32"),
        "eps": ({"starmap": {"num_samples": SAMPLES}}, DT, f"eps={EPS} but this callback scores with eps=1e-06"),
        "dt": ({"starmap": {"num_samples": SAMPLES}, "eps": EPS}, 0.1,
               f"starmap.dt={DT} but this callback scores with starmap.dt=0.1 (dt follows the data"),
    }
    for name, (kwargs, dt, expected) in refusals.items():
        with pytest.raises(ScoringSpecMismatch) as err:
            _test(fitted, _callback(fitted, name, **kwargs), dt=dt)
        assert str(err.value).startswith(f"trust checkpoint {ckpt} was fitted with {expected}"), name
        assert not (fitted["tmp"] / name).exists(), f"{name}: refused before any result was written"


def test_the_same_settings_are_accepted_and_score_as_the_fit(fitted: dict) -> None:
    cb = _test(fitted, _callback(fitted, "same", starmap={"num_samples": SAMPLES}, eps=EPS))
    fit_scores = load_symbolic_file(next(fitted["caches"]["test"].glob("symbolic_*.pt")))
    by_id = dict(zip(fit_scores.scenario_id, fit_scores.symbolic.double().numpy(), strict=True))
    rows = cb.results
    assert sorted(rows["scenario_id"]) == sorted(by_id) and len(by_id) == 3
    fit = np.stack([by_id[s] for s in rows["scenario_id"]])
    np.testing.assert_allclose(rows["p_symbolic"], fit, rtol=1e-6, atol=1e-7)  # the fit stores float32
    # the settings matter for these scenes: with the defaults the scores are others
    cached = load_cache(fitted["caches"]["test"])
    dirs = [fitted["root"] / "test" / s for s in cached.forecast.scenario_id]
    with ScoringPool(build_scoring_spec("all", num_history_steps=50)) as pool:
        default = pool.submit(cached.forecast, scenario_dirs=dirs).result().symbolic
    assert not np.allclose(default, load_symbolic_file(next(fitted["caches"]["test"].glob("symbolic_*.pt"))).symbolic)


def test_trust_fit_refuses_a_run_config_whose_data_contradicts_the_cache(fitted: dict, capsys) -> None:
    other = fitted["tmp"] / "other.yaml"
    config = yaml.safe_load(fitted["run_config"].read_text())
    config["data"]["dt"] = 0.1
    other.write_text(yaml.safe_dump(config))
    argv = [str(other) if a == str(fitted["run_config"]) else a for a in fitted["argv"]]
    argv[argv.index("--out") + 1] = str(fitted["tmp"] / "refused")
    assert trust_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "filled with data dt=0.2 (its manifest.json) but the run config" in err and "data.dt=0.1" in err
    assert len(err.splitlines()) == 1


def test_the_run_config_reader_knows_every_callback_argument() -> None:
    assert tuple(inspect.signature(TraCSCallback.__init__).parameters)[1:] == CALLBACK_ARGUMENTS
