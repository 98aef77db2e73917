"""`tracs fit|test|predict`: backbone swap by config, YAML callback lists, loggers, bad input."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import torch
import yaml

from tracs_plugins.lightning.cli import main

HOOKS = {"focal_embedding": "focal_head_in", "scene_embedding": "scene_pool", "mode_logits": "mode_head"}
REFERENCE = {"class_path": "backbones.reference.ReferenceForecaster", "init_args": {"hidden_dim": 32, "num_heads": 2}}
CV = {"class_path": "backbones.constant_velocity.ConstantVelocityForecaster", "init_args": {"velocity_window": 5}}


def _base(root: Path, runs: Path) -> dict[str, Any]:
    return {
        "trainer": {"accelerator": "cpu", "devices": 1, "enable_progress_bar": False, "max_epochs": 1,
                    "log_every_n_steps": 1},
        "model": {"backbone": copy.deepcopy(REFERENCE), "hooks": dict(HOOKS), "trainable": True},
        "data": {"root": str(root), "batch_size": 4, "train_subset": 8, "val_subset": 4, "test_subset": 4},
        "tracking": {"save_dir": str(runs)},
    }


def _write(path: Path, config: dict) -> Path:
    path.write_text(yaml.safe_dump(config))
    return path


def test_two_configs_differing_only_in_backbone(synthetic_root: Path, tmp_path: Path) -> None:
    base = _base(synthetic_root, tmp_path / "runs")
    base["model"]["allow_random_weights"] = True  # this test is about the swap, not about trained weights
    other = copy.deepcopy(base)
    other["model"]["backbone"] = CV
    assert {k: v for k, v in base["model"].items() if k != "backbone"} == \
        {k: v for k, v in other["model"].items() if k != "backbone"}
    for config, name in ((base, "ReferenceForecaster"), (other, "ConstantVelocityForecaster")):
        assert main(["test", "--config", str(_write(tmp_path / f"{name}.yaml", config))]) == 0
        run = tmp_path / "runs" / f"test-{name}" / "version_0"
        metrics = pd.read_csv(run / "metrics.csv")
        assert {"test/minADE6/overall", "test/bMinFDE6/overall", "test/bMinADE1/balanced"} <= set(metrics.columns)
        assert list((run / "wandb").glob("offline-run-*")), "expected an offline W&B run directory"
        saved = yaml.safe_load((run / "config.yaml").read_text())
        assert saved["model"]["backbone"]["class_path"] == config["model"]["backbone"]["class_path"]


def test_fit_with_yaml_callback_list_then_predict(synthetic_root: Path, tmp_path: Path) -> None:
    config = _base(synthetic_root, tmp_path / "runs")
    config["trainer"]["callbacks"] = [
        {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
         "init_args": {"monitor": "val/bMinFDE6/overall", "mode": "min", "filename": "best"}},
        {"class_path": "lightning.pytorch.callbacks.LearningRateMonitor", "init_args": {"logging_interval": "epoch"}},
    ]
    config["tracking"].update(wandb=False, tensorboard=True)
    assert main(["fit", "--config", str(_write(tmp_path / "fit.yaml", config))]) == 0
    run = tmp_path / "runs" / "fit-ReferenceForecaster" / "version_0"
    ckpt = run / "checkpoints" / "best.ckpt"
    assert ckpt.is_file()
    metrics = pd.read_csv(run / "metrics.csv")
    assert "val/bMinFDE6/overall" in metrics.columns and any(c.startswith("lr-") for c in metrics.columns)
    assert list((run / "tensorboard").glob("events.out.tfevents.*"))

    predict = {"trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.PredictionCacheWriter",
                                          "init_args": {"cache_dir": str(tmp_path / "cache")}}]},
               "data": {"predict_split": "test"}}
    argv = ["predict", "--config", str(tmp_path / "fit.yaml"), "--config", str(_write(tmp_path / "p.yaml", predict)),
            "--model.checkpoint_path", str(ckpt)]
    assert main(argv) == 0
    chunk = torch.load(tmp_path / "cache" / "chunk_00000.pt", weights_only=True)
    assert chunk["focal_embedding"].shape == (4, 32) and chunk["trajectories"].shape == (4, 6, 60, 2)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda c, p: c["data"].update(root=str(p / "nowhere")), "does not exist"),
        (lambda c, p: c["model"]["hooks"].update(focal_embedding="focal_head"), "closest module names"),
        (lambda c, p: c["model"].update(checkpoint_path=str(p / "cv.ckpt")), "does not fit"),
        (lambda c, p: (p / "broken.resin").write_text("landscape if speed <= .\nlandscape -> target(\"/l\").\n")
         and c.setdefault("trainer", {}).update(callbacks=[
             {"class_path": "tracs_plugins.lightning.callback.TraCSCallback",
              "init_args": {"rules": str(p / "broken.resin")}}]), "broken.resin:1"),
    ],
    ids=["wrong-root", "unknown-hook", "wrong-checkpoint", "broken-rules"],
)
def test_bad_input_fails_early_with_a_clear_message(synthetic_root: Path, tmp_path: Path, capsys, change,
                                                    message: str) -> None:
    from backbones.constant_velocity import ConstantVelocityForecaster

    torch.save(ConstantVelocityForecaster().state_dict(), tmp_path / "cv.ckpt")
    config = _base(synthetic_root, tmp_path / "runs")
    change(config, tmp_path)
    assert main(["test", "--config", str(_write(tmp_path / "bad.yaml", config))]) == 2
    err = capsys.readouterr().err
    assert "tracs test: error:" in err and message in err
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").rglob("metrics.csv"))


def _one_line_error(capsys, argv: list[str]) -> str:  # noqa: ANN001
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, f"expected one line, got:\n{err}"
    return err


def test_typos_in_yaml_are_one_line_with_file_key_and_closest_name(synthetic_root: Path, tmp_path: Path,
                                                                    capsys) -> None:
    good = _base(synthetic_root, tmp_path / "runs")
    first = _write(tmp_path / "first.yaml", good)
    cases = [
        ({"data": {"batch_sizee": 4}}, ["unknown key 'data.batch_sizee'", "did you mean 'data.batch_size'"]),
        ({"model": {"backbone": {"class_path": REFERENCE["class_path"], "init_args": {"hidden_dimm": 8}}}},
         ["unknown key 'model.backbone.init_args.hidden_dimm'", "'hidden_dim'"]),
        ({"model": {"hooks": {"focal_embeding": "focal_head_in"}}},
         ["'model.hooks.focal_embeding': unknown hook name 'focal_embeding'", "did you mean 'focal_embedding'"]),
        ({"model": {"hooks": {"scene_embedding": "scene_pol"}}}, ["'model.hooks.scene_embedding'", "scene_pool"]),
        ({"data": {"batch_size": "many"}}, ["'data.batch_size': expected int, got many"]),
        ({"trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.TraCSCallback",
                                     "init_args": {"starmap": {"num_sampels": 3}}}]}},
         ["unknown key 'trainer.callbacks.init_args.starmap.num_sampels'", "StarMapConfig",
          "did you mean 'num_samples'"]),
    ]
    for i, (change, expected) in enumerate(cases):
        second = _write(tmp_path / f"second{i}.yaml", change)
        err = _one_line_error(capsys, ["test", "--config", str(first), "--config", str(second)])
        assert err.startswith(f"tracs test: error: {second}:"), err
        for text in expected:
            assert text in err, (text, err)
    assert not (tmp_path / "runs").exists()  # reported before any run folder was made


def test_predicting_on_random_weights_is_refused_unless_asked_for(synthetic_root: Path, tmp_path: Path,
                                                                   capsys) -> None:
    config = _base(synthetic_root, tmp_path / "runs")
    config["trainer"]["callbacks"] = [{"class_path": "tracs_plugins.lightning.PredictionCacheWriter",
                                       "init_args": {"cache_dir": str(tmp_path / "cache")}}]
    path = _write(tmp_path / "predict.yaml", config)
    err = _one_line_error(capsys, ["predict", "--config", str(path)])
    assert "has no trained weights" in err and "--model.allow_random_weights true" in err
    assert not list((tmp_path / "cache").glob("chunk_*.pt"))  # nothing filled from random weights
    assert main(["predict", "--config", str(path), "--model.allow_random_weights", "true"]) == 0
    manifest = __import__("json").loads((tmp_path / "cache" / "manifest.json").read_text())
    assert manifest["weights"] == "random initialisation"  # recorded for whoever reads the cache
    assert (manifest["num_history_steps"], manifest["num_future_steps"], manifest["dt"]) == (50, 60, 0.1)


def test_data_time_axis_is_linked_to_the_backbone(synthetic_root: Path, tmp_path: Path) -> None:
    """The horizons are stated once (data.*): the backbone gets them through link_arguments."""
    from tracs_plugins.lightning.cli import TracsCLI
    from tracs_plugins.lightning.datamodule import AV2DataModule
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    config = _base(synthetic_root, tmp_path / "runs")
    config["data"].update(num_future_steps=30, dt=0.2)
    for backbone in (REFERENCE, CV):
        config["model"]["backbone"] = copy.deepcopy(backbone)
        cli = TracsCLI(BackboneWrapper, AV2DataModule, run=False,
                       args=["--config", str(_write(tmp_path / "linked.yaml", config))])
        assert cli.model.backbone.num_future_steps == 30 and cli.model.backbone.dt == 0.2
        assert cli.datamodule.num_future_steps == 30 and cli.datamodule.dt == 0.2
