"""``tracs fit|validate|test|predict --config configs/...yaml``: the LightningCLI.

The model is always a :class:`BackboneWrapper` and the data an :class:`AV2DataModule`,
so ``model.backbone`` (a class path + init args) is the one line that swaps the
backbone. The data's time axis is stated once, under ``data``: ``link_arguments``
passes ``num_history_steps``, ``num_future_steps`` and ``dt`` on to the backbone's
arguments of the same names (where it has them).

Loggers come from the ``tracking`` section: CSV always, Weights & Biases (offline
unless ``WANDB_MODE`` says otherwise; ``WANDB_MODE=disabled`` turns it off),
TensorBoard on request. Loggers given under ``trainer.logger`` are kept, and a CSV
logger is added when they lack one.

Every configuration error (an unknown key, a wrong type, an unknown hook name or
module path) is one line naming the file, the key path and the closest valid names,
and exits with status 2 before any work starts.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path
from typing import Any

from jsonargparse import ArgumentError, DefaultHelpFormatter
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from typing_extensions import override

from tracs_plugins.config_io import ConfigError, closest_names, read_yaml_mapping, type_error_reason
from tracs_plugins.lightning.loggers import build_loggers
from tracs_plugins.runtime import configure_threads, quiet_libraries

__all__ = ["TracsCLI", "main"]

logger = logging.getLogger(__name__)

#: Data settings the backbone must agree with; each is linked to the backbone argument of the same name.
LINKED_DATA_SETTINGS: tuple[str, ...] = ("num_history_steps", "num_future_steps", "dt")


class PlainHelpFormatter(DefaultHelpFormatter):
    """Help without reStructuredText markup: ``x`` and :class:`x` read as x in a terminal."""

    @override
    def _expand_help(self, action: Any) -> str:
        return _plain(super()._expand_help(action))

    @override
    def _format_text(self, text: str) -> str:
        return super()._format_text(_plain(text))


def _plain(text: str) -> str:
    text = re.sub(r":(?:class|func|meth|mod|attr|data):`~?([^`]+)`", r"\1", text)
    return re.sub(r"``([^`]+)``", r"\1", text)


class TracsCLI(LightningCLI):
    """LightningCLI with a ``tracking`` section, linked time axis and one-line config errors."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._raw_args = [str(a) for a in (kwargs.get("args") or sys.argv[1:])]  # to name the file of an error
        super().__init__(*args, **kwargs)

    @override
    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument("--tracking.save_dir", type=str, default="runs", help="folder of run directories")
        parser.add_argument("--tracking.name", type=str | None, default=None,
                            help="run name (default: <subcommand>-<backbone class>)")
        parser.add_argument("--tracking.version", type=str | None, default=None, help="run version (default: next free)")
        parser.add_argument("--tracking.project", type=str, default="tracs", help="Weights & Biases project")
        parser.add_argument("--tracking.wandb", type=bool, default=True,
                            help="log to Weights & Biases (offline unless WANDB_MODE says otherwise)")
        parser.add_argument("--tracking.tensorboard", type=bool, default=False, help="also log to TensorBoard")
        parser.add_argument("--tracking.torch_threads", type=int | None, default=None,
                            help="torch intra-op threads (default: the cores left by data and scoring workers)")
        for name in LINKED_DATA_SETTINGS:
            parser.link_arguments(f"data.{name}", f"model.backbone.init_args.{name}")

    @override
    def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
        try:
            super().parse_arguments(parser, args)
        except ArgumentError as exc:
            raise _config_error(str(exc), list(args or []), self) from None

    @override
    def instantiate_classes(self) -> None:
        from tracs_plugins.adapters import HookPathError

        try:
            super().instantiate_classes()
        except HookPathError as exc:
            hooks = dict(self._subconfig()["model"].get("hooks") or {})
            name = next((n for n, path in hooks.items() if path == exc.path), None)
            key = f"model.hooks.{name}" if name else "model.hooks"
            raise ConfigError(f"{_where(self._args, key)}: '{key}': {exc}", key=key) from None
        except ConfigError as exc:  # a constructor's check with a key relative to its section
            if not exc.key:
                raise ConfigError(f"{_sources(self._args)}: {exc}") from None
            where, key = _locate(self._args, exc.key)
            raise ConfigError(f"{where}: '{key}': {exc}", key=key) from None
        except (ValueError, TypeError) as exc:  # a constructor's own check of its arguments
            raise ConfigError(f"{_sources(self._args)}: {exc}") from None
        cfg = self._subconfig()
        tracking = dict(cfg.get("tracking") or {})
        backbone = getattr(self.model, "backbone_class", type(self.model).__name__).rsplit(".", 1)[-1]
        name = tracking.get("name") or f"{self.subcommand or 'run'}-{backbone}"
        configured = cfg["trainer"].get("logger")
        existing = list(self.trainer.loggers) if configured not in (None, True, False) else []
        self.trainer.loggers = build_loggers(tracking, name, existing)
        scoring = sum(int(getattr(cb, "scoring_workers", 0) or 0) for cb in self.trainer.callbacks)
        threads = configure_threads(int(cfg["data"].get("num_workers") or 0) + scoring, tracking.get("torch_threads"))
        logger.info("run folder: %s (torch threads: %d)", self.trainer.log_dir, threads)

    def before_predict(self) -> None:
        """Do not keep every prediction in memory when a cache writer stores them."""
        from lightning.pytorch.callbacks import BasePredictionWriter

        sub = self.config_init[self.subcommand]
        if sub.get("return_predictions") is None and any(isinstance(cb, BasePredictionWriter)
                                                         for cb in self.trainer.callbacks):
            sub["return_predictions"] = False

    # -- helpers -------------------------------------------------------------------------
    @property
    def _args(self) -> list[str]:
        return self._raw_args

    def _subconfig(self) -> Any:
        return self.config[self.subcommand] if self.subcommand else self.config

    @override
    def setup_parser(self, add_subcommands: bool, main_kwargs: dict[str, Any], subparser_kwargs: dict[str, Any]) -> None:
        main_kwargs = {**main_kwargs, "exit_on_error": False}  # errors become one line, see parse_arguments
        subparser_kwargs = {k: {**v, "exit_on_error": False} for k, v in subparser_kwargs.items()}
        for name in self.subcommands():
            subparser_kwargs.setdefault(name, {"exit_on_error": False})
        super().setup_parser(add_subcommands, main_kwargs, subparser_kwargs)


# -- one-line configuration errors ---------------------------------------------------------
def _config_files(args: list[str]) -> list[Path]:
    files = []
    for i, a in enumerate(args):
        if a in ("-c", "--config") and i + 1 < len(args):
            files.append(Path(args[i + 1]))
        elif a.startswith("--config="):
            files.append(Path(a.split("=", 1)[1]))
    return files


def _walk(node: Any, parts: list[str]) -> bool:
    """Whether ``parts`` is a key path of ``node`` (lists, class_path and init_args levels are transparent)."""
    if not parts:
        return True
    if isinstance(node, list):
        return any(_walk(item, parts) for item in node)
    if not isinstance(node, dict):
        return False
    if parts[0] in node and _walk(node[parts[0]], parts[1:]):
        return True
    return "init_args" in node and _walk(node["init_args"], parts)


def _locate(args: list[str], key: str) -> tuple[str, str]:
    """``(where, full key path)`` of ``key``: the config file that sets it (later files override earlier
    ones), or the command line. A key relative to a section (a constructor's ``hooks.x``) is looked up
    under each section too (``model.hooks.x``)."""
    files = list(reversed(_config_files(args)))
    for full in (key, *(f"{section}.{key}" for section in ("model", "data", "trainer"))):
        for path in files:
            try:
                if _walk(read_yaml_mapping(path, "config"), full.split(".")):
                    return str(path), full
            except ConfigError:
                continue
        if any(a.startswith(f"--{full}") for a in args):
            return "command line", full
    return _sources(args), key


def _where(args: list[str], key: str) -> str:
    return _locate(args, key)[0]


def _sources(args: list[str]) -> str:
    files = _config_files(args)
    return ", ".join(map(str, files)) if files else "command line"


def _keys_of(cli: TracsCLI, section: str) -> list[str]:
    """Valid option names directly under ``section`` of the subcommand's parser."""
    subcommand = cli._raw_args[0] if cli._raw_args else ""
    parser = getattr(cli, "_subcommand_parsers", {}).get(subcommand) or getattr(cli, "parser", None)
    names: set[str] = set()
    for action in getattr(parser, "_actions", []) if parser is not None else []:
        dest = str(getattr(action, "dest", ""))
        if section and dest.startswith(section + "."):
            names.add(dest[len(section) + 1 :].split(".")[0])
        elif not section:
            names.add(dest.split(".")[0])
    return sorted(names)


def _class_keys(class_path: str) -> list[str]:
    from tracs_plugins.lightning.wrapper import backbone_arguments

    try:
        return sorted(backbone_arguments(class_path))
    except (ImportError, TypeError, ValueError):  # not importable: no suggestions, the message still names it
        return []


_NESTED_TOKEN = re.compile(
    r'Parser key "(?P<key>[\w.]+)"|class_path \'(?P<cls>[\w.]+)\'|(?:Option|Key) \'(?P<leaf>[\w.]+)\' is not (?:accepted|expected)'
)


def _nested_unknown(text: str) -> tuple[str, list[str], str, str] | None:
    """(outer key, inner keys, innermost class path, unknown leaf) of an unknown key inside a class's
    arguments, however deep (``trainer.callbacks`` -> TraCSCallback -> ``starmap`` -> StarMapConfig)."""
    keys: list[str] = []
    classes: list[str] = []
    for match in _NESTED_TOKEN.finditer(text):
        if match["leaf"]:
            if not keys or not classes:
                return None
            return keys[0], keys[1:], classes[-1], match["leaf"]
        if match["key"]:
            keys.append(match["key"])
        else:
            classes.append(match["cls"])
    return None


def _config_error(message: str, args: list[str], cli: TracsCLI) -> ConfigError:
    """jsonargparse's multi-line parse error as one line: file, key path, closest valid names."""
    text = " ".join(message.split())
    unknown = re.search(r"does not accept option '([\w.]+)'", text)  # Subcommand / Group / Parser ...
    if unknown:
        key = unknown.group(1)
        section, _, leaf = key.rpartition(".")
        close = closest_names(leaf, _keys_of(cli, section))
        hint = f"; did you mean {' or '.join(repr((section + '.' if section else '') + c) for c in close)}?" if close else ""
        return ConfigError(f"{_where(args, key)}: unknown key '{key}'{hint}", key=key)
    nested = _nested_unknown(text)
    if nested:
        parent, inner, class_path, leaf = nested
        key = ".".join([f"{parent}.init_args", *inner, leaf])
        close = closest_names(leaf, _class_keys(class_path))
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        return ConfigError(
            f"{_where(args, '.'.join([parent, *inner, leaf]))}: unknown key '{key}' for {class_path}{hint}", key=key
        )
    typed = re.search(r'Parser key "([\w.]+)": (.*)', text)
    if typed:
        key, reason = typed.groups()
        return ConfigError(f"{_where(args, key)}: '{key}': {type_error_reason(reason)}", key=key)
    return ConfigError(f"{_sources(args)}: {text}")


def _known_errors() -> tuple[type[BaseException], ...]:
    from tracs_plugins.adapters import BackboneCheckpointError, BackboneSetupError, HookPathError
    from tracs_plugins.cache import CacheError
    from tracs_plugins.errors import TracsError
    from tracs_plugins.lightning.datamodule import DataRootError
    from tracs_plugins.scene import SceneError

    # every project error derives from TracsError; the named ones are listed for readers
    return (TracsError, ConfigError, CacheError, BackboneCheckpointError, BackboneSetupError, DataRootError,
            HookPathError, SceneError, FileNotFoundError)


def main(argv: list[str]) -> int:
    """Run one LightningCLI subcommand; ``argv`` starts with it (``["test", "--config", ...]``)."""
    logging.basicConfig(level=os.environ.get("TRACS_LOG_LEVEL", "INFO"), format="%(levelname)s %(name)s: %(message)s")
    quiet_libraries()
    from tracs_plugins.lightning.datamodule import AV2DataModule
    from tracs_plugins.lightning.wrapper import BackboneWrapper

    command = argv[0] if argv else ""
    try:
        TracsCLI(
            BackboneWrapper,
            AV2DataModule,
            args=list(argv),
            save_config_kwargs={"overwrite": True},
            parser_kwargs={"prog": "tracs", "default_env": False, "formatter_class": PlainHelpFormatter},
            seed_everything_default=0,
        )
    except SystemExit as exc:  # --help, or jsonargparse reporting a bad command line
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except _known_errors() as exc:
        from tracs_plugins.errors import debug_enabled

        if debug_enabled():
            raise
        print(f"tracs {command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        _finish_wandb()
    return 0


def _finish_wandb() -> None:
    """Close this process's W&B run so a next in-process run gets its own directory."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()
