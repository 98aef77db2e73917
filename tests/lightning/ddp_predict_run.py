"""`trainer.predict` with the cache writer under DDP on 2 CPU processes (run as a script).

Usage: python ddp_predict_run.py ROOT CACHE_DIR
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
warnings.filterwarnings("ignore")
torch.set_num_threads(1)

if __name__ == "__main__":
    import lightning.pytorch as pl

    from backbones.constant_velocity import HOOKS, ConstantVelocityForecaster
    from tracs_plugins.lightning import AV2DataModule, BackboneWrapper, PredictionCacheWriter

    dm = AV2DataModule(sys.argv[1], batch_size=3, predict_split="val")
    trainer = pl.Trainer(accelerator="cpu", devices=2, strategy="ddp", logger=False, enable_progress_bar=False,
                         enable_model_summary=False, callbacks=[PredictionCacheWriter(sys.argv[2])])
    trainer.predict(BackboneWrapper(ConstantVelocityForecaster(), hooks=HOOKS), datamodule=dm,
                    return_predictions=False)
