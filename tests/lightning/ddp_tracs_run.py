"""One ``trainer.test`` with TraCSCallback, run as a script (the DDP test starts it in a subprocess).

Lightning's ``ddp`` strategy re-launches this same command line for rank 1, so every
setting comes from argv. Usage::

    python ddp_tracs_run.py ROOT OUT_DIR DEVICES RULES [--test-subset N]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("WANDB_MODE", "offline")


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("root")
    parser.add_argument("out")
    parser.add_argument("devices", type=int)
    parser.add_argument("rules")
    parser.add_argument("--test-subset", type=int, default=None)
    args = parser.parse_args()

    import lightning.pytorch as pl
    from tracs_standins import ToyForecaster

    from tracs_plugins.lightning.callback import TraCSCallback
    from tracs_plugins.lightning.datamodule import AV2DataModule

    dm = AV2DataModule(args.root, batch_size=2, test_subset=args.test_subset)
    cb = TraCSCallback(rules=args.rules, w=1.0, output_dir=args.out, plots=False, write_submission=True)
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=args.devices,
        strategy="ddp" if args.devices > 1 else "auto",
        logger=False,
        callbacks=[cb],
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=args.out,
    )
    trainer.test(ToyForecaster(), datamodule=dm, verbose=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
