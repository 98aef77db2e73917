"""The training curve reads both Lightning CSV dialects (QCNet's own training and the project's) and draws them."""

from __future__ import annotations

from pathlib import Path

import pytest

from tracs_plugins.reports.cli import main as report_main
from tracs_plugins.reports.training_curve import TrainingLogError, curve_columns, plot_training_curve

QCNET_LOG = """epoch,lr-AdamW/pg1,step,train_cls_loss_epoch,train_cls_loss_step,train_reg_loss_refine_step,val_minADE,val_minFDE,val_minAHE
,0.0005,0,,,,,,
0,,4,,3.1,2.9,,,
0,,9,,2.8,2.7,,,
0,,9,3.0,,,2.6,5.8,0.6
1,,14,,2.5,2.4,,,
1,,19,,2.3,2.2,2.4,5.2,0.5
"""
OWN_LOG = """epoch,step,train/loss,val/minFDE6/overall,val/minFDE6/balanced,val/loss
0,4,1.9,,,
0,9,1.7,,,
0,9,,5.8,6.1,1.2
"""


@pytest.mark.parametrize(("text", "train", "val"), [
    (QCNET_LOG, ["train_cls_loss_step", "train_reg_loss_refine_step"], ["val_minADE", "val_minFDE"]),
    (OWN_LOG, ["train/loss"], ["val/minFDE6/overall"]),
])
def test_columns_of_both_dialects(tmp_path: Path, text: str, train: list[str], val: list[str]) -> None:
    import pandas as pd

    log = tmp_path / "metrics.csv"
    log.write_text(text)
    assert curve_columns(pd.read_csv(log)) == (train, val)
    png = plot_training_curve(log, tmp_path / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_and_a_log_without_curves(tmp_path: Path) -> None:
    log = tmp_path / "metrics.csv"
    log.write_text(QCNET_LOG)
    assert report_main(["curve", str(log), "-o", str(tmp_path / "c.png")]) == 0 and (tmp_path / "c.png").is_file()
    (tmp_path / "empty.csv").write_text("epoch,step,lr\n0,1,0.1\n")
    with pytest.raises(TrainingLogError, match="empty.csv: no training loss"):
        plot_training_curve(tmp_path / "empty.csv", tmp_path / "x.png")
    assert report_main(["curve", str(tmp_path / "empty.csv"), "-o", str(tmp_path / "x.png")]) == 2
