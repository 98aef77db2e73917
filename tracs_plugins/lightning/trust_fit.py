"""Fitting the trust gate on the val split (appendix B): features, w*, 90/10 folds, Trainer.fit, theta.

:func:`fit_trust` runs the whole procedure on in-memory :class:`TrustInputs` and
writes, under ``out_dir``:

- ``trust_head.ckpt``: best-epoch weights + the chosen theta (see :mod:`.gate`), and the
  record of the scoring spec the inputs' TraCS scores were made with (``scoring_spec``),
  which ``TraCSCallback`` checks its own against;
- ``logs/fit/metrics.csv``: per-epoch train/val loss and learning rate (CSV logger);
- ``sweep_internal.csv``: the theta sweep on the internal validation fold.
"""

from __future__ import annotations

import csv
import json
import logging
import shutil
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import EarlyStopping, LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger

from tracs_plugins.cache import read_manifest
from tracs_plugins.files import atomic_write_text, recorded_path
from tracs_plugins.jobs.trust_runs import (
    check_same_scoring,
    load_split,
    write_sweep_plots,
    write_table1_files,
)
from tracs_plugins.lightning.loggers import wandb_logger
from tracs_plugins.lightning.trust_module import TrustDataModule, TrustHeadModule, TrustTensors, split_folds
from tracs_plugins.metrics.functional import check_convention
from tracs_plugins.pipeline.scoring_spec import ScoringSettings
from tracs_plugins.reports.trust_plots import plot_learning_curves
from tracs_plugins.runtime import configure_threads
from tracs_plugins.trust.config import TrustConfig
from tracs_plugins.trust.csv_io import write_sweep_csv
from tracs_plugins.trust.evaluate import evaluate_gate, write_evaluation
from tracs_plugins.trust.features import TrustInputError, trust_feature_names
from tracs_plugins.trust.gate import TrustGate, save_gate_checkpoint
from tracs_plugins.trust.inputs import TrustInputs
from tracs_plugins.trust.sweep import SweepResult, threshold_sweep
from tracs_plugins.trust.targets import optimal_weights

__all__ = ["TrustFit", "fit_trust", "read_learning_curves", "run_fit"]

log = logging.getLogger(__name__)


@dataclass
class TrustFit:
    """Result of :func:`fit_trust`.

    Attributes:
        checkpoint: path of ``trust_head.ckpt``.
        gate: the loaded gate (best weights, chosen theta).
        sweep: the internal-fold sweep.
        best_epoch: epoch whose weights were restored (0-based).
        best_val_loss: its validation BCE.
        epochs_run: epochs trained before early stopping or the cap.
        curves: per-epoch ``epoch, train_loss, val_loss, lr`` rows.
        train_index, val_index: rows of the inputs in each fold.
        targets: ``w*`` of every input row.
    """

    checkpoint: Path
    gate: TrustGate
    sweep: SweepResult
    best_epoch: int
    best_val_loss: float
    epochs_run: int
    curves: list[dict[str, float]]
    train_index: torch.Tensor
    val_index: torch.Tensor
    targets: torch.Tensor
    extra: dict[str, Any] = field(default_factory=dict)


def read_learning_curves(metrics_csv: str | Path) -> list[dict[str, float]]:
    """Per-epoch rows (``epoch``, ``train_loss``, ``val_loss``, ``lr``) merged from Lightning's CSV log."""
    by_epoch: dict[int, dict[str, float]] = {}
    pending: dict[str, float] = {}  # LearningRateMonitor rows carry a step but no epoch
    with open(metrics_csv, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            values = {
                ("lr" if key.startswith("lr-") else key): float(value)
                for key, value in row.items()
                if value not in (None, "") and key not in ("epoch", "step")
            }
            if not row.get("epoch"):
                pending.update(values)
                continue
            e = int(float(row["epoch"]))
            entry = by_epoch.setdefault(e, {"epoch": float(e)})
            entry.update(pending)
            pending = {}
            entry.update(values)
    return [by_epoch[e] for e in sorted(by_epoch)]


def _loggers(config: TrustConfig, out_dir: Path) -> list[Any]:
    loggers: list[Any] = [CSVLogger(save_dir=str(out_dir), name="logs", version="fit")]
    if config.wandb:
        loggers.append(wandb_logger(config.wandb_project, out_dir))
    return loggers


def _train(config: TrustConfig, inputs: TrustInputs, features: torch.Tensor, targets: torch.Tensor,
           train_idx: torch.Tensor, val_idx: torch.Tensor, out_dir: Path, ckpt_dir: Path) -> tuple[Any, Any]:
    data = TrustTensors(features, inputs.latents, targets)
    datamodule = TrustDataModule(
        data.subset(train_idx), data.subset(val_idx), config.batch_size, config.seed, config.num_workers
    )
    pl.seed_everything(config.seed, workers=True, verbose=False)
    module = TrustHeadModule(
        num_features=features.shape[1],
        latent_dim=inputs.latent_dim,
        embedding_dim=config.embedding_dim,
        hidden=config.hidden,
        embedding_dropout=config.embedding_dropout,
        trunk_dropout=config.trunk_dropout,
        lr=config.lr,
        weight_decay=config.weight_decay,
        plateau_factor=config.plateau_factor,
        plateau_patience=config.plateau_patience,
        min_lr=config.min_lr,
    )
    checkpoint = ModelCheckpoint(dirpath=str(ckpt_dir), monitor="val_loss", mode="min", save_top_k=1,
                                 filename="best-{epoch}")
    callbacks = [
        EarlyStopping(monitor="val_loss", mode="min", patience=config.early_stop_patience,
                      min_delta=config.early_stop_min_delta),
        checkpoint,
        LearningRateMonitor(logging_interval="epoch"),
    ]
    trainer = pl.Trainer(
        max_epochs=config.max_epochs,
        accelerator=config.accelerator,
        devices=1,
        deterministic=True,
        logger=_loggers(config, out_dir),
        callbacks=callbacks,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        log_every_n_steps=1,
        default_root_dir=str(out_dir),
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*does not have many workers.*")
        warnings.filterwarnings("ignore", message=".*number of training batches.*")
        trainer.fit(module, datamodule=datamodule)
    if config.wandb:  # close the run so a second fit in this process starts its own
        import wandb

        wandb.finish()
    return trainer, checkpoint


def fit_trust(inputs: TrustInputs, config: TrustConfig | None = None, out_dir: str | Path = "trust_out",
              convention: str = "av2") -> TrustFit:
    """Fit the trust head on a val split and choose theta on its internal fold.

    theta minimises bMinADE1 under ``convention`` (the callback's ``metric_convention``). The
    checkpoint records ``inputs.scoring`` (how the TraCS scores were made; None for
    precomputed ones) and the convention.

    Raises:
        TrustInputError: too few scenarios for the split, or unusable inputs.
    """
    config = config or TrustConfig()
    before = torch.get_num_threads()
    configure_threads(requested=config.torch_threads)
    try:
        return _fit_trust(inputs, config, Path(out_dir), check_convention(convention))
    finally:
        torch.set_num_threads(before)


def _fit_trust(inputs: TrustInputs, config: TrustConfig, out_dir: Path, convention: str) -> TrustFit:
    out_dir.mkdir(parents=True, exist_ok=True)
    train_idx, val_idx = split_folds(len(inputs), config.val_fraction, config.seed)
    features = inputs.features().float()
    names = trust_feature_names(inputs.p_backbone.shape[1])
    targets = optimal_weights(
        inputs.p_backbone, inputs.p_tracs, inputs.trajectories, inputs.gt, inputs.gt_valid, config.grid_size
    )
    log.info("w*: %.1f%% at 0, %.1f%% at 1 (n=%d)", 100 * float((targets == 0).float().mean()),
             100 * float((targets == 1).float().mean()), len(targets))
    ckpt_dir = Path(tempfile.mkdtemp(prefix=".lightning_", dir=out_dir))
    try:
        trainer, checkpoint = _train(config, inputs, features, targets, train_idx, val_idx, out_dir, ckpt_dir)
        best_path = checkpoint.best_model_path
        if not best_path:
            raise TrustInputError("training produced no checkpoint (no validation epoch ran); check max_epochs")
        best = torch.load(best_path, map_location="cpu", weights_only=True)
        best_epoch = int(best["epoch"])
        best_val = float(checkpoint.best_model_score)
        epochs_run = int(trainer.current_epoch)
        gate_info: dict[str, Any] = {
            "theta": 0.0,
            "policy": config.policy,
            "select_by": config.select_by,
            "feature_names": list(names),
            "latent_dim": inputs.latent_dim,
            "use_focal_origin": inputs.origin is not None,
            "seed": config.seed,
            "config": config.to_dict(),
            "best_epoch": best_epoch,
            "best_val_loss": best_val,
            "n_train": len(train_idx),
            "n_val": len(val_idx),
            # what the scores were made with: whoever applies the gate must score the same way
            "scoring_spec": None if inputs.scoring is None else dict(inputs.scoring),
            "metric_convention": convention,
        }
        ckpt_path = save_gate_checkpoint(best_path, out_dir / "trust_head.ckpt", gate_info)
    finally:
        shutil.rmtree(ckpt_dir, ignore_errors=True)

    gate = TrustGate.from_checkpoint(ckpt_path)
    fold = inputs.subset(val_idx)
    w_hat = gate.predict(features[val_idx], fold.latents)
    sweep = threshold_sweep(
        fold.p_backbone, fold.p_tracs, fold.trajectories, fold.gt, fold.agent_class, w_hat,
        config.thresholds, config.policy, config.select_by, fold.gt_valid, convention,
    )
    gate_info["theta"] = sweep.theta
    gate_info["sweep"] = sweep.to_dict()
    save_gate_checkpoint(ckpt_path, ckpt_path, gate_info)
    gate = TrustGate.from_checkpoint(ckpt_path)
    write_sweep_csv(sweep, out_dir / "sweep_internal.csv")
    curves = read_learning_curves(out_dir / "logs" / "fit" / "metrics.csv")
    log.info("trust head: best epoch %d (val BCE %.5f), theta = %.2f", best_epoch, best_val, sweep.theta)
    return TrustFit(ckpt_path, gate, sweep, best_epoch, best_val, epochs_run, curves, train_idx, val_idx, targets)


def run_fit(
    val_cache: str | Path,
    test_cache: str | Path,
    out: str | Path,
    data_root: str | Path | None = None,
    rules: str | Path | Sequence[str | Path] | None = None,
    config: TrustConfig | None = None,
    val_split: str | None = None,
    test_split: str | None = None,
    symbolic_val: str | Path | None = None,
    symbolic_test: str | Path | None = None,
    scoring: ScoringSettings | None = None,
) -> dict[str, Any]:
    """Fit on the val cache, report on the test cache; returns the summary also written to ``summary.json``.

    ``scoring``: the settings the callback will score with (from its run config,
    :func:`tracs_plugins.pipeline.run_config.read_run_config`); ``rules`` overrides its rules.
    Without it, ``rules`` and the trust config's ``agent_selection`` with the callback's defaults.
    """
    config = config or TrustConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    convention = scoring.metric_convention if scoring is not None else "av2"
    val = load_split(val_cache, data_root, val_split, rules, config, symbolic_val, default_split="val",
                     scoring=scoring)
    test = load_split(test_cache, data_root, test_split, rules, config, symbolic_test, default_split="test",
                      scoring=scoring)
    check_same_scoring(val, test)
    if test.latent_dim != val.latent_dim:
        raise TrustInputError(
            f"{test_cache}: latent size {test.latent_dim} differs from the val cache's {val.latent_dim} "
            f"({val_cache}); both caches must come from the same backbone"
        )
    fit = fit_trust(val, config, out, convention)
    evaluation = evaluate_gate(fit.gate, test, config.thresholds, convention)
    files = write_evaluation(evaluation, out)
    files.append(plot_learning_curves(fit.curves, fit.best_epoch, out / "learning_curves.png"))
    files += write_sweep_plots(evaluation, out, fit.gate)
    files += write_table1_files(evaluation, out, str(read_manifest(test_cache).get("backbone") or "backbone"))
    summary = {
        "checkpoint": str(fit.checkpoint),
        "theta": fit.gate.theta,
        "policy": fit.gate.policy,
        "best_epoch": fit.best_epoch,
        "best_val_loss": fit.best_val_loss,
        "epochs_run": fit.epochs_run,
        "n_val": len(val),
        "n_train_fold": len(fit.train_index),
        "n_internal_fold": len(fit.val_index),
        "n_test": len(test),
        "w_star_at_0": float((fit.targets == 0).float().mean()),
        "w_star_at_1": float((fit.targets == 1).float().mean()),
        "internal_sweep_best": fit.sweep.best(config.policy, config.select_by),
        "gate_rate_test": float(sum(r["w_binary"] > 0 for r in evaluation.scenarios) / max(1, len(test))),
        "test": {m: {k: v for k, v in evaluation.metrics[m].items() if k.startswith(("bMinADE", "bMinFDE"))}
                 for m in evaluation.metrics},
        "files": sorted(str(p) for p in files),
        "config": config.to_dict(),
        "scoring_spec": val.scoring,
        "metric_convention": convention,
    }
    recorded = {**summary, "checkpoint": recorded_path(fit.checkpoint, out),  # the folder reads from anywhere
                "files": sorted(recorded_path(p, out) for p in files)}
    atomic_write_text(out / "summary.json", json.dumps(recorded, indent=2, sort_keys=True))
    return summary
