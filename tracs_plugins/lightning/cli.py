"""``tracs fit|validate|test|predict --config configs/...yaml``: the LightningCLI.

The model is always a :class:`BackboneWrapper` and the data an :class:`AV2DataModule`,
so ``model.backbone`` (a class path + init args) is the one line that swaps the
backbone. Loggers come from the ``tracking`` section: CSV always, Weights & Biases
(offline unless ``WANDB_MODE`` says otherwise; ``WANDB_MODE=disabled`` turns it off),
TensorBoard on request. Loggers given under ``trainer.logger`` are kept, and a CSV
logger is added when they lack one.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Any

from lightning.pytorch.cli import LightningCLI
from lightning.pytorch.loggers import CSVLogger, Logger
from typing_extensions import override

__all__ = ["TracsCLI", "main", "build_loggers"]

logger = logging.getLogger(__name__)


def build_loggers(tracking: dict[str, Any], name: str, existing: list[Logger] | None = None) -> list[Logger]:
    """The run's loggers: ``existing`` (user-configured) + CSV (always) + W&B + TensorBoard."""
    save_dir = str(tracking.get("save_dir") or "runs")
    loggers = list(existing or [])
    version = tracking.get("version")
    if not any(isinstance(lg, CSVLogger) for lg in loggers):
        csv = CSVLogger(save_dir=save_dir, name=name, version=version)
        loggers.insert(0, csv)  # first logger sets trainer.log_dir: the run folder
    run_dir = Path(loggers[0].log_dir or save_dir)
    mode = os.environ.setdefault("WANDB_MODE", "offline")
    if tracking.get("wandb", True) and mode != "disabled":
        from lightning.pytorch.loggers import WandbLogger

        if not any(isinstance(lg, WandbLogger) for lg in loggers):
            loggers.append(WandbLogger(project=tracking.get("project") or "tracs", name=name,
                                       save_dir=str(run_dir), offline=mode == "offline"))
    if tracking.get("tensorboard", False):
        from lightning.pytorch.loggers import TensorBoardLogger

        if not any(isinstance(lg, TensorBoardLogger) for lg in loggers):
            loggers.append(TensorBoardLogger(save_dir=str(run_dir), name="tensorboard", version=""))
    return loggers


class TracsCLI(LightningCLI):
    """LightningCLI with a ``tracking`` section and TraCS defaults."""

    @override
    def add_arguments_to_parser(self, parser: Any) -> None:
        parser.add_argument("--tracking.save_dir", type=str, default="runs", help="folder of run directories")
        parser.add_argument("--tracking.name", type=str | None, default=None,
                            help="run name (default: <subcommand>-<backbone class>)")
        parser.add_argument("--tracking.version", type=str | None, default=None, help="run version (default: next free)")
        parser.add_argument("--tracking.project", type=str, default="tracs", help="Weights & Biases project")
        parser.add_argument("--tracking.wandb", type=bool, default=True,
                            help="log to Weights & Biases (offline unless WANDB_MODE says otherwise)")
        parser.add_argument("--tracking.tensorboard", type=bool, default=False, help="also log to TensorBoard")

    @override
    def instantiate_classes(self) -> None:
        super().instantiate_classes()
        cfg = self.config[self.subcommand] if self.subcommand else self.config
        tracking = dict(cfg.get("tracking") or {})
        backbone = getattr(self.model, "backbone_class", type(self.model).__name__).rsplit(".", 1)[-1]
        name = tracking.get("name") or f"{self.subcommand or 'run'}-{backbone}"
        configured = cfg["trainer"].get("logger")
        existing = list(self.trainer.loggers) if configured not in (None, True, False) else []
        self.trainer.loggers = build_loggers(tracking, name, existing)
        logger.info("run folder: %s", self.trainer.log_dir)

    def before_predict(self) -> None:
        """Do not keep every prediction in memory when a cache writer stores them."""
        from lightning.pytorch.callbacks import BasePredictionWriter

        sub = self.config_init[self.subcommand]
        if sub.get("return_predictions") is None and any(isinstance(cb, BasePredictionWriter)
                                                         for cb in self.trainer.callbacks):
            sub["return_predictions"] = False


def _known_errors() -> tuple[type[BaseException], ...]:
    from tracs_plugins.cache import CacheError
    from tracs_plugins.lightning.checkpoint import BackboneCheckpointError
    from tracs_plugins.lightning.datamodule import DataRootError
    from tracs_plugins.lightning.hooks import HookPathError
    from tracs_plugins.scene import SceneError

    return (CacheError, BackboneCheckpointError, DataRootError, HookPathError, SceneError)


def main(argv: list[str]) -> int:
    """Run one LightningCLI subcommand; ``argv`` starts with it (``["test", "--config", ...]``)."""
    import warnings

    warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch_geometric")
    # the `tracs` console script passes sys.argv[1:] on as `args`; that is intended here
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
    # W&B creates its folder inside the run folder before the CSV logger writes metrics.csv there
    warnings.filterwarnings("ignore", message=r"Experiment logs directory .* exists and is not empty")
    from tracs_plugins.lightning.datamodule import AV2DataModule
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    logging.basicConfig(level=os.environ.get("TRACS_LOG_LEVEL", "INFO"), format="%(levelname)s %(name)s: %(message)s")
    try:
        TracsCLI(
            BackboneWrapper,
            AV2DataModule,
            args=list(argv),
            save_config_kwargs={"overwrite": True},
            parser_kwargs={"prog": "tracs", "default_env": False},
            seed_everything_default=0,
        )
    except SystemExit as exc:  # jsonargparse reports bad arguments this way
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except _known_errors() as exc:
        if os.environ.get("TRACS_DEBUG"):
            raise
        print(f"tracs {argv[0] if argv else ''}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        _finish_wandb()
    return 0


def _finish_wandb() -> None:
    """Close this process's W&B run so a next in-process run gets its own directory."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()
