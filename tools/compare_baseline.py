"""Train the reference backbone and compare it with constant velocity on held-out scenarios.

    .venv/bin/python tools/compare_baseline.py --data data/sim --epochs 10

Fits ``backbones.reference.ReferenceForecaster`` on ``<data>/train`` (best epoch by
val brier-minFDE6), then tests it and ``ConstantVelocityForecaster`` on ``<data>/test``
through the same ``BackboneWrapper`` / ``AV2DataModule`` as ``tracs fit|test``. Prints a
table of Base metrics and, last, the reference/CV ratios of minADE6 and brier-minFDE6
(below 1 = the reference model is better). The same comparison by CLI:
``tracs fit --config configs/reference.yaml``, then ``tracs test`` with
``configs/reference.yaml`` (+ ``--model.checkpoint_path``) and ``configs/constant_velocity.yaml``.
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings
from pathlib import Path

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from backbones.constant_velocity import HOOKS as CV_HOOKS
from backbones.constant_velocity import ConstantVelocityForecaster
from backbones.reference import HOOKS, ReferenceForecaster
from tracs_plugins.lightning import AV2DataModule, BackboneWrapper

KEYS = ("minADE6", "minFDE6", "MR6", "bMinADE6", "bMinFDE6", "minADE1", "minFDE1", "bMinFDE1")


def _trainer(out: Path, epochs: int = 1, callbacks: list | None = None) -> pl.Trainer:
    return pl.Trainer(max_epochs=epochs, accelerator="cpu", devices=1, logger=pl.loggers.CSVLogger(out, name="compare"),
                      callbacks=callbacks or [], enable_progress_bar=False, enable_model_summary=False,
                      gradient_clip_val=5.0, log_every_n_steps=20)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("data/sim"))
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--train-subset", type=int, default=None)
    parser.add_argument("--test-subset", type=int, default=None)
    parser.add_argument("--hidden-dim", type=int, default=128)
    parser.add_argument("--num-workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1 on a shared CPU)")
    parser.add_argument("--out", type=Path, default=Path("runs/compare"))
    parser.add_argument("--cache-dir", type=Path, default=Path("data/feature_cache"))
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    pl.seed_everything(0, verbose=False)

    dm = AV2DataModule(args.data, batch_size=args.batch_size, num_workers=args.num_workers,
                       train_subset=args.train_subset, test_subset=args.test_subset, cache_dir=args.cache_dir)
    print(f"data: {args.data}  train {len(dm.scenario_ids('train'))}  val {len(dm.scenario_ids('val'))} scenarios")
    backbone = ReferenceForecaster(hidden_dim=args.hidden_dim, num_future_steps=dm.features.num_future_steps,
                                   num_history_steps=dm.features.num_history_steps)
    model = BackboneWrapper(backbone, hooks=HOOKS, trainable=True)
    ckpt = ModelCheckpoint(dirpath=args.out / "checkpoints", monitor="val/bMinFDE6/overall", mode="min",
                           filename="reference-best")
    start = time.perf_counter()
    _trainer(args.out, args.epochs, [ckpt]).fit(model, datamodule=dm)
    fit_s = time.perf_counter() - start
    print(f"fit: {args.epochs} epochs in {fit_s / 60:.1f} min; best {ckpt.best_model_path}")

    best = BackboneWrapper(ReferenceForecaster(hidden_dim=args.hidden_dim, num_future_steps=dm.features.num_future_steps,
                                               num_history_steps=dm.features.num_history_steps),
                           hooks=HOOKS, checkpoint_path=ckpt.best_model_path or None)
    print(f"test: {len(dm.scenario_ids('test'))} held-out scenarios")
    results = {}
    for name, wrapper in (("reference", best), ("constant_velocity",
                                                BackboneWrapper(ConstantVelocityForecaster(), hooks=CV_HOOKS))):
        results[name] = _trainer(args.out).test(wrapper, datamodule=dm, verbose=False)[0]

    print(f"\n{'metric (test, overall)':<24}{'reference':>12}{'const. vel.':>12}{'ratio':>8}")
    for key in KEYS:
        r, c = results["reference"][f"test/{key}/overall"], results["constant_velocity"][f"test/{key}/overall"]
        print(f"{key:<24}{r:>12.3f}{c:>12.3f}{r / c:>8.3f}")
    r_ade = results["reference"]["test/minADE6/overall"] / results["constant_velocity"]["test/minADE6/overall"]
    r_fde = results["reference"]["test/bMinFDE6/overall"] / results["constant_velocity"]["test/bMinFDE6/overall"]
    print(f"reference/constant-velocity on held-out test: minADE6 ratio {r_ade:.3f}, brier-minFDE6 ratio {r_fde:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
