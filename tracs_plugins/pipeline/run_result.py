"""A test run's result as one typed object: per arm, metric and group, with how it was made.

:class:`RunResult` is what the TraCS callback's epoch end produces and what Table 1, the
report, the tracker and the CSV read, so no consumer re-derives numbers from string keys or
guesses a file's schema. It is made from the per-scenario rows (:meth:`RunResult.from_rows`,
the callback's path) or from two group-mean mappings (:meth:`RunResult.from_group_means`,
e.g. the trust evaluation's ``ForecastMetrics`` results). Its one file is ``result.json``
(:meth:`write` / :meth:`read`, schema :data:`RESULT_SCHEMA`).

Groups are ``overall``, each class and ``balanced``; relative change and the balanced mean
are :mod:`tracs_plugins.metrics.change`'s (the one definition).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_text
from tracs_plugins.metrics.change import balanced_mean, relative_change_pct
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = ["ARMS", "RESULT_FILE", "RESULT_SCHEMA", "ResultError", "RunResult"]

#: The two arms of the comparison (Table 1's Base and +TraCS columns).
ARMS: tuple[str, ...] = ("base", "tracs")
#: The version tag of ``result.json``; a reader refuses any other.
RESULT_SCHEMA = "tracs.run_result/1"
#: The file name of a run's result inside its output folder.
RESULT_FILE = "result.json"

Values = Mapping[str, Mapping[str, Mapping[str, float]]]


class ResultError(TracsError, ValueError):
    """A result file or input that does not fit :class:`RunResult`; the message names it and the fix."""


def _num(value: Any) -> float:
    """A plain float of a number, a 0-d tensor / array, or ``None`` (NaN, as ``result.json`` stores it)."""
    return math.nan if value is None else float(value.item() if hasattr(value, "item") else value)


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class RunResult:
    """Base vs +TraCS of one backbone on one split.

    Attributes:
        backbone: the backbone's label (Table 1's first column).
        values: ``{arm: {metric: {group: value}}}`` for both :data:`ARMS`; every metric has
            every group of :attr:`groups` (NaN where a class has no scenario).
        counts: scenarios per group (``overall`` and each class).
        gate_rate: per group, the share of scenarios whose fusion weight is > 0 (empty when unknown).
        classes: the class groups, in order.
        convention: the metric convention of every number (``av2`` or ``paper``), if known.
        scoring: the scoring spec's record (rules and their digest, StaR Map, eps, agent selection).
        theta, w: the trust gate's threshold, or the fixed fusion weight.
        split: the split the numbers are on.
    """

    backbone: str
    values: Values
    counts: Mapping[str, float] = field(default_factory=dict)
    gate_rate: Mapping[str, float] = field(default_factory=dict)
    classes: tuple[str, ...] = AGENT_CLASSES
    convention: str | None = None
    scoring: Mapping[str, Any] | None = None
    theta: float | None = None
    w: float | None = None
    split: str | None = None

    def __post_init__(self) -> None:
        missing = [a for a in ARMS if a not in self.values]
        if missing:
            raise ResultError(f"result of {self.backbone!r}: no values for arm(s) {missing}; expected {list(ARMS)}")
        metrics = [list(self.values[a]) for a in ARMS]
        if metrics[0] != metrics[1]:
            raise ResultError(f"result of {self.backbone!r}: the arms hold different metrics {metrics}")
        for arm in ARMS:
            for metric, by_group in self.values[arm].items():
                absent = [g for g in self.groups if g not in by_group]
                if absent:
                    raise ResultError(f"result of {self.backbone!r}: {arm}/{metric} lacks group(s) {absent}")

    # -- reading ------------------------------------------------------------------------------
    @property
    def metrics(self) -> tuple[str, ...]:
        return tuple(self.values[ARMS[0]])

    @property
    def groups(self) -> tuple[str, ...]:
        return ("overall", *self.classes, "balanced")

    def value(self, arm: str, metric: str, group: str) -> float:
        """One number; NaN for a metric or group the result does not hold."""
        return float(self.values.get(arm, {}).get(metric, {}).get(group, math.nan))

    def change_pct(self, metric: str, group: str) -> float:
        """Relative change of +TraCS vs Base in percent (:func:`~tracs_plugins.metrics.change.relative_change_pct`)."""
        return relative_change_pct(self.value("base", metric, group), self.value("tracs", metric, group))

    def count(self, group: str) -> float:
        return float(self.counts.get(group, math.nan))

    def renamed(self, backbone: str) -> RunResult:
        return replace(self, backbone=backbone)

    def flat(self) -> dict[str, float]:
        """Flat keys for trackers and logs: ``<arm>/<metric>/<group>``, ``delta_pct/<metric>/<group>``,
        ``count/<group>``, ``gate_rate/<group>``."""
        out: dict[str, float] = {f"count/{g}": float(v) for g, v in self.counts.items()}
        out.update({f"gate_rate/{g}": float(v) for g, v in self.gate_rate.items()})
        for arm in ARMS:
            for metric in self.metrics:
                for group in self.groups:
                    out[f"{arm}/{metric}/{group}"] = self.value(arm, metric, group)
        for metric in self.metrics:
            for group in self.groups:
                out[f"delta_pct/{metric}/{group}"] = self.change_pct(metric, group)
        return out

    def long_rows(self) -> list[dict[str, Any]]:
        """``backbone, arm, metric, group, value`` records (both arms, then ``count`` and ``gate_rate`` rows)."""
        rows = [{"backbone": self.backbone, "arm": arm, "metric": metric, "group": group,
                 "value": self.value(arm, metric, group)}
                for arm in ARMS for metric in self.metrics for group in self.groups]
        rows += [{"backbone": self.backbone, "arm": "", "metric": "count", "group": g, "value": float(v)}
                 for g, v in self.counts.items()]
        rows += [{"backbone": self.backbone, "arm": "", "metric": "gate_rate", "group": g, "value": float(v)}
                 for g, v in self.gate_rate.items()]
        return rows

    # -- building -----------------------------------------------------------------------------
    @classmethod
    def from_group_means(
        cls,
        base: Mapping[str, Any],
        tracs: Mapping[str, Any],
        backbone: str,
        counts: Mapping[str, Any] | None = None,
        classes: Sequence[str] = AGENT_CLASSES,
        **context: Any,
    ) -> RunResult:
        """From ``{"<metric>/<group>": value}`` per arm (``ForecastMetrics.compute()`` output).

        A missing ``balanced`` value is the balanced mean of the class values; a missing class NaN.
        """
        classes = tuple(classes)
        arms: dict[str, dict[str, dict[str, float]]] = {}
        for arm, means in zip(ARMS, (base, tracs), strict=True):
            by_metric: dict[str, dict[str, float]] = {}
            for key, value in means.items():
                metric, _, group = str(key).rpartition("/")
                if metric:
                    by_metric.setdefault(metric, {})[group] = _num(value)
            for groups in by_metric.values():
                for c in classes:
                    groups.setdefault(c, math.nan)
                groups.setdefault("overall", math.nan)
                groups.setdefault("balanced", balanced_mean(groups[c] for c in classes))
            arms[arm] = {m: {g: by_metric[m][g] for g in ("overall", *classes, "balanced")} for m in by_metric}
        shared = [m for m in arms["base"] if m in arms["tracs"]]
        if not shared:
            raise ResultError(f"result of {backbone!r}: no '<metric>/<group>' key common to both arms")
        arms = {a: {m: arms[a][m] for m in shared} for a in ARMS}
        return cls(backbone, arms, {str(g): float(v) for g, v in (counts or {}).items()}, classes=classes, **context)

    @classmethod
    def from_rows(cls, rows: Any, backbone: str, classes: Sequence[str] = AGENT_CLASSES, **context: Any) -> RunResult:
        """From per-scenario rows (:class:`~tracs_plugins.pipeline.results.ScenarioResults`): the group means
        of each ``base_<metric>`` / ``tracs_<metric>`` column, the counts and the gate's firing rate
        (rows without metric columns, a split without ground truth, give a result without metrics)."""
        import torch

        from tracs_plugins.metrics.functional import class_summary

        classes = tuple(classes)
        names = np.asarray(rows["agent_class"]).astype(str)
        index = np.array([AGENT_CLASSES.index(n) if n in AGENT_CLASSES else -1 for n in names], dtype=np.int64)
        agent_class = torch.from_numpy(index)
        counts = {"overall": float(len(names)), **{c: float((index == AGENT_CLASSES.index(c)).sum()) for c in classes}}
        gate_rate: dict[str, float] = {}
        if "gate" in rows.columns and len(names):
            fired = torch.from_numpy((np.asarray(rows["gate"], dtype=np.float64) > 0).astype(np.float64))
            rates = class_summary({"gate_rate": fired}, agent_class, classes)
            gate_rate = {g: float(rates[f"gate_rate/{g}"]) for g in ("overall", *classes, "balanced")}
        metrics = list(rows.metric_names) if hasattr(rows, "metric_names") else []
        if not len(names):
            raise ResultError(f"result of {backbone!r}: no scenario was scored")
        if not metrics:  # a split without ground truth (AV2's test split): counts and gate rates only
            return cls(backbone, {arm: {} for arm in ARMS}, counts, gate_rate, classes, **context)
        means = []
        for arm in ARMS:
            per = {m: torch.from_numpy(np.array(rows[f"{arm}_{m}"], dtype=np.float64)) for m in metrics}
            means.append({k: float(v) for k, v in class_summary(per, agent_class, classes).items()})
        made = cls.from_group_means(means[0], means[1], backbone, counts, classes, **context)
        return replace(made, gate_rate=gate_rate)

    # -- the file -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": RESULT_SCHEMA,
            "backbone": self.backbone,
            "split": self.split,
            "convention": self.convention,
            "theta": self.theta,
            "w": self.w,
            "classes": list(self.classes),
            "scoring": None if self.scoring is None else dict(self.scoring),
            "counts": dict(self.counts),
            "gate_rate": {g: _json_number(v) for g, v in self.gate_rate.items()},
            "values": {a: {m: {g: _json_number(v) for g, v in gs.items()} for m, gs in ms.items()}
                       for a, ms in self.values.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "result") -> RunResult:
        if not isinstance(data, Mapping) or data.get("schema") != RESULT_SCHEMA:
            got = data.get("schema") if isinstance(data, Mapping) else type(data).__name__
            raise ResultError(f"{source}: schema {got!r}, expected {RESULT_SCHEMA!r}; it is no TraCS run result "
                              "(write it with `tracs test` or RunResult.write)")
        try:
            values = {a: {m: {g: _num(v) for g, v in gs.items()} for m, gs in ms.items()}
                      for a, ms in data["values"].items()}
            return cls(
                backbone=str(data["backbone"]), values=values,
                counts={g: float(v) for g, v in (data.get("counts") or {}).items()},
                gate_rate={g: _num(v) for g, v in (data.get("gate_rate") or {}).items()},
                classes=tuple(data.get("classes") or AGENT_CLASSES), convention=data.get("convention"),
                scoring=data.get("scoring"), theta=data.get("theta"), w=data.get("w"), split=data.get("split"),
            )
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            if isinstance(exc, ResultError):
                raise ResultError(f"{source}: {exc}") from exc
            raise ResultError(f"{source}: malformed run result ({type(exc).__name__}: {exc}); re-run `tracs test`") \
                from exc

    def write(self, path: str | Path) -> Path:
        """Write ``result.json`` atomically (NaN as ``null``)."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2, sort_keys=True, default=str) + "\n")
        return Path(path)

    @classmethod
    def read(cls, path: str | Path) -> RunResult:
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ResultError(f"{path}: not a readable run result ({exc}); re-run `tracs test`") from exc
        return cls.from_dict(data, str(path))
