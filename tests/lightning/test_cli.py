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
REFERENCE = {"class_path": "backbones.reference.ReferenceForecaster",
             "init_args": {"hidden_dim": 32, "num_heads": 2, "num_future_steps": 60}}
CV = {"class_path": "backbones.constant_velocity.ConstantVelocityForecaster", "init_args": {"num_future_steps": 60}}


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
    ],
    ids=["wrong-root", "unknown-hook", "wrong-checkpoint"],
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
