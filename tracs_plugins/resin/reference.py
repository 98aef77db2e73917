"""Brute-force oracle: P(target) as an explicit sum over all possible worlds.

Independent of clingo, the decision diagrams and the circuits: it reads the checked
syntax tree of a ground (variable-free) program, enumerates every joint value of the
random inputs, computes the perfect model of each world stratum by stratum, and adds
up the weights of the worlds where the target holds. Exponential by design: use it
for tests on small programs only.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind

from .checker import analyse
from .errors import ResinEvaluationError
from .parser import parse_program
from .syntax import Clause, Comparison, Program

__all__ = ["brute_force_probability"]

_OPS = {"<": lambda x, t: x < t, "<=": lambda x, t: x <= t, ">": lambda x, t: x > t, ">=": lambda x, t: x >= t}


def _phi(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _regions(thresholds: list[float], mean: float, std: float) -> list[tuple[float, float]]:
    """(representative value, probability) of the open intervals and points cut by ``thresholds``."""
    ts = sorted(set(thresholds))
    out: list[tuple[float, float]] = []
    bounds = [-math.inf] + ts + [math.inf]
    for i in range(len(bounds) - 1):
        lo, hi = bounds[i], bounds[i + 1]
        rep = (lo + hi) / 2 if math.isfinite(lo) and math.isfinite(hi) else (hi - 1 if math.isfinite(hi) else lo + 1)
        if std > 0:
            w = (_phi((hi - mean) / std) if math.isfinite(hi) else 1.0) - (
                _phi((lo - mean) / std) if math.isfinite(lo) else 0.0)
        else:
            w = 1.0 if lo < mean < hi else 0.0
        out.append((rep, w))
        if i < len(ts):
            out.append((ts[i], 0.0 if std > 0 else float(mean == ts[i])))
    return out


def _strata(clauses: list[Clause]) -> dict[str, int]:
    level = {c.head.key: 0 for c in clauses}
    for _ in range(len(level) + 1):
        changed = False
        for c in clauses:
            for item in c.body:
                if isinstance(item, Comparison) or item.atom.key not in level:
                    continue
                need = level[item.atom.key] + (1 if item.negated else 0)
                if level[c.head.key] < need:
                    level[c.head.key] = need
                    changed = True
        if not changed:
            return level
    raise ValueError("program is not stratified")


def brute_force_probability(program: str | Program, values: Mapping[str, Any], target: str | None = None) -> float:
    """Exact P(target) for one point by enumerating all worlds (scalars; Normal for Density atoms)."""
    prog = program if isinstance(program, Program) else parse_program(program)
    checked = analyse(prog)
    clauses = prog.clauses
    if any(not c.head.is_ground or any(not i.atom.is_ground for i in c.body) for c in clauses):
        raise ValueError("the brute-force oracle handles ground programs only")
    target = target or checked.targets[0][0]
    derived = {c.head.key for c in clauses}
    thresholds: dict[str, list[float]] = {}
    booleans: list[str] = []
    for c in clauses:
        for item in c.body:
            key = item.atom.key
            if key in derived:
                continue
            if isinstance(item, Comparison):
                thresholds.setdefault(key, []).append(item.value)
            elif key not in booleans:
                booleans.append(key)
    axes: list[list[tuple[Any, float]]] = []
    names: list[str] = []
    for key in booleans:
        p = float(values[key])
        names.append(key)
        axes.append([(True, p), (False, 1.0 - p)])
    for key, ts in thresholds.items():
        kind = checked.source_kind(key)
        value = values[key]
        names.append(key)
        if kind is SourceKind.DENSITY:
            if not isinstance(value, Normal):
                raise ResinEvaluationError(f"'{key}' needs Normal(mean, std)")
            axes.append(_regions(ts, float(value.mean), float(value.std)))
        else:
            axes.append([(float(value), 1.0)])
    probabilistic = [i for i, c in enumerate(clauses) if c.probability is not None]
    for i in probabilistic:
        names.append(f"__clause{i}")
        axes.append([(True, clauses[i].probability), (False, 1.0 - clauses[i].probability)])
    axes = [[(v, w) for v, w in axis if w != 0.0] for axis in axes]  # impossible values add nothing
    strata = _strata(clauses)
    by_stratum: dict[int, list[int]] = {}
    for i, c in enumerate(clauses):
        by_stratum.setdefault(strata[c.head.key], []).append(i)
    total = 0.0
    for world in itertools.product(*axes):
        weight = math.prod(w for _, w in world)
        assignment = {name: v for name, (v, _) in zip(names, world, strict=True)}
        true: set[str] = set()

        def holds(item, assignment=assignment, true=true) -> bool:
            key = item.atom.key
            if isinstance(item, Comparison):
                result = _OPS[item.op](assignment[key], item.value)
            else:
                result = (key in true) if key in derived else bool(assignment[key])
            return result != item.negated

        for level in sorted(by_stratum):
            changed = True
            while changed:
                changed = False
                for i in by_stratum[level]:
                    c = clauses[i]
                    if c.head.key in true:
                        continue
                    if c.probability is not None and not assignment[f"__clause{i}"]:
                        continue
                    if all(holds(item) for item in c.body):
                        true.add(c.head.key)
                        changed = True
        if target in true:
            total += weight
    return total
