"""The run's experiment trackers: CSV always, Weights & Biases offline by default, TensorBoard on request."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger, WandbLogger

from tracs_plugins.pipeline.run_result import RunResult

logger = logging.getLogger(__name__)

__all__ = ["build_loggers", "wandb_logger", "log_run", "log_images"]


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


def _flat(prefix: str, value: Any, out: dict[str, Any]) -> dict[str, Any]:
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flat(f"{prefix}.{key}" if prefix else str(key), item, out)
    else:
        out[prefix] = value if isinstance(value, (int, float, str, bool)) or value is None else str(value)
    return out


def log_run(loggers: Sequence[Any], config: Mapping[str, Any], result: RunResult | None) -> None:
    """The run's settings as the loggers' hyper-parameters (``tracs.*``: backbone, rules, StaR Map, eps,
    agent selection, theta and, from the result, the scoring spec with the rules digest), so tracker runs can
    be grouped, filtered and compared; and Table 1 of the result as a table where a logger takes tables (wandb)
    or text (TensorBoard)."""
    flat = _flat("tracs", {**config, **({"scoring": dict(result.scoring or {})} if result is not None else {})}, {})
    frame = None
    if result is not None and result.metrics:
        from tracs_plugins.reports.table1 import DEFAULT_METRICS, POINT_METRICS, table1_frame

        metrics = [m for m in (*DEFAULT_METRICS, *POINT_METRICS) if m in result.metrics]
        frame = table1_frame(result, metrics)
    for lg in loggers:
        try:
            lg.log_hyperparams(flat)
        except Exception as exc:  # noqa: BLE001 - a tracker's refusal must not lose the run's files
            logger.warning("logger %s did not take the run's settings: %s", type(lg).__name__, exc)
        if frame is None:
            continue
        if hasattr(lg, "log_table"):
            lg.log_table(key="tracs/table1", columns=list(frame.columns), data=frame.astype(str).values.tolist())
        elif isinstance(lg, TensorBoardLogger):
            lg.experiment.add_text("tracs/table1", frame.to_markdown(index=False) if _has_tabulate()
                                   else frame.to_csv(index=False))


def _has_tabulate() -> bool:
    import importlib.util

    return importlib.util.find_spec("tabulate") is not None


def log_images(loggers: Sequence[Any], images: Sequence[Path]) -> None:
    """Pictures to every logger that takes images (wandb); the PNG files are on disk anyway."""
    for lg in loggers:
        if images and hasattr(lg, "log_image"):
            for image in images:
                lg.log_image(key=f"tracs/{image.stem}", images=[str(image)])
