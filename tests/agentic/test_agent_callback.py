"""A program written by the loop (scripted server) drives TraCSCallback in `trainer.test`, unchanged."""

from __future__ import annotations

import sys
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from chat_server import answer, verdict
from programs import CORRECT, INVERTED, REGULATION

from tracs_plugins.agentic.loop import write_rules
from tracs_plugins.lightning.callback import TraCSCallback
from tracs_plugins.lightning.datamodule import AV2DataModule

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lightning"))
from tracs_standins import ToyForecaster  # noqa: E402

torch.set_num_threads(1)


def _test(tmp_path: Path, rules: str, root: Path, name: str) -> dict:
    cb = TraCSCallback(rules=rules, w=1.0, output_dir=str(tmp_path / name), plots=False, scoring_workers=0)
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        logger=False,
        callbacks=[cb],
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path / name,
    )
    trainer.test(ToyForecaster(), datamodule=AV2DataModule(root, batch_size=4), verbose=False)
    assert cb.results is not None
    return cb.results


def test_loop_output_is_used_by_the_callback(server, clients, tmp_path: Path, synthetic_root: Path) -> None:
    server.script("coder", [answer(INVERTED), answer(f"```\n{CORRECT}```")])
    server.script("judge", [verdict(False, "inverted"), verdict(True)])
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, trace_path=tmp_path / "ped.trace.json")
    assert run.accepted and run.program is not None
    out = tmp_path / "ped.resin"
    out.write_text(run.program)

    written = _test(tmp_path, str(out), synthetic_root, "written")
    shipped = _test(tmp_path, "pedestrians", synthetic_root, "shipped")  # the paper's listing, same meaning
    assert len(written["scenario_id"]) == len(AV2DataModule(synthetic_root).scenario_ids("test"))
    np.testing.assert_array_equal(written["scenario_id"], shipped["scenario_id"])
    np.testing.assert_allclose(written["p_symbolic"], shipped["p_symbolic"], rtol=1e-12)
