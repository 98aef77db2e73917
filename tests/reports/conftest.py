"""Generated runs shared by the report tests (session scope: each is made once).

- ``report_runs``: 16 synthetic test scenarios; run "ToyA" (fixed w = 1, report=True,
  loggers: CSV, TensorBoard and a wandb-like image recorder), run "ToyB" (another
  backbone's probabilities, gated by a real trust head fitted on synthetic caches), the
  trust fit's folder, and the report built from both.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("WANDB_MODE", "offline")


@pytest.fixture(scope="session")
def report_runs(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
    from report_runs import ImageRecorder, callback_run, trust_run
    from synthetic_av2 import write_dataset

    from tracs_plugins.reports.build import build_report
    from tracs_plugins.reports.run_data import load_run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # shared CPUs: tiny tensors, avoid OpenMP spin-waits
    try:
        tmp = tmp_path_factory.mktemp("report_runs")
        data_root = write_dataset(tmp / "av2", {"test": 16}, seed=5)
        trust_dir = trust_run(tmp / "trust_fit")
        recorder = ImageRecorder()
        tb = TensorBoardLogger(save_dir=str(tmp / "ToyA" / "tb"), name="tb", version="")
        cb_a, out_a = callback_run(tmp, data_root, "ToyA", 0, [CSVLogger(tmp / "ToyA" / "logs", name="csv"), tb,
                                                              recorder], w=1.0, report=True)
        tb.experiment.flush()
        cb_b, out_b = callback_run(tmp, data_root, "ToyB", 7, trust_checkpoint=str(trust_dir / "trust_head.ckpt"))
        runs = [load_run(out_a, trust_dir=trust_dir, data_root=data_root), load_run(out_b, data_root=data_root)]
        report = build_report(runs, tmp / "report", n_boot=50)
    finally:
        torch.set_num_threads(threads)
    return SimpleNamespace(tmp=tmp, data_root=data_root, trust_dir=trust_dir, out_a=out_a, out_b=out_b, runs=runs,
                           report=report, recorder=recorder, tensorboard_dir=Path(tb.log_dir))
