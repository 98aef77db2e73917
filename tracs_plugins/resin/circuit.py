"""Arithmetic circuits: decision diagrams -> hash-consed expressions -> straight-line tapes.

A diagram node on variable ``v`` with children ``c_0..c_m`` has value
``sum_i P(v = i) * c_i``. For an interval variable with cumulative probabilities
``F_j = P(x below cut j)`` Abel summation turns that into ``c_last + sum_r F_(b_r) *
(c_r - c_(r+1))`` over runs of equal children, so a threshold test costs one leaf and
no ``1 - F``. Expressions are hash-consed, so sub-circuits shared between targets or
between agent-class specialisations are computed once. A :class:`Tape` is the
topologically ordered instruction list with register reuse that backends execute.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from .compiler import CompiledDiagram
from .graphs import post_order
from .mdd import FALSE, TRUE

__all__ = ["Expressions", "Tape", "Instruction"]

# Expression nodes: ("const", v) | ("prob", key) | ("cum", key, threshold, inclusive)
#                   | ("pair", key, other, inclusive)  (P(key < other), or <= if inclusive)
#                   | ("add", a, b) | ("sub", a, b) | ("mul", a, b)


class Expressions:
    """Hash-consed arithmetic expressions with constant folding."""

    def __init__(self) -> None:
        self.nodes: list[tuple] = []
        self._index: dict[tuple, int] = {}
        self.zero = self.const(0.0)
        self.one = self.const(1.0)

    def _make(self, node: tuple) -> int:
        found = self._index.get(node)
        if found is None:
            found = len(self.nodes)
            self.nodes.append(node)
            self._index[node] = found
        return found

    def const(self, value: float) -> int:
        return self._make(("const", float(value)))

    def value_of(self, n: int) -> float | None:
        node = self.nodes[n]
        return node[1] if node[0] == "const" else None

    def leaf(self, node: tuple) -> int:
        return self._make(node)

    def add(self, a: int, b: int) -> int:
        va, vb = self.value_of(a), self.value_of(b)
        if va is not None and vb is not None:
            return self.const(va + vb)
        if va == 0.0:
            return b
        if vb == 0.0:
            return a
        return self._make(("add", min(a, b), max(a, b)))

    def sub(self, a: int, b: int) -> int:
        va, vb = self.value_of(a), self.value_of(b)
        if va is not None and vb is not None:
            return self.const(va - vb)
        if vb == 0.0:
            return a
        if a == b:
            return self.zero
        return self._make(("sub", a, b))

    def mul(self, a: int, b: int) -> int:
        va, vb = self.value_of(a), self.value_of(b)
        if va is not None and vb is not None:
            return self.const(va * vb)
        if va == 0.0 or vb == 0.0:
            return self.zero
        if va == 1.0:
            return b
        if vb == 1.0:
            return a
        return self._make(("mul", min(a, b), max(a, b)))

    def add_scaled(self, acc: int, f: int, d: int) -> int:
        """``acc + f * d`` without multiplying by the constants +-1."""
        vd = self.value_of(d)
        if vd == 1.0:
            return self.add(acc, f)
        if vd == -1.0:
            return self.sub(acc, f)
        return self.add(acc, self.mul(f, d))


class DiagramArithmetic:
    """Turns diagram nodes into expressions (memoised per node, shared across roots).

    Every node gets two forms, its probability ``P`` and its complement ``Q = 1 - P``;
    each is built from the children's same form, or as one minus the other form,
    whichever is cheaper. Conjunction chains then cost one multiply per node in ``P``
    form and disjunction chains one multiply per node in ``Q`` form.
    """

    def __init__(self, diagram: CompiledDiagram, exprs: Expressions,
                 parameters: Mapping[int, str] | None = None) -> None:
        self.diagram = diagram
        self.exprs = exprs
        self.parameters = parameters  # clause index -> input key: clause weights as inputs, not constants
        self.pos: dict[int, int] = {FALSE: exprs.zero, TRUE: exprs.one}
        self.neg: dict[int, int] = {FALSE: exprs.one, TRUE: exprs.zero}
        self._cost: dict[int, int] = {}

    def weight_leaf(self, var_index: int, cut: int) -> int:
        """F for cut ``cut``: P(x below the cut) for intervals, P(true) for booleans and clauses."""
        var = self.diagram.variables[var_index]
        if var.role == "clause":
            if self.parameters is not None:
                return self.exprs.leaf(("prob", self.parameters[var.clause]))  # type: ignore[index]
            return self.exprs.const(var.probability)  # type: ignore[arg-type]
        if var.role == "interval":
            threshold, inclusive = var.cuts[cut]
            return self.exprs.leaf(("cum", var.key, threshold, inclusive))
        if var.role == "pair":
            return self.exprs.leaf(("pair", var.key, var.other, bool(cut)))
        return self.exprs.leaf(("prob", var.key))

    def cost(self, e: int) -> int:
        """Operations to compute ``e`` as a tree (sharing ignored): the polarity heuristic's measure."""
        found = self._cost.get(e)
        if found is None:
            node = self.exprs.nodes[e]
            if node[0] in ("const", "prob"):
                found = 0
            elif node[0] in ("cum", "pair"):
                found = 1
            else:
                found = 1 + self.cost(node[1]) + self.cost(node[2])
            self._cost[e] = found
        return found

    def formula(self, var: int, runs: list[tuple[int, int]], form: dict[int, int]) -> int:
        """``c_last + sum_r F_r (c_r - c_(r+1))`` over runs (cut index, child) in form ``form``."""
        e = self.exprs
        acc = form[runs[-1][1]]
        for r in range(len(runs) - 1):
            d = e.sub(form[runs[r][1]], form[runs[r + 1][1]])
            acc = e.add_scaled(acc, self.weight_leaf(var, runs[r][0]), d)
        return acc

    def categorical(self, var: int, kids: tuple[int, ...], form: dict[int, int]) -> int:
        """``sum_i P(category i) * child_i``, one product per distinct child (zero children dropped)."""
        e = self.exprs
        categories = self.diagram.variables[var].categories
        weights: dict[int, int] = {}
        for i, child in enumerate(kids):
            leaf = e.leaf(("prob", categories[i]))
            weights[form[child]] = e.add(weights[form[child]], leaf) if form[child] in weights else leaf
        acc = e.zero
        for child, weight in weights.items():
            acc = e.add(acc, e.mul(weight, child))
        return acc

    def expr(self, root: int) -> int:
        """P(root) as the product of its independent conjuncts (each shared where equal)."""
        result = self.exprs.one
        for factor in self.diagram.mdd.conjuncts(root):
            result = self.exprs.mul(result, self.node_expr(factor))
        return result

    def node_expr(self, root: int) -> int:
        mdd = self.diagram.mdd
        e = self.exprs
        for n in mdd.reachable(root):
            if n in self.pos:
                continue
            var = mdd.var[n]
            kids = mdd.children[n]
            role = self.diagram.variables[var].role
            if role == "categorical":
                fp = self.categorical(var, kids, self.pos)
                fq = self.categorical(var, kids, self.neg)
                alt_p, alt_q = e.sub(e.one, fq), e.sub(e.one, fp)
                self.pos[n] = fp if self.cost(fp) <= self.cost(alt_p) else alt_p
                self.neg[n] = fq if self.cost(fq) <= self.cost(alt_q) else alt_q
                continue
            if role in ("interval", "pair"):
                runs: list[tuple[int, int]] = []  # (last interval of the run, child)
                for i, child in enumerate(kids):
                    if runs and runs[-1][1] == child:
                        runs[-1] = (i, child)
                    else:
                        runs.append((i, child))
            else:  # two values (false, true): F = P(true), so the "below" run is the true child
                runs = [(0, kids[1]), (1, kids[0])]
            fp = self.formula(var, runs, self.pos)
            fq = self.formula(var, runs, self.neg)
            alt_p, alt_q = e.sub(e.one, fq), e.sub(e.one, fp)
            self.pos[n] = fp if self.cost(fp) <= self.cost(alt_p) else alt_p
            self.neg[n] = fq if self.cost(fq) <= self.cost(alt_q) else alt_q
        return self.pos[root]


@dataclass(frozen=True)
class Instruction:
    """``out = op(a, b)``; operands are slot numbers (registers, then leaves, then constants)."""

    op: str  # "add" | "sub" | "mul" | "cum" | "pair"
    out: int
    a: int
    b: int
    leaf: tuple | None = None  # for "cum": ("cum", key, threshold, inclusive); "pair": ("pair", a, b, inclusive)


@dataclass
class Tape:
    """Straight-line program for some roots: registers are reused once their value is dead.

    Slots ``0..n_registers-1`` are registers, then ``inputs`` (source atom keys whose
    probabilities enter directly), then ``constants``. ``outputs`` are slots.
    """

    code: list[Instruction]
    n_registers: int
    inputs: list[str]
    constants: list[float]
    outputs: list[int]

    @property
    def size(self) -> int:
        return len(self.code)

    @staticmethod
    def build(exprs: Expressions, roots: list[int]) -> Tape:
        nodes = exprs.nodes
        order: list[int] = post_order(
            roots, lambda n: (nodes[n][2], nodes[n][1]) if nodes[n][0] in ("add", "sub", "mul") else ()
        )
        inputs: list[str] = []
        constants: list[float] = []
        computed = [n for n in order if nodes[n][0] in ("add", "sub", "mul", "cum", "pair")]
        last_use: dict[int, int] = {}
        for step, n in enumerate(computed):
            if nodes[n][0] not in ("cum", "pair"):
                last_use[nodes[n][1]] = step
                last_use[nodes[n][2]] = step
        for n in roots:
            last_use[n] = len(computed)
        free: list[int] = []
        reg_of: dict[int, int] = {}
        n_registers = 0
        leaf_slot: dict[int, tuple[str, int]] = {}
        for n in order:
            kind = nodes[n][0]
            if kind == "prob":
                leaf_slot[n] = ("in", len(inputs))
                inputs.append(nodes[n][1])
            elif kind == "const":
                leaf_slot[n] = ("const", len(constants))
                constants.append(nodes[n][1])
        pending: list[tuple[str, int, object, object, tuple | None]] = []
        for step, n in enumerate(computed):
            node = nodes[n]
            args = () if node[0] in ("cum", "pair") else (node[1], node[2])
            for a in dict.fromkeys(args):  # free dead operands before allocating: in-place reuse is safe elementwise
                if a in reg_of and last_use.get(a) == step and a not in roots:
                    free.append(reg_of[a])
            if free:
                reg = free.pop()
            else:
                reg = n_registers
                n_registers += 1
            reg_of[n] = reg
            pending.append((node[0], reg, args[0] if args else None, args[1] if args else None,
                            node if node[0] in ("cum", "pair") else None))

        def slot(n: object) -> int:
            if n is None:
                return -1
            if n in reg_of:
                return reg_of[n]  # type: ignore[index]
            kind, i = leaf_slot[n]  # type: ignore[index]
            return n_registers + i if kind == "in" else n_registers + len(inputs) + i

        code = [Instruction(op, reg, slot(a), slot(b), leaf) for op, reg, a, b, leaf in pending]
        return Tape(code, n_registers, inputs, constants, [slot(r) for r in roots])
