"""The run's experiment trackers: CSV always, Weights & Biases offline by default, TensorBoard on request."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger, WandbLogger

__all__ = ["build_loggers", "wandb_logger"]


def wandb_logger(project: str, save_dir: str | Path, name: str | None = None) -> WandbLogger:
    """A W&B logger, offline unless ``WANDB_MODE`` says otherwise (no network by default).

    Lightning passes ``anonymous=None`` to ``wandb.init`` whatever the user asked, and
    wandb >= 0.19 warns about that setting on every run; it has no effect, so it is
    not passed.
    """
    mode = os.environ.setdefault("WANDB_MODE", "offline")
    logger = WandbLogger(project=project, name=name, save_dir=str(save_dir), offline=mode == "offline")
    if logger._wandb_init.get("anonymous") is None:  # noqa: SLF001 - see docstring
        logger._wandb_init.pop("anonymous", None)  # noqa: SLF001
    return logger


def build_loggers(tracking: dict[str, Any], name: str, existing: list[Logger] | None = None) -> list[Logger]:
    """The run's loggers: ``existing`` (user-configured) + CSV (always) + W&B + TensorBoard.

    ``tracking`` holds ``save_dir``, ``version``, ``project``, ``wandb`` and
    ``tensorboard`` (the ``tracking`` section of the configs). ``WANDB_MODE=disabled``
    turns W&B off.
    """
    save_dir = str(tracking.get("save_dir") or "runs")
    loggers = list(existing or [])
    if not any(isinstance(lg, CSVLogger) for lg in loggers):
        csv = CSVLogger(save_dir=save_dir, name=name, version=tracking.get("version"))
        loggers.insert(0, csv)  # first logger sets trainer.log_dir: the run folder
    run_dir = Path(loggers[0].log_dir or save_dir)
    mode = os.environ.setdefault("WANDB_MODE", "offline")
    if tracking.get("wandb", True) and mode != "disabled" and not any(isinstance(lg, WandbLogger) for lg in loggers):
        loggers.append(wandb_logger(tracking.get("project") or "tracs", run_dir, name))
    if tracking.get("tensorboard", False) and not any(isinstance(lg, TensorBoardLogger) for lg in loggers):
        loggers.append(TensorBoardLogger(save_dir=str(run_dir), name="tensorboard", version=""))
    return loggers
