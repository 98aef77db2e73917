"""Per-stage thread choice and a quiet terminal (tracs_plugins.runtime)."""

from __future__ import annotations

import logging

import pytest
import torch

from tracs_plugins import runtime


@pytest.mark.parametrize(
    ("cores", "others", "requested", "expected"),
    [
        (2, 1, None, 1),   # the dev machine, fit with one loader worker: the shared-core slowdown case
        (2, 2, None, 1),   # test stage with 2 scoring processes: never 0
        (2, 0, None, 2),
        (16, 2, None, 8),  # capped: small models gain nothing beyond that on CPU
        (16, 2, 3, 3),     # an explicit setting wins
    ],
)
def test_threads_are_the_cores_the_stage_leaves(monkeypatch: pytest.MonkeyPatch, cores: int, others: int,
                                                requested: int | None, expected: int) -> None:
    monkeypatch.setattr(runtime, "available_cores", lambda: cores)
    assert runtime.choose_threads(others, requested) == expected


def test_configure_threads_sets_torch_and_rejects_nonsense() -> None:
    before = torch.get_num_threads()
    try:
        assert runtime.configure_threads(requested=1) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    with pytest.raises(ValueError, match="torch_threads"):
        runtime.choose_threads(requested=0)


def test_lightning_tips_are_dropped(caplog: pytest.LogCaptureFixture) -> None:
    import lightning.pytorch as pl

    runtime.quiet_libraries()
    with caplog.at_level(logging.INFO, logger="lightning.pytorch"), caplog.at_level(logging.INFO):
        pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu",
                   enable_model_summary=False)
    assert caplog.records, "Lightning logs its device summary at INFO"
    assert not [r for r in caplog.records if "💡" in r.getMessage()]


def test_lightning_lines_print_once_beside_a_root_handler(capsys: pytest.CaptureFixture[str]) -> None:
    """Lightning prints through its own handler; with a root handler too, each INFO line came twice."""
    import lightning.pytorch  # noqa: F401  (installs Lightning's handler on the "lightning" logger)

    own = logging.getLogger("lightning")
    root = logging.getLogger()
    printer = logging.StreamHandler()  # Lightning's own, as its import installs it without a root handler
    own.addHandler(printer)
    ours = logging.StreamHandler()
    root.addHandler(ours)
    rank_zero = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    chain = [rank_zero, logging.getLogger("lightning.pytorch"), own]  # other tests lower them (tracs demo)
    levels = [lg.level for lg in chain]
    for lg in chain:
        lg.setLevel(logging.INFO)
    try:
        runtime.quiet_libraries()
        rank_zero.info("GPU available: False")
        assert capsys.readouterr().err.count("GPU available: False") == 1
    finally:
        root.removeHandler(ours)
        own.removeHandler(printer)
        for lg, level in zip(chain, levels, strict=True):
            lg.setLevel(level)
