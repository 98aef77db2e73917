"""Brute-force oracle for :mod:`.semirings`: every world of a ground program, enumerated.

Independent of clingo, the decision diagrams and the circuits, like :mod:`.reference`:
it reads the checked syntax tree, cuts each numeric atom's line at the program's own
thresholds (``x < t`` / ``x >= t`` at an exclusive cut, ``x <= t`` / ``x > t`` at an
inclusive one), and enumerates every joint value (boolean atoms, intervals, probabilistic
clause coins), computing each world's perfect model stratum by stratum. From the table it
derives the support (atoms whose change alone can change the target), the most probable
world of the support with the target true/false (tie rule of :mod:`.semirings`), and
P(target | atom = value). Exponential by design: small programs only.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tracs_plugins.vocabulary import SourceKind

from .checker import analyse
from .parser import parse_program
from .reference import _strata  # the oracles share the stratification, not the engine
from .syntax import Comparison, Program

__all__ = ["WorldTable", "world_table"]

_OPS = {"<": lambda x, t: x < t, "<=": lambda x, t: x <= t, ">": lambda x, t: x > t, ">=": lambda x, t: x >= t}
_TIE = 1e-12


def _phi(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _below(x: float, cut: tuple[float, bool]) -> bool:
    return x <= cut[0] if cut[1] else x < cut[0]


def _intervals(cuts: list[tuple[float, bool]], value: Any, density: bool) -> list[tuple[float, float]]:
    """(a value inside, probability) of each interval between consecutive ``cuts`` (sorted)."""
    out = []
    for j in range(len(cuts) + 1):
        lo, hi = (cuts[j - 1] if j else None), (cuts[j] if j < len(cuts) else None)
        if lo is None:
            rep = hi[0] - 1.0 if hi else 0.0
        elif hi is None:
            rep = lo[0] + 1.0
        else:
            rep = lo[0] if lo[0] == hi[0] else 0.5 * (lo[0] + hi[0])
        if density and float(value.std) > 0:
            mean, std = float(value.mean), float(value.std)
            if lo is not None and hi is not None and lo[0] == hi[0]:
                w = 0.0
            else:
                w = (_phi((hi[0] - mean) / std) if hi else 1.0) - (_phi((lo[0] - mean) / std) if lo else 0.0)
        else:
            x = float(value.mean) if density else float(value)
            w = float((lo is None or not _below(x, lo)) and (hi is None or _below(x, hi)))
        out.append((rep, w))
    return out


@dataclass
class WorldTable:
    """All worlds: ``names`` (random atoms), per atom its values' weights, and the target's truth per world."""

    names: list[str]
    weights: list[list[float]]
    truth: dict[tuple[int, ...], bool]

    def support(self) -> set[str]:
        """Atoms on which the target depends: two worlds differing only there differ in truth."""
        out = set()
        for k, name in enumerate(self.names):
            for world, t in self.truth.items():
                if world[k] == 0 and any(self.truth[world[:k] + (v,) + world[k + 1:]] != t
                                         for v in range(1, len(self.weights[k]))):
                    out.add(name)
                    break
        return out

    def probability(self, fixed: Mapping[str, int] | None = None) -> float:
        """P(target), with the atoms of ``fixed`` set to the given value index for certain."""
        fixed = dict(fixed or {})
        index = {n: k for k, n in enumerate(self.names)}
        total = 0.0
        for world, t in self.truth.items():
            if not t or any(world[index[n]] != v for n, v in fixed.items()):
                continue
            total += math.prod(w[x] for k, (w, x) in enumerate(zip(self.weights, world, strict=True))
                               if self.names[k] not in fixed)
        return total

    def most_probable(self, value: bool, order: Sequence[str]) -> tuple[float, dict[str, int] | None, bool]:
        """(P, assignment of the support, ambiguous) of the most probable support world with truth ``value``.

        Ties within a relative 1e-12 go to the lexicographically least assignment in ``order``;
        ``ambiguous`` says another assignment lies within 1e-9 without being a tie.
        """
        support = [n for n in order if n in self.support()]
        index = {n: k for k, n in enumerate(self.names)}
        best: dict[tuple[int, ...], float] = {}
        for world, t in self.truth.items():
            if t != value:
                continue
            key = tuple(world[index[n]] for n in support)
            if key not in best:
                best[key] = math.prod(self.weights[index[n]][x] for n, x in zip(support, key, strict=True))
        top = max(best.values(), default=0.0)
        if top <= 0.0:
            return 0.0, None, False
        tied = sorted(k for k, w in best.items() if w >= top * (1 - _TIE))
        ambiguous = any(top * (1 - 1e-9) <= w < top * (1 - _TIE) for w in best.values())
        return top, dict(zip(support, tied[0], strict=True)), ambiguous


def world_table(program: str | Program, values: Mapping[str, Any], target: str | None = None,
                max_worlds: int = 1 << 16) -> WorldTable:
    """Enumerate every world of a ground program for one point (scalars; Normal for Density atoms).

    Clause coins are named ``__pc(<clause index>)``, as the compiler names them.

    Raises:
        ValueError: more than ``max_worlds`` worlds.
    """
    prog = program if isinstance(program, Program) else parse_program(program)
    checked = analyse(prog)
    clauses = prog.clauses
    if any(not c.head.is_ground or any(not i.atom.is_ground for i in c.body) for c in clauses):
        raise ValueError("the brute-force oracle handles ground programs only")
    target = target or checked.targets[0][0]
    derived = {c.head.key for c in clauses}
    cuts: dict[str, set[tuple[float, bool]]] = {}
    booleans: list[str] = []
    for c in clauses:
        for item in c.body:
            key = item.atom.key
            if key in derived:
                continue
            if isinstance(item, Comparison):
                cuts.setdefault(key, set()).add((float(item.value), item.op in ("<=", ">")))
            elif key not in booleans:
                booleans.append(key)
    names: list[str] = []
    axes: list[list[tuple[Any, float]]] = []
    for key in booleans:
        p = float(values[key])
        names.append(key)
        axes.append([(False, 1.0 - p), (True, p)])
    for key, cs in cuts.items():
        names.append(key)
        axes.append(_intervals(sorted(cs), values[key], checked.source_kind(key) is SourceKind.DENSITY))
    for i, c in enumerate(clauses):
        if c.probability is not None:
            names.append(f"__pc({i})")
            axes.append([(False, 1.0 - c.probability), (True, c.probability)])
    if math.prod(len(a) for a in axes) > max_worlds:
        raise ValueError(f"more than {max_worlds} worlds")
    strata = _strata(clauses)
    by_stratum: dict[int, list[int]] = {}
    for i, c in enumerate(clauses):
        by_stratum.setdefault(strata[c.head.key], []).append(i)
    truth: dict[tuple[int, ...], bool] = {}
    for world in itertools.product(*(range(len(a)) for a in axes)):
        assignment = {n: axes[k][x][0] for k, (n, x) in enumerate(zip(names, world, strict=True))}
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
                    if c.head.key in true or (c.probability is not None and not assignment[f"__pc({i})"]):
                        continue
                    if all(holds(item) for item in c.body):
                        true.add(c.head.key)
                        changed = True
        truth[world] = target in true
    return WorldTable(names, [[w for _, w in axis] for axis in axes], truth)
