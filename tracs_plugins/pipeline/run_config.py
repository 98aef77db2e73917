"""The scoring settings of a LightningCLI run config, read without Lightning.

``tracs trust fit`` / ``evaluate`` take the YAML files ``tracs test`` takes (e.g.
``configs/backbone/qcnet.yaml``) and read from them what ``TraCSCallback`` will score
with: the init args of the ``TraCSCallback`` entry under ``trainer.callbacks`` (rules,
StaR Map settings, eps, agent selection, metric convention) and the ``data`` section's
time axis (``num_history_steps``, ``dt``). Several files combine as LightningCLI combines
them: later files override earlier ones key by key, a ``trainer.callbacks`` list replaces
the one before it.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tracs_plugins.config_io import ConfigError, closest_names, read_yaml_mapping
from tracs_plugins.metrics.functional import check_convention
from tracs_plugins.other_agents import agent_selection_from
from tracs_plugins.pipeline.scoring_spec import ScoringSettings, starmap_from
from tracs_plugins.resources import DEFAULT_RULES, resolve_rules
from tracs_plugins.scoring import DEFAULT_EPS

__all__ = ["CALLBACK_ARGUMENTS", "RUN_CONFIG_SECTIONS", "is_run_config", "read_run_config"]

#: Top-level sections that make a YAML file a LightningCLI run config (not a trust config).
RUN_CONFIG_SECTIONS: tuple[str, ...] = ("trainer", "model", "data")

#: Every ``TraCSCallback`` argument (a test keeps this equal to its signature), to name typos.
CALLBACK_ARGUMENTS: tuple[str, ...] = (
    "rules", "starmap", "trust_checkpoint", "theta", "w", "output_dir", "data_root", "split", "write_submission",
    "ks", "scoring_workers", "max_pending", "eps", "backbone_name", "plots", "metric_convention", "agent_selection",
    "report",
)

log = logging.getLogger(__name__)


def is_run_config(data: Mapping[str, Any]) -> bool:
    """Whether a YAML mapping is a LightningCLI run config (it has a ``trainer``, ``model`` or ``data`` section)."""
    return any(section in data for section in RUN_CONFIG_SECTIONS)


def _is_tracs_callback(entry: Any) -> bool:
    return isinstance(entry, Mapping) and str(entry.get("class_path", "")).rsplit(".", 1)[-1] == "TraCSCallback"


def _section(data: Mapping[str, Any], name: str, path: Path) -> dict[str, Any]:
    value = data.get(name)
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{path}: expected '{name}' to be a mapping but got {type(value).__name__}", key=name)
    return dict(value)


def _callback_args(paths: Sequence[Path]) -> tuple[dict[str, Any], str]:
    """Init args of the run's one TraCSCallback and where they are (``{}`` without one)."""
    callbacks: list[Any] = []
    source = ", ".join(map(str, paths))
    for path in paths:
        trainer = _section(read_yaml_mapping(path, "run config"), "trainer", path)
        if "callbacks" in trainer:
            value = trainer["callbacks"]
            callbacks = list(value) if isinstance(value, list) else [value]
            source = str(path)
    entries = [(i, cb) for i, cb in enumerate(callbacks) if _is_tracs_callback(cb)]
    if len(entries) > 1:
        raise ConfigError(f"{source}: trainer.callbacks holds {len(entries)} TraCSCallback entries (at positions "
                          f"{[i for i, _ in entries]}); keep one", key="trainer.callbacks")
    if not entries:
        log.warning("%s: no TraCSCallback under trainer.callbacks; scoring with the callback's defaults "
                    "(rules 'all', default StaR Map, eps, agent selection)", source)
        return {}, f"{source} (no TraCSCallback under trainer.callbacks: its defaults)"
    index, entry = entries[0]
    args = entry.get("init_args") or {}
    where = f"{source}: trainer.callbacks[{index}].init_args"
    if not isinstance(args, Mapping):
        raise ConfigError(f"{where}: expected a mapping but got {type(args).__name__}", key="trainer.callbacks")
    unknown = [k for k in args if k not in CALLBACK_ARGUMENTS]
    if unknown:
        close = closest_names(str(unknown[0]), CALLBACK_ARGUMENTS)
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        raise ConfigError(f"{where}: unknown TraCSCallback argument {unknown[0]!r}{hint}", key=str(unknown[0]))
    return dict(args), where


def _data_axis(paths: Sequence[Path]) -> tuple[int | None, float | None]:
    """``data.num_history_steps`` and ``data.dt`` as the files set them (None where none does)."""
    data: dict[str, Any] = {}
    for path in paths:
        section = _section(read_yaml_mapping(path, "run config"), "data", path)
        section = dict(section.get("init_args") or {}) if "class_path" in section else section
        for name in ("num_history_steps", "dt"):
            if name in section:
                data[name] = (section[name], path)
    steps, dt = None, None
    if "num_history_steps" in data:
        value, path = data["num_history_steps"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{path}: 'data.num_history_steps': expected an int >= 1, got {value!r}",
                              key="data.num_history_steps")
        steps = int(value)
    if "dt" in data:
        value, path = data["dt"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise ConfigError(f"{path}: 'data.dt': expected a number > 0 (seconds), got {value!r}", key="data.dt")
        dt = float(value)
    return steps, dt


def read_run_config(paths: Sequence[str | Path]) -> ScoringSettings:
    """What ``TraCSCallback`` scores with under these run config files (LightningCLI order).

    Raises:
        ConfigError: an unreadable file, two TraCSCallback entries, an unknown callback
            argument, or a value that does not validate; the message names the file and key.
    """
    files = [Path(p) for p in paths]
    if not files:
        raise ValueError("Expected at least one run config file")
    args, where = _callback_args(files)
    try:
        rules = args.get("rules", DEFAULT_RULES)
        if rules is None or not isinstance(rules, str | list):
            raise ValueError(f"expected a .resin path, a shipped program's name or a list of them, got {rules!r}")
        resolve_rules(rules)  # a missing file is named with the config key, before any work
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(f"{where}: 'rules': {exc}", key="rules") from None
    try:
        starmap = starmap_from(args.get("starmap"), source=where)
    except TypeError as exc:
        raise ConfigError(f"{where}: 'starmap': {exc}", key="starmap") from None
    eps = args.get("eps", DEFAULT_EPS)
    if isinstance(eps, bool) or not isinstance(eps, int | float):
        raise ConfigError(f"{where}: 'eps': expected a number in (0, 1), got {eps!r}", key="eps")
    try:
        selection = agent_selection_from(args.get("agent_selection"))
        convention = check_convention(args.get("metric_convention", "av2"))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    steps, dt = _data_axis(files)
    return ScoringSettings(rules if isinstance(rules, str) else list(rules), starmap, float(eps), selection,
                           convention, steps, dt, source=where)
