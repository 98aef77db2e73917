"""The compiled diagrams under other semirings: most probable explanation and critical atoms.

The probability path (:mod:`.circuit`, :mod:`.evaluator`) sums over the values of each
random variable. The same reduced diagram, with ``max`` in place of the sum, gives the
**most probable explanation** (MPE): the single most probable assignment of the target's
uncertain atoms under which the target is true (or false), and its probability. The
**critical** query conditions each atom on each of its values in turn and reports the
changes that flip the verdict ``P(target) >= threshold``.

Choices (see docs/resin.md, "Semirings and explanations"):

* An assignment covers the target's *support*: the random variables its reduced diagram
  tests (numeric sources as intervals between the program's thresholds, clause coins as
  fired / not fired). Variables outside the support cannot change the target and are left
  out (their factor is 1). A variable a diagram path skips (a don't-care) is maximised,
  i.e. it takes its own most probable value: the MPE is a complete world of the support.
* Ties: values within a relative ``1e-12`` of the maximum count as equal and the lowest
  value index wins (false before true, lower interval first), deciding variables in
  diagram order. The result is the lexicographically least most probable assignment.
* A point where the target cannot take the asked value has MPE probability 0 and no
  assignment (every value index -1).

Everything is batched: one pass over the diagram nodes (or restricted diagrams), each an
array operation over all points (in blocks of :data:`BLOCK` points); never a loop over points.

The inputs both queries share (checked, flattened sources; P(variable = value) per point;
the text of a fact) live in :mod:`.semiring_values`; this module re-exports
:func:`value_weights` and :func:`describe_value`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracs_plugins.sources import DISTRIBUTIONS

from .backend_numpy import run_tape
from .circuit import DiagramArithmetic, Expressions, Tape
from .compiler import Variable
from .errors import Diagnostic, ResinEvaluationError
from .mdd import FALSE, TRUE
from .program import CompiledProgram
from .semiring_values import describe_value, prepare, value_weights

__all__ = ["BLOCK", "TIE_RTOL", "SEMIRINGS", "MostProbable", "Critical", "most_probable", "critical_atoms",
           "evaluate_semiring", "describe_value", "value_weights"]

#: Points per block of the max-product passes (the per-node arrays of one block stay small).
BLOCK = 1 << 13
#: Values of the max within this relative distance of the maximum are ties (lowest index wins).
TIE_RTOL = 1e-12
SEMIRINGS = ("probability", "max-product", "critical")


# ---------------------------------------------------------------- max-product (MPE)
@dataclass
class MostProbable:
    """The most probable explanation of ``target = value`` at every point.

    Attributes:
        target, value: what is explained (the target true, or false).
        variables: the target's support, in diagram order.
        probability: ``shape`` P of the most probable assignment (0: the value is impossible there).
        assignment: ``[len(variables), *shape]`` value index per variable (-1 where impossible).
        weakest: ``shape`` index into ``variables`` of the assignment's least probable fact
            (pyresin's CriticalExplanation ``tag``), -1 where impossible.
        weakest_probability: ``shape`` that fact's probability (pyresin's ``w``).
    """

    target: str
    value: bool
    variables: list[Variable]
    probability: np.ndarray
    assignment: np.ndarray
    weakest: np.ndarray
    weakest_probability: np.ndarray

    def describe(self, program: CompiledProgram, index: int | tuple[int, ...]) -> list[str]:
        """The assignment at one point as text, one fact per support variable."""
        return [describe_value(program, var, int(self.assignment[(k, *np.atleast_1d(index))]))
                for k, var in enumerate(self.variables)]


def _first_max(cands: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(lowest index within TIE_RTOL of the max over ``cands``, its value), per point.

    A loop over the few candidates with elementwise operations (argmax along a short first
    axis is several times slower)."""
    top = cands[0]
    for c in cands[1:]:
        top = np.maximum(top, c)
    floor = top * (1.0 - TIE_RTOL)
    best = np.full(top.shape, len(cands) - 1, dtype=np.int64)
    value = np.array(cands[-1], dtype=np.float64, copy=True)
    for i in range(len(cands) - 2, -1, -1):  # downwards, so the lowest qualifying index is written last
        hit = np.greater_equal(cands[i], floor)
        np.copyto(best, i, where=hit)
        np.copyto(value, cands[i], where=hit)
    return best, value


class _Skips:
    """Products of the per-variable maxima over skipped levels, ``(a, b)`` = levels strictly between."""

    def __init__(self, wmax: list[np.ndarray], n: int) -> None:
        self.wmax = wmax
        self.one = np.ones(n)
        self.memo: dict[tuple[int, int], np.ndarray] = {}

    def __call__(self, a: int, b: int) -> np.ndarray:
        if b <= a + 1:
            return self.one
        found = self.memo.get((a, b))
        if found is None:
            found = self(a, b - 1) * self.wmax[b - 1]
            self.memo[(a, b)] = found
        return found


def _mpe_block(mdd: Any, root: int, level: dict[int, int], weights: list[np.ndarray], n: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(probability ``[n]``, assignment ``[K, n]``) of the most probable world of ``root`` over the support."""
    big_k = len(weights)
    wbest = [_first_max(w) for w in weights]
    skips = _Skips([v for _, v in wbest], n)
    nodes = mdd.reachable(root) if root > TRUE else []
    local = {node: i for i, node in enumerate(nodes)}
    local[FALSE], local[TRUE] = len(nodes), len(nodes) + 1
    depth = np.array([level[mdd.var[u]] for u in nodes] + [big_k, big_k], dtype=np.int64)
    arity = max((len(mdd.children[u]) for u in nodes), default=1)
    kids = np.repeat(np.arange(len(nodes) + 2)[:, None], arity, axis=1)
    choice = np.zeros((len(nodes) + 2, n), dtype=np.int64)
    value = {FALSE: np.zeros(n), TRUE: np.ones(n)}
    for u in nodes:  # children before parents
        k = level[mdd.var[u]]
        children = mdd.children[u]
        kids[local[u], :len(children)] = [local[c] for c in children]
        cands = [weights[k][i] * skips(k, int(depth[local[c]])) * value[c] for i, c in enumerate(children)]
        choice[local[u]], value[u] = _first_max(cands)
    probability = skips(-1, int(depth[local[root]])) * value[root]
    assignment = np.empty((big_k, n), dtype=np.int64)
    current = np.full(n, local[root], dtype=np.int64)
    points = np.arange(n)
    for k in range(big_k):  # top-down: the node each point is at, or the free maximum where it skips level k
        at = depth[current] == k
        pick = np.where(at, choice[current, points], wbest[k][0])
        assignment[k] = pick
        current = np.where(at, kids[current, pick], current)
    return probability, assignment


def most_probable(program: CompiledProgram, sources: Mapping[str, Any], target: str | None = None,
                  value: bool = True, *, validate: bool = True) -> MostProbable:
    """The most probable assignment of the target's uncertain atoms with ``target == value``, per point.

    Args:
        sources: as :meth:`CompiledProgram.evaluate` (NumPy or torch; torch is read as NumPy).
        value: explain the target true (default) or false.

    Raises:
        ResinEvaluationError: missing atoms, wrong forms, bad shapes or values (as ``evaluate``).
    """
    key, env, shape, n = prepare(program, sources, target, validate)
    diagram = program.diagram
    mdd = diagram.mdd
    root = diagram.roots[key]
    if not value:
        root = mdd.negate(root)
    support = sorted(mdd.support(root))
    variables = [diagram.variables[v] for v in support]
    level = {v: k for k, v in enumerate(support)}
    probability = np.empty(n)
    assignment = np.empty((len(support), n), dtype=np.int64)
    weakest = np.full(n, -1, dtype=np.int64)
    weakest_p = np.full(n, np.nan)
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        m = stop - start
        block = {k: type(v)(*(x[start:stop] for x in v)) if isinstance(v, DISTRIBUTIONS) else v[start:stop]
                 for k, v in env.items()}
        weights = [value_weights(var, block, m) for var in variables]
        p, a = _mpe_block(mdd, root, level, weights, m)
        possible = p > 0.0
        a[:, ~possible] = -1
        probability[start:stop] = p
        assignment[:, start:stop] = a
        if support:
            chosen = np.stack([np.take_along_axis(w, np.maximum(a[k], 0)[None], axis=0)[0]
                               for k, w in enumerate(weights)])
            low = np.argmin(chosen, axis=0)
            weakest[start:stop] = np.where(possible, low, -1)
            weakest_p[start:stop] = np.where(possible, chosen[low, np.arange(m)], np.nan)
    return MostProbable(key, value, variables, probability.reshape(shape),
                        assignment.reshape((len(support), *shape)), weakest.reshape(shape), weakest_p.reshape(shape))


# ---------------------------------------------------------------- critical atoms
@dataclass
class Critical:
    """Which single changes of an uncertain atom flip the verdict ``P(target) >= threshold``.

    A change fixes one support variable to one of its values (the atom certainly true /
    false, the number certainly in that interval, the clause coin certainly fired / not),
    the others keeping their distributions: ``P(target | X = v)``, computed by the
    probability circuit of the diagram restricted to ``X = v``.

    Attributes:
        variables: the support variables asked about (context atoms only if asked).
        probability: ``shape`` P(target).
        verdict: ``shape`` bool, ``probability >= threshold``.
        conditional: ``[len(variables), max arity, *shape]`` P(target | X = v) (NaN past a variable's arity).
        flips: same shape, bool: fixing ``X = v`` changes the verdict.
        value_probability: same shape, P(X = v) under the given distributions (how likely the change is).
    """

    target: str
    threshold: float
    variables: list[Variable]
    probability: np.ndarray
    verdict: np.ndarray
    conditional: np.ndarray
    flips: np.ndarray
    value_probability: np.ndarray

    @property
    def critical(self) -> np.ndarray:
        """``[len(variables), *shape]`` bool: some value of the variable flips the verdict."""
        return self.flips.any(axis=1)

    def describe(self, program: CompiledProgram, index: int | tuple[int, ...]) -> list[tuple[str, float, float]]:
        """The flipping changes at one point, ``(fact, P(target) after, P(fact))``: the most probable
        facts first (a change the inputs already make likely explains more), then the largest change of P."""
        idx = tuple(np.atleast_1d(index))
        p = float(self.probability[idx])
        out = [(describe_value(program, var, v), float(self.conditional[(k, v, *idx)]),
                float(self.value_probability[(k, v, *idx)]))
               for k, var in enumerate(self.variables) for v in range(var.arity) if self.flips[(k, v, *idx)]]
        return sorted(out, key=lambda item: (-round(item[2], 12), -abs(item[1] - p), item[0]))


def critical_atoms(program: CompiledProgram, sources: Mapping[str, Any], target: str | None = None,
                   threshold: float = 0.5, *, include_context: bool = False, validate: bool = True) -> Critical:
    """P(target | X = v) for every support variable X and value v, and the changes that flip the verdict.

    Args:
        threshold: the verdict is ``P(target) >= threshold`` (0.5: the audit's and the case study's
            "judged compliant").
        include_context: also condition on context atoms (``is_bus``, ...); off by default, as an
            agent's class is given, not a fact that could be otherwise.
    """
    key, env, shape, n = prepare(program, sources, target, validate)
    diagram = program.diagram
    mdd = diagram.mdd
    root = diagram.roots[key]
    support = [v for v in sorted(mdd.support(root))
               if include_context or diagram.variables[v].role != "context"]
    variables = [diagram.variables[v] for v in support]
    arity = max((var.arity for var in variables), default=1)
    exprs = Expressions()
    arith = DiagramArithmetic(diagram, exprs)
    outputs = [arith.expr(root)]
    slots: list[tuple[int, int]] = []
    for k, v in enumerate(support):
        for i in range(variables[k].arity):
            outputs.append(arith.expr(mdd.restrict(root, {v: i})))
            slots.append((k, i))
    tape = Tape.build(exprs, outputs)
    results = np.empty((len(outputs), n))
    likely = np.full((len(support), arity, n), np.nan)
    registers = [np.empty(min(BLOCK, max(n, 1))) for _ in range(tape.n_registers)]
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        block = {k: type(v)(*(x[start:stop] for x in v)) if isinstance(v, DISTRIBUTIONS) else v[start:stop]
                 for k, v in env.items()}
        for j, out in enumerate(run_tape(tape, block, registers, stop - start)):
            results[j, start:stop] = out
        for k, var in enumerate(variables):
            likely[k, :var.arity, start:stop] = value_weights(var, block, stop - start)
    probability = results[0]
    conditional = np.full((len(support), arity, n), np.nan)
    for j, (k, i) in enumerate(slots):
        conditional[k, i] = results[j + 1]
    verdict = probability >= threshold
    flips = (conditional >= threshold) != verdict[None, None]
    flips &= ~np.isnan(conditional)
    return Critical(key, float(threshold), variables, probability.reshape(shape), verdict.reshape(shape),
                    conditional.reshape((len(support), arity, *shape)), flips.reshape((len(support), arity, *shape)),
                    likely.reshape((len(support), arity, *shape)))


def evaluate_semiring(program: CompiledProgram, sources: Mapping[str, Any], semiring: str = "probability",
                      target: str | None = None, **options: Any) -> Any:
    """One entry point: ``"probability"`` (P(target), :meth:`CompiledProgram.evaluate`), ``"max-product"``
    (:func:`most_probable`, options ``value=``) or ``"critical"`` (:func:`critical_atoms`)."""
    if semiring == "probability":
        return program.evaluate(sources, target, **options)
    if semiring == "max-product":
        return most_probable(program, sources, target, **options)
    if semiring == "critical":
        return critical_atoms(program, sources, target, **options)
    raise ResinEvaluationError(Diagnostic(f"unknown semiring '{semiring}'", code="semiring",
                                          hint="semirings are " + ", ".join(SEMIRINGS)))
