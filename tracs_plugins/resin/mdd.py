"""Reduced, ordered multi-valued decision diagrams (MDDs) over finite random variables.

A numeric source compared against several thresholds is ONE variable whose values are
the intervals between those thresholds, so ``d < 5 and d > 10`` is the empty set and
``d < 5`` / ``d >= 5`` are exact complements. Booleans are the two-valued case. Nodes are
hash-consed, so equal sub-functions are one node and equality of functions is identity.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from .errors import Diagnostic, ResinGroundingError
from .graphs import post_order

__all__ = ["MDD", "FALSE", "TRUE"]

FALSE = 0
TRUE = 1


class MDD:
    """A node manager. Variable ``i`` has ``arity[i]`` values; a lower index is nearer the root."""

    def __init__(self, max_nodes: int = 500_000) -> None:
        self.arity: list[int] = []
        self.var: list[int] = [sys.maxsize, sys.maxsize]  # terminals sit below every variable
        self.children: list[tuple[int, ...]] = [(), ()]
        self._unique: dict[tuple[int, tuple[int, ...]], int] = {}
        self._memo: dict[tuple, int] = {}
        self.max_nodes = max_nodes

    def add_variable(self, arity: int) -> int:
        """A new variable with ``arity`` values, ordered after all existing ones."""
        self.arity.append(arity)
        return len(self.arity) - 1

    def node(self, var: int, children: tuple[int, ...]) -> int:
        """The reduced node testing ``var`` with one child per value."""
        first = children[0]
        if all(c == first for c in children):
            return first
        key = (var, children)
        found = self._unique.get(key)
        if found is not None:
            return found
        if len(self.var) >= self.max_nodes:
            raise ResinGroundingError(Diagnostic(
                f"the compiled decision diagram exceeds {self.max_nodes} nodes", code="circuit-limit",
                hint="the program's target depends on too many interacting sources; split it into smaller "
                     "targets, or raise GroundingLimits.max_nodes"))
        self.var.append(var)
        self.children.append(children)
        self._unique[key] = len(self.var) - 1
        return len(self.var) - 1

    def literal(self, var: int, values: set[int] | frozenset[int]) -> int:
        """The function 'var takes one of ``values``'."""
        return self.node(var, tuple(TRUE if v in values else FALSE for v in range(self.arity[var])))

    def apply_and(self, u: int, v: int) -> int:
        if u == FALSE or v == FALSE:
            return FALSE
        if u == TRUE:
            return v
        if v == TRUE or u == v:
            return u
        return self._binary("and", u, v)

    def apply_or(self, u: int, v: int) -> int:
        if u == TRUE or v == TRUE:
            return TRUE
        if u == FALSE:
            return v
        if v == FALSE or u == v:
            return u
        return self._binary("or", u, v)

    def negate(self, u: int) -> int:
        if u <= TRUE:
            return 1 - u
        key = ("not", u)
        found = self._memo.get(key)
        if found is None:
            found = self.node(self.var[u], tuple(self.negate(c) for c in self.children[u]))
            self._memo[key] = found
        return found

    def _binary(self, op: str, u: int, v: int) -> int:
        if u > v:
            u, v = v, u
        key = (op, u, v)
        found = self._memo.get(key)
        if found is not None:
            return found
        top = min(self.var[u], self.var[v])
        cu = self.children[u] if self.var[u] == top else (u,) * self.arity[top]
        cv = self.children[v] if self.var[v] == top else (v,) * self.arity[top]
        fn = self.apply_and if op == "and" else self.apply_or
        found = self.node(top, tuple(fn(a, b) for a, b in zip(cu, cv, strict=True)))
        self._memo[key] = found
        return found

    def restrict(self, u: int, assignment: dict[int, int]) -> int:
        """``u`` with the variables of ``assignment`` fixed to the given values."""
        memo: dict[int, int] = {}

        def go(n: int) -> int:
            if n <= TRUE:
                return n
            found = memo.get(n)
            if found is None:
                var = self.var[n]
                if var in assignment:
                    found = go(self.children[n][assignment[var]])
                else:
                    found = self.node(var, tuple(go(c) for c in self.children[n]))
                memo[n] = found
            return found

        return go(u)

    def support(self, *roots: int) -> set[int]:
        """The variables the functions ``roots`` depend on."""
        return {self.var[n] for n in self.reachable(*roots) if n > TRUE}

    def reachable(self, *roots: int) -> list[int]:
        """Internal nodes reachable from ``roots``, children before parents."""
        return post_order(roots, self.children.__getitem__, skip=(FALSE, TRUE))

    def conjuncts(self, u: int, max_nodes: int = 20_000) -> list[int]:
        """Split ``u`` into ``g_1 and g_2 and ...`` over disjoint, consecutive variable ranges.

        A level boundary is a cut when every path that crosses it (other than into FALSE)
        enters the same node ``h``: then ``u = g and h`` with ``g`` = ``u`` where ``h`` is
        TRUE. Independent factors multiply, and equal factors of different functions are
        equal nodes, so circuits built from factors share them. Diagrams over
        ``max_nodes`` are returned whole.
        """
        nodes = self.reachable(u)
        if len(nodes) < 2 or len(nodes) > max_nodes:
            return [u]
        levels = sorted({self.var[n] for n in nodes})
        position = {lv: i for i, lv in enumerate(levels)}
        # crossing[i]: targets of edges crossing the boundary just above levels[i] (i >= 1)
        crossing: list[set[int]] = [set() for _ in levels]
        for n in nodes:
            lo = position[self.var[n]] + 1
            for c in set(self.children[n]):
                hi = len(levels) if c <= TRUE else position[self.var[c]] + 1
                for i in range(lo, hi):
                    if len(crossing[i]) < 3:
                        crossing[i].add(c)
        entries = [u]
        for i in range(1, len(levels)):
            targets = crossing[i] - {FALSE}
            if len(targets) == 1:
                (h,) = targets
                if h > TRUE and self.var[h] == levels[i]:
                    entries.append(h)
        if len(entries) == 1:
            return [u]
        factors = []
        for k, entry in enumerate(entries):
            stop = entries[k + 1] if k + 1 < len(entries) else None
            memo: dict[int, int] = {}

            def copy(n: int, stop=stop, memo=memo) -> int:
                if n == stop:
                    return TRUE
                if n <= TRUE:
                    return n
                found = memo.get(n)
                if found is None:
                    found = self.node(self.var[n], tuple(copy(c) for c in self.children[n]))
                    memo[n] = found
                return found

            factors.append(copy(entry))
        return factors

    def probability(self, u: int, weights: list[list[float]]) -> float:
        """Exact P(u) for independent variables with value weights ``weights[var][value]`` (scalar)."""
        value = {FALSE: 0.0, TRUE: 1.0}
        for n in self.reachable(u):
            w = weights[self.var[n]]
            value[n] = sum(w[i] * value[c] for i, c in enumerate(self.children[n]))
        return value[u]


@contextmanager
def deep_recursion(limit: int) -> Iterator[None]:
    """Diagram operations recurse once per variable level: allow ``limit`` frames meanwhile."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, limit))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)
