"""Brute-force oracle: P(target) as an explicit sum over all possible worlds.

Independent of clingo, the decision diagrams, the circuits and the distribution
classes' own CDFs: it reads the checked syntax tree, grounds it naively (every
variable over every constant the text names: atoms that nothing defines are false),
enumerates every joint value of the random inputs, computes the perfect model of each
world stratum by stratum, and adds up the weights of the worlds where the target
holds. An atom-vs-atom comparison on Densities is weighted by numerical integration
(``scipy.integrate.quad``), not by the engine's closed form. Exponential by design:
use it for tests on small programs only.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from tracs_plugins import vocabulary as voc
from tracs_plugins.sources import Exponential, LogNormal, Normal, Uniform
from tracs_plugins.vocabulary import SourceKind

from .checker import analyse
from .errors import ResinEvaluationError
from .parser import parse_program
from .syntax import Atom, Clause, Comparison, Literal, Program, Term

__all__ = ["brute_force_probability"]

_OPS = {"<": lambda x, t: x < t, "<=": lambda x, t: x <= t, ">": lambda x, t: x > t, ">=": lambda x, t: x >= t,
        "==": lambda x, t: x == t, "!=": lambda x, t: x != t}
_MAX_INSTANCES = 20_000


def _phi(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _point(value: Any) -> float | None:
    """The location of a point-mass distribution, or None if it is continuous."""
    if isinstance(value, Normal) and float(value.std) == 0:
        return float(value.mean)
    if isinstance(value, LogNormal) and float(value.sigma) == 0:
        return math.exp(float(value.mu))
    if isinstance(value, Uniform) and float(value.low) == float(value.high):
        return float(value.low)
    return None


def _cdf(value: Any, t: float) -> float:
    """P(X <= t) of a continuous distribution (written out here, not the library's)."""
    if math.isinf(t):
        return 0.0 if t < 0 else 1.0
    if isinstance(value, Normal):
        return _phi((t - float(value.mean)) / float(value.std))
    if isinstance(value, LogNormal):
        return 0.0 if t <= 0 else _phi((math.log(t) - float(value.mu)) / float(value.sigma))
    if isinstance(value, Exponential):
        return 0.0 if t <= 0 else 1.0 - math.exp(-float(value.rate) * t)
    if isinstance(value, Uniform):
        lo, hi = float(value.low), float(value.high)
        return min(1.0, max(0.0, (t - lo) / (hi - lo)))
    raise ResinEvaluationError(f"not a distribution: {value!r}")


def _pdf(value: Any, x: float) -> float:
    if isinstance(value, Normal):
        z = (x - float(value.mean)) / float(value.std)
        return math.exp(-0.5 * z * z) / (float(value.std) * math.sqrt(2 * math.pi))
    raise ResinEvaluationError("atom-vs-atom comparisons of Densities take Normal values")


def _regions(thresholds: list[float], value: Any) -> list[tuple[float, float]]:
    """(representative value, probability) of the open intervals and points cut by ``thresholds``."""
    ts = sorted(set(thresholds))
    point = _point(value)
    out: list[tuple[float, float]] = []
    bounds = [-math.inf] + ts + [math.inf]
    for i in range(len(bounds) - 1):
        lo, hi = bounds[i], bounds[i + 1]
        rep = (lo + hi) / 2 if math.isfinite(lo) and math.isfinite(hi) else (hi - 1 if math.isfinite(hi) else lo + 1)
        w = (1.0 if lo < point < hi else 0.0) if point is not None else _cdf(value, hi) - _cdf(value, lo)
        out.append((rep, w))
        if i < len(ts):
            out.append((ts[i], 0.0 if point is None else float(point == ts[i])))
    return out


def _pair_weights(a: Any, b: Any) -> list[tuple[int, float]]:
    """[(sign, P)] for sign(a - b) in (-1, 0, 1), a and b Normal or numbers, by quadrature."""
    from scipy.integrate import quad

    pa = float(a) if not isinstance(a, Normal) else _point(a)
    pb = float(b) if not isinstance(b, Normal) else _point(b)
    if pa is not None and pb is not None:
        return [((pa > pb) - (pa < pb), 1.0)]
    if pa is not None:  # P(pa < B) = 1 - F_B(pa)
        below = _cdf(b, pa)
        return [(-1, 1.0 - below), (1, below)]
    if pb is not None:
        below = _cdf(a, pb)
        return [(-1, below), (1, 1.0 - below)]
    m, s = float(a.mean), float(a.std)
    less, _ = quad(lambda x: _pdf(a, x) * (1.0 - _cdf(b, x)), m - 12 * s, m + 12 * s, epsabs=1e-13, limit=200)
    return [(-1, less), (1, 1.0 - less)]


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


def _ground(prog: Program) -> list[tuple[int, Clause]]:
    """Every instance of every clause, each variable over every constant of the text."""
    universe: list[str] = []
    for st in prog.statements:
        atoms = [st.head, *[a for item in st.body for a in ((item.atom,) if isinstance(item, Literal)
                                                              else item.atoms)]] if isinstance(st, Clause) \
            else list(getattr(st, "categories", ()) or (st.atom,))
        for atom in atoms:
            universe += [t.text for t in atom.args if not t.is_variable and t.text not in universe]
    out: list[tuple[int, Clause]] = []
    for index, clause in enumerate(prog.clauses):
        names = list(dict.fromkeys(v for a in [clause.head, *[x for i in clause.body for x in (
            (i.atom,) if isinstance(i, Literal) else i.atoms)]] for v in a.variables))
        if len(universe) ** len(names) > _MAX_INSTANCES:
            raise ValueError("too many instances for the brute-force oracle")
        for combo in itertools.product(universe, repeat=len(names)):
            sub = dict(zip(names, combo, strict=True))

            def inst(atom: Atom, sub=sub) -> Atom:
                return replace(atom, args=tuple(Term(sub[t.text]) if t.is_variable else t for t in atom.args))

            body = tuple(replace(i, atom=inst(i.atom)) if isinstance(i, Literal) else
                         replace(i, atom=inst(i.atom), other=None if i.other is None else inst(i.other))
                         for i in clause.body)
            out.append((index, replace(clause, head=inst(clause.head), body=body)))
    return out


def brute_force_probability(program: str | Program, values: Mapping[str, Any], target: str | None = None) -> float:
    """Exact P(target) for one point by enumerating all worlds (scalars; a distribution for Density atoms;
    one probability per category atom of a Categorical source)."""
    prog = program if isinstance(program, Program) else parse_program(program)
    checked = analyse(prog)
    instances = _ground(prog)
    clauses = [c for _, c in instances]
    target = target or checked.targets[0][0]
    derived = {c.head.key for c in clauses}
    declared: dict[str, SourceKind] = {}
    groups: list[tuple[str, ...]] = []
    for decl in prog.sources:
        for atom in decl.categories or (decl.atom,):
            declared[atom.key] = decl.kind
        if decl.categories:
            groups.append(tuple(a.key for a in decl.categories))
    context_facts = {k for k in derived if k in voc.CONTEXT_ATOMS}

    def kind_of(key: str) -> SourceKind | None:
        if key in declared:
            return declared[key]
        if key in derived or (context_facts and key in voc.CONTEXT_ATOMS):
            return None  # derived (or, beside an 'is_<class>.' fact, a false context atom)
        entry = voc.lookup(key)
        return entry.kind if entry is not None else None

    thresholds: dict[str, list[float]] = {}
    booleans: list[str] = []
    pairs: list[tuple[str, str]] = []
    for c in clauses:
        for item in c.body:
            if isinstance(item, Comparison) and item.other is not None:
                a, b = item.atom.key, item.other.key
                if kind_of(a) is not None and kind_of(b) is not None and a != b:
                    pair = (min(a, b), max(a, b))
                    if pair not in pairs:
                        pairs.append(pair)
            elif isinstance(item, Comparison):
                if kind_of(item.atom.key) is not None:
                    thresholds.setdefault(item.atom.key, []).append(item.value)
            elif kind_of(item.atom.key) is not None and item.atom.key not in booleans:
                booleans.append(item.atom.key)
    axes: list[list[tuple[Any, float]]] = []
    names: list[str] = []
    in_group = {k for g in groups for k in g}
    for group in groups:
        if any(k in booleans for k in group):
            names.append("__cat:" + ",".join(group))
            axes.append([(k, float(values[k])) for k in group])
    for key in booleans:
        if key in in_group:
            continue
        p = float(values[key])
        names.append(key)
        axes.append([(True, p), (False, 1.0 - p)])
    pair_density = {k for pair in pairs for k in pair if kind_of(k) is SourceKind.DENSITY}
    for key, ts in thresholds.items():
        value = values[key]
        names.append(key)
        if kind_of(key) is SourceKind.DENSITY:
            if key in pair_density:
                raise ValueError(f"'{key}' is in an atom-vs-atom comparison and a threshold: correlated")
            axes.append(_regions(ts, value))
        else:
            axes.append([(float(value), 1.0)])
    for a, b in pairs:
        names.append(f"__pair:{a}:{b}")
        va, vb = values[a], values[b]
        axes.append(_pair_weights(va, vb))
    for i, c in enumerate(clauses):
        if c.probability is not None:
            names.append(f"__clause{i}")
            axes.append([(True, c.probability), (False, 1.0 - c.probability)])
    axes = [[(v, w) for v, w in axis if w != 0.0] for axis in axes]  # impossible values add nothing
    strata = _strata(clauses)
    by_stratum: dict[int, list[int]] = {}
    for i, c in enumerate(clauses):
        by_stratum.setdefault(strata[c.head.key], []).append(i)
    group_of = {k: "__cat:" + ",".join(g) for g in groups for k in g}
    total = 0.0
    for world in itertools.product(*axes):
        weight = math.prod(w for _, w in world)
        assignment = {name: v for name, (v, _) in zip(names, world, strict=True)}
        true: set[str] = set()

        def holds(item, assignment=assignment, true=true) -> bool:
            key = item.atom.key
            if isinstance(item, Comparison) and item.other is not None:
                b = item.other.key
                if kind_of(key) is None or kind_of(b) is None:
                    result = False
                elif key == b:
                    result = item.op in ("<=", ">=", "==")
                else:
                    lo, hi = min(key, b), max(key, b)
                    sign = assignment[f"__pair:{lo}:{hi}"] * (1 if key == lo else -1)
                    result = _OPS[item.op](sign, 0)
            elif isinstance(item, Comparison):
                result = kind_of(key) is not None and _OPS[item.op](assignment[key], item.value)
            elif key in derived:
                result = key in true
            elif key in group_of:
                result = assignment[group_of[key]] == key
            else:
                result = kind_of(key) is not None and bool(assignment[key])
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
