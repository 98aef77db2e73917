"""The one way to make a :class:`ScoringSpec`, and the record a trust gate keeps of it.

A trust gate is only valid for the TraCS scores it was fitted on. ``TraCSCallback``,
``tracs trust fit`` and ``tracs trust evaluate`` therefore all build their spec with
:func:`build_scoring_spec` (rules, StaR Map settings, eps, the data's history length and
``dt``, the agent selection), the fit stores :func:`spec_record` of it in the gate
checkpoint, and whoever applies the gate compares its own record with
:func:`check_fitted_spec`, which names the first setting that differs.

``dt`` belongs to the data (``AV2DataModule(dt=...)``, recorded in the prediction cache's
manifest). The StaR Map (``starmap.dt``: kinematics divide by it) and the agent selection
(``agent_selection.dt``: speeds of the other agents' predictions) follow it; setting either
explicitly to another value is an error.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from tracs_plugins.config_io import ConfigError, load_config
from tracs_plugins.constants import AV2_DT, AV2_HISTORY_STEPS
from tracs_plugins.metrics.functional import check_convention
from tracs_plugins.other_agents import AgentSelection, agent_selection_from
from tracs_plugins.pipeline.scoring_pool import ScoringSpec
from tracs_plugins.resources import DEFAULT_RULES, resolve_rules
from tracs_plugins.scoring import DEFAULT_EPS
from tracs_plugins.starmap import StarMapConfig

__all__ = [
    "ScoringSettings",
    "ScoringSpecMismatch",
    "UncheckedGateWarning",
    "build_scoring_spec",
    "starmap_from",
    "rules_digest",
    "spec_record",
    "first_difference",
    "check_fitted_spec",
    "check_fitted_convention",
]

#: Version of :func:`spec_record`'s layout (stored with it).
SPEC_RECORD_VERSION = 1

_T = TypeVar("_T", StarMapConfig, AgentSelection)


class ScoringSpecMismatch(ConfigError):
    """A trust gate applied to scores made with other settings than the ones it was fitted on."""


class UncheckedGateWarning(UserWarning):
    """A trust gate whose checkpoint records no scoring spec, so nothing could be checked."""


def starmap_from(value: Any, source: str = "scoring settings") -> StarMapConfig | None:
    """A :class:`StarMapConfig` from None, a config or a mapping of its fields (keys and types checked)."""
    if value is None or isinstance(value, StarMapConfig):
        return value
    if isinstance(value, Mapping):
        return load_config(StarMapConfig, value, source=source, prefix="starmap.")
    raise TypeError(f"Expected `starmap` to be a StarMapConfig, a mapping of its fields or None but got "
                    f"{type(value).__name__}")


def _follow_data_dt(settings: _T, name: str, dt: float, source: str) -> _T:
    """``settings`` with the data's ``dt``; an explicit, different ``dt`` is an error naming ``name.dt``."""
    if float(settings.dt) == float(dt):
        return settings
    if settings.dt != AV2_DT:  # set explicitly, and differently from the data
        raise ConfigError(
            f"{source}: {name}.dt = {settings.dt} s but the data's dt = {dt} s; leave {name}.dt unset "
            "(it follows the data) or make the two agree",
            key=f"{name}.dt",
        )
    return replace(settings, dt=float(dt))


def build_scoring_spec(
    rules: str | Path | Sequence[str | Path] = DEFAULT_RULES,
    starmap: StarMapConfig | Mapping[str, Any] | None = None,
    eps: float = DEFAULT_EPS,
    agent_selection: AgentSelection | Mapping[str, Any] | None = None,
    *,
    num_history_steps: int | None = None,
    dt: float | None = None,
    source: str = "scoring settings",
) -> ScoringSpec:
    """The :class:`ScoringSpec` of these settings: the only constructor the package uses.

    Args:
        rules: .resin file(s) or shipped program names (checked to exist).
        starmap: StaR Map settings (None: the defaults); its ``dt`` follows ``dt``.
        eps: clamp of P(C) before the log of eq. 3.
        agent_selection: filter of the backbone's other-agent predictions (None: every valid one);
            its ``dt`` follows ``dt``.
        num_history_steps: the data's observed steps (None: AV2's).
        dt: the data's step in seconds (None: the StaR Map's own, AV2's by default).
        source: where the settings came from, named in errors.

    Raises:
        ConfigError: a ``dt`` set explicitly and differently from the data's, a bad ``eps``
            or history length, or StaR Map settings that do not validate.
        FileNotFoundError: a rules file that does not exist.
    """
    paths = resolve_rules(rules)
    config = starmap_from(starmap, source) or StarMapConfig()
    try:
        selection = agent_selection_from(agent_selection)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {exc}", key="agent_selection") from None
    if isinstance(eps, bool) or not isinstance(eps, int | float) or not 0.0 < float(eps) < 1.0:
        raise ConfigError(f"{source}: expected `eps` (the clamp of P(C) in eq. 3) in (0, 1) but got {eps!r}", key="eps")
    steps = AV2_HISTORY_STEPS if num_history_steps is None else num_history_steps
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"{source}: expected `num_history_steps` to be an int >= 1 but got {steps!r}",
                          key="num_history_steps")
    if dt is not None:
        if isinstance(dt, bool) or not isinstance(dt, int | float) or not float(dt) > 0:
            raise ConfigError(f"{source}: expected the data's `dt` to be a number > 0 seconds but got {dt!r}", key="dt")
        config = _follow_data_dt(config, "starmap", float(dt), source)
        if selection is not None:
            selection = _follow_data_dt(selection, "agent_selection", float(dt), source)
    return ScoringSpec(paths, config, float(eps), int(steps), selection)


@dataclass(frozen=True)
class ScoringSettings:
    """Scoring settings as a config states them, before the data's time axis is known.

    ``tracs trust fit`` / ``evaluate`` read them from the run config the callback reads
    (:func:`tracs_plugins.pipeline.run_config.read_run_config`); ``num_history_steps`` and
    ``dt`` are the config's ``data`` values, None where it does not set them.

    Attributes:
        rules, starmap, eps, agent_selection: as ``TraCSCallback``'s arguments.
        metric_convention: the callback's metric convention (theta is chosen under it).
        num_history_steps, dt: the run config's ``data.num_history_steps`` / ``data.dt``.
        source: where they came from, for messages.
    """

    rules: str | Path | Sequence[str | Path] = DEFAULT_RULES
    starmap: StarMapConfig | None = None
    eps: float = DEFAULT_EPS
    agent_selection: AgentSelection | None = None
    metric_convention: str = "av2"
    num_history_steps: int | None = None
    dt: float | None = None
    source: str = "scoring settings"

    def __post_init__(self) -> None:
        check_convention(self.metric_convention)

    def spec(self, num_history_steps: int | None = None, dt: float | None = None) -> ScoringSpec:
        """:func:`build_scoring_spec` of these settings with the data's time axis (defaults: this config's)."""
        return build_scoring_spec(
            self.rules, self.starmap, self.eps, self.agent_selection,
            num_history_steps=self.num_history_steps if num_history_steps is None else num_history_steps,
            dt=self.dt if dt is None else dt, source=self.source,
        )


def rules_digest(rules: Sequence[str | Path]) -> str:
    """sha256 of the rule files' text, in order (the file names and folders do not count)."""
    h = hashlib.sha256()
    for path in map(Path, rules):
        try:
            h.update(path.read_bytes())
        except OSError as exc:
            raise FileNotFoundError(f"{path}: cannot read the rules file ({exc})") from exc
        h.update(b"\n\x00\n")
    return h.hexdigest()


def spec_record(spec: ScoringSpec) -> dict[str, Any]:
    """What a gate checkpoint keeps of the spec its scores were made with (plain values)."""
    return {
        "version": SPEC_RECORD_VERSION,
        "rules": [Path(r).name for r in spec.rules],
        "rules_paths": [str(r) for r in spec.rules],
        "rules_digest": rules_digest(spec.rules),
        "starmap": asdict(spec.starmap or StarMapConfig()),
        "eps": float(spec.eps),
        "num_history_steps": int(spec.num_history_steps),
        "agent_selection": None if spec.agent_selection is None else asdict(spec.agent_selection),
    }


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for key in value:
            _flatten(f"{prefix}.{key}", value[key], out)
    else:
        out[prefix] = value


def _settings(record: Mapping[str, Any]) -> dict[str, Any]:
    """The compared settings of a record, flat and in the order messages name them."""
    out: dict[str, Any] = {"rules": record.get("rules_digest")}
    _flatten("starmap", dict(record.get("starmap") or {}), out)
    out["eps"] = record.get("eps")
    out["num_history_steps"] = record.get("num_history_steps")
    selection = record.get("agent_selection")
    if selection is None:
        out["agent_selection"] = None
    else:
        _flatten("agent_selection", dict(selection), out)
    return out


_MISSING = object()


def first_difference(recorded: Mapping[str, Any], current: Mapping[str, Any]) -> str | None:
    """The first setting (dotted key, e.g. ``starmap.num_samples``) whose values differ; None if none does."""
    before, now = _settings(recorded), _settings(current)
    for key in [*now, *(k for k in before if k not in now)]:
        if key.startswith("agent_selection") and ("agent_selection" in before) != ("agent_selection" in now):
            return "agent_selection"  # null on one side, a filter on the other
        if before.get(key, _MISSING) != now.get(key, _MISSING):
            return key
    return None


def _show(record: Mapping[str, Any], key: str) -> str:
    """``key=value`` as a message shows it (the rules by file names and text digest)."""
    if key == "rules":
        return f"rules={list(record.get('rules') or [])} (text sha256 {str(record.get('rules_digest'))[:12]})"
    if key == "agent_selection":
        value = record.get("agent_selection")
        return f"agent_selection={'null (every valid agent)' if value is None else dict(value)}"
    value = _settings(record).get(key, _MISSING)
    return f"{key}={'<unset>' if value is _MISSING else repr(value) if isinstance(value, str) else value}"


_HINTS = {
    "starmap.dt": " (dt follows the data: `data.dt` of the run config, the cache manifest's `dt`)",
    "agent_selection.dt": " (dt follows the data: `data.dt` of the run config, the cache manifest's `dt`)",
    "num_history_steps": " (the data's `data.num_history_steps`)",
}


def check_fitted_spec(
    recorded: Mapping[str, Any] | None,
    current: Mapping[str, Any],
    checkpoint: str | Path,
    consumer: str = "this callback",
) -> None:
    """Refuse a gate fitted on scores made otherwise than ``current`` (both :func:`spec_record`\\ s).

    A checkpoint without a record (written before gates recorded their spec, or fitted on
    precomputed scores) cannot be checked: one :class:`UncheckedGateWarning` per checkpoint
    and process says so, and the gate is used.

    Raises:
        ScoringSpecMismatch: naming the first setting that differs, both values and the fix.
    """
    if recorded is None:
        _warn_once(checkpoint)
        return
    key = first_difference(recorded, current)
    if key is None:
        return
    raise ScoringSpecMismatch(
        f"trust checkpoint {checkpoint} was fitted with {_show(recorded, key)} but {consumer} scores with "
        f"{_show(current, key)}{_HINTS.get(key, '')}; score with the settings of the fit (give `tracs trust fit` "
        "and `tracs test` the same --config) or refit the gate with these: `tracs trust fit --config <this run "
        "config> ...`",
        key=key,
    )


_WARNED: set[str] = set()


def _warn_once(checkpoint: str | Path) -> None:
    key = str(Path(checkpoint).resolve())
    if key in _WARNED:
        return
    _WARNED.add(key)
    warnings.warn(
        f"trust checkpoint {checkpoint} records no scoring spec (written before gates recorded one, or fitted on "
        "precomputed --symbolic-* scores): cannot check that it was fitted on scores made with these rules, StaR "
        "Map settings, dt, eps, history steps and agent selection; refit it with `tracs trust fit --config <run "
        "config>` to have them checked",
        UncheckedGateWarning,
        stacklevel=3,
    )


def check_fitted_convention(recorded: str | None, current: str, checkpoint: str | Path) -> None:
    """Warn when theta was chosen under another metric convention (the scores, and so the gate, are the same)."""
    if recorded is None or recorded == current:
        return
    warnings.warn(
        f"trust checkpoint {checkpoint} chose theta on bMinADE1 under metric_convention={recorded!r}, this run "
        f"reports under {current!r}; the scores are the same, but refit with metric_convention: {current} to "
        "choose theta under it",
        UserWarning,
        stacklevel=3,
    )
