"""Knowledge compilation: ground rules -> one decision diagram per target.

Each ground atom's truth is a Boolean function of the random choices (sources,
comparison intervals, probabilistic-clause instances). Strongly connected components
of the ground dependency graph are solved bottom-up; a component with positive
recursion is iterated to its least fixpoint (monotone, so it stops after at most
|component| rounds). Negation only refers to lower components (stratification), so
each world has exactly one perfect model and P(target) is the diagram's weighted count.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tracs_plugins import vocabulary as voc
from tracs_plugins.vocabulary import SourceKind

from .checker import CheckedProgram
from .errors import Diagnostic, ResinGroundingError
from .graphs import strongly_connected
from .grounder import GroundingLimits, GroundProgram
from .mdd import FALSE, MDD, TRUE, deep_recursion

__all__ = ["Variable", "CompiledDiagram", "compile_ground"]


@dataclass(frozen=True)
class Variable:
    """A random variable of the compiled program.

    ``role`` is ``"boolean"`` (a Probability/Boolean source, two values: false, true),
    ``"context"`` (a context atom such as ``is_bus``; like boolean, but evaluators may
    specialise on it), ``"interval"`` (a numeric source; value ``v`` = the ``v``-th
    interval between ``cuts``), ``"categorical"`` (a Categorical source; value ``i`` =
    category ``categories[i]`` is the true one), ``"pair"`` (two numeric atoms ``key`` and
    ``other``; values: key < other, key == other, key > other) or ``"clause"`` (one ground
    probabilistic clause, constant p).
    """

    role: str
    key: str  # atom key of the source (or clause symbol; a categorical's first category)
    kind: SourceKind | None = None
    cuts: tuple[tuple[float, bool], ...] = ()  # sorted (threshold, inclusive): below means x<t / x<=t
    probability: float | None = None
    clause: int | None = None  # for "clause": the index of its clause (the parameter it shares)
    categories: tuple[str, ...] = ()  # role "categorical": the category atoms in value order
    other: str | None = None  # role "pair": the right-hand atom

    @property
    def arity(self) -> int:
        if self.role == "interval":
            return len(self.cuts) + 1
        if self.role == "categorical":
            return len(self.categories)
        return 3 if self.role == "pair" else 2

    @property
    def atoms(self) -> tuple[str, ...]:
        """The source atoms whose values this variable's distribution reads."""
        if self.role == "clause":
            return ()
        if self.role == "categorical":
            return self.categories
        if self.role == "pair":
            return (self.key, self.other)  # type: ignore[return-value]
        return (self.key,)


@dataclass
class CompiledDiagram:
    """Target functions as MDD roots over ``variables`` (index = diagram variable)."""

    mdd: MDD
    variables: list[Variable]
    roots: dict[str, int]  # target key -> root node
    topics: dict[str, str]  # target key -> topic
    sources: dict[str, SourceKind] = field(default_factory=dict)  # atom key -> kind, for all source leaves

    def required_atoms(self) -> dict[str, SourceKind]:
        """Source atoms the targets actually depend on (after simplification), in variable order."""
        needed = self.mdd.support(*self.roots.values()) if self.roots else set()
        out: dict[str, SourceKind] = {}
        for index in sorted(needed):
            for key in self.variables[index].atoms:
                out[key] = self.sources[key]
        return out


def _cuts_of(op: str, threshold: float) -> tuple[tuple[float, bool], ...]:
    """The cuts ``x OP t`` needs: ``x < t`` is below the exclusive cut at t, ``x <= t`` below the
    inclusive one; ``==`` / ``!=`` need both (the point t lies between them)."""
    if op in ("<", ">="):
        return ((threshold, False),)
    if op in ("<=", ">"):
        return ((threshold, True),)
    return ((threshold, False), (threshold, True))


def _cut_values(op: str, threshold: float, cuts: tuple[tuple[float, bool], ...]) -> frozenset[int]:
    """The interval values (between ``cuts``) where ``x OP threshold`` holds."""
    lo, hi = cuts.index((threshold, False)) if (threshold, False) in cuts else None, \
        cuts.index((threshold, True)) if (threshold, True) in cuts else None
    n = len(cuts) + 1
    if op == "<":
        return frozenset(range(0, lo + 1))  # type: ignore[operator]
    if op == ">=":
        return frozenset(range(lo + 1, n))  # type: ignore[operator]
    if op == "<=":
        return frozenset(range(0, hi + 1))  # type: ignore[operator]
    if op == ">":
        return frozenset(range(hi + 1, n))  # type: ignore[operator]
    point = frozenset(range(lo + 1, hi + 1))  # type: ignore[operator]
    return point if op == "==" else frozenset(range(n)) - point


#: Values of a pair variable (0: a < b, 1: a == b, 2: a > b) where ``a OP b`` holds.
_PAIR_VALUES = {"<": {0}, "<=": {0, 1}, "==": {1}, "!=": {0, 2}, ">=": {1, 2}, ">": {2}}
_PAIR_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}


class _Compiler:
    def __init__(self, checked: CheckedProgram, ground: GroundProgram, limits: GroundingLimits,
                 order: list[str] | None = None) -> None:
        self.order = order or []
        self.checked = checked
        self.ground = ground
        self.limits = limits
        self.mdd = MDD(limits.max_nodes)
        self.variables: list[Variable] = []
        self.var_of: dict[str, int] = {}
        self.sources: dict[str, SourceKind] = {}
        self.rules: dict[int, list[tuple[int, ...]]] = {}
        self.choices: dict[int, list[tuple[int, ...]]] = {}
        for head, body in ground.rules:
            self.rules.setdefault(head, []).append(body)
        for head, body in ground.choices:
            self.choices.setdefault(head, []).append(body)
        self.cuts: dict[str, set[tuple[float, bool]]] = {}
        for symbol in ground.symbols.values():
            if symbol.name == "__cmp":
                op, threshold = ground.comparisons[symbol.arguments[1].number]
                self.cuts.setdefault(str(symbol.arguments[0]), set()).update(_cuts_of(op, threshold))
        self.value: dict[int, int] = {}
        self.pair_uses: dict[str, set[tuple[str, str]]] = {}

    def kind(self, key: str) -> SourceKind:
        kind = self.checked.source_kind(key)
        if kind is None:  # pragma: no cover - the checker binds every source
            raise ResinGroundingError(f"internal error: no source kind for '{key}'", path=self.checked.program.path)
        return kind

    def new_variable(self, var: Variable) -> int:
        if len(self.variables) >= self.limits.max_variables:
            raise ResinGroundingError(Diagnostic(
                f"the program has more than {self.limits.max_variables} random variables", code="variable-limit",
                path=self.checked.program.path,
                hint="fewer sources or probabilistic clause instances, or raise GroundingLimits.max_variables"))
        index = self.mdd.add_variable(var.arity)
        self.variables.append(var)
        if var.role == "pair":
            self.var_of[f"{var.key} <> {var.other}"] = index
        else:
            for key in var.categories or (var.key,):
                self.var_of[key] = index
        for key in var.atoms:
            self.sources[key] = self.kind(key)
        return index

    def source_variable(self, key: str) -> int:
        index = self.var_of.get(key)
        if index is not None:
            return index
        kind = self.kind(key)
        if kind.is_numeric:
            cuts = tuple(sorted(self.cuts.get(key, ())))
            return self.new_variable(Variable("interval", key, kind, cuts))
        if kind is SourceKind.CATEGORICAL:
            bound = self.checked.sources[key]
            return self.new_variable(Variable("categorical", bound.categories[0], kind,
                                              categories=bound.categories))
        role = "context" if key in voc.CONTEXT_ATOMS else "boolean"
        return self.new_variable(Variable(role, key, kind))

    def pair_variable(self, a: str, b: str) -> int:
        """The three-valued variable comparing numeric atoms ``a`` < ``b`` (text order).

        It is independent of every other variable only if neither atom is random elsewhere:
        a Density atom in a pair may take part in no other comparison (threshold or pair);
        a Number is deterministic, so it may. Anything else is refused, not approximated.
        """
        index = self.var_of.get(f"{a} <> {b}")
        if index is not None:
            return index
        return self.new_variable(Variable("pair", a, SourceKind.DENSITY if SourceKind.DENSITY in (
            self.kind(a), self.kind(b)) else SourceKind.NUMBER, other=b))

    def comparison_span(self, key: str):
        """Where the first atom-vs-atom comparison that can read ``key`` is written."""
        name = key.split("(", 1)[0]
        for clause in self.checked.program.clauses:
            for item in clause.body:
                if getattr(item, "other", None) is not None and name in (item.atom.name, item.other.name):
                    return item.span
        return None

    def check_pairs(self) -> None:
        uses: dict[str, int] = {}
        for var in self.variables:
            for key in var.atoms if var.role in ("pair", "interval") else ():
                if self.kind(key) is SourceKind.DENSITY and (var.role == "pair" or var.cuts):
                    uses[key] = uses.get(key, 0) + 1
        for var in self.variables:
            if var.role != "pair":
                continue
            for key in var.atoms:
                if uses.get(key, 0) > 1:
                    span = self.comparison_span(key)
                    raise ResinGroundingError(Diagnostic(
                        f"Density atom '{key}' is compared with another atom and also elsewhere: the "
                        f"comparisons would be correlated", span.line if span else None,
                        span.column if span else None, path=(span.path if span else None) or self.checked.program.path,
                        code="correlated-comparison",
                        hint="compare a Density atom with one other atom and nothing else, or make it a Number"))

    def choice_literal(self, symbol) -> int:
        """The diagram of a choice atom, given the meaning of its symbol."""
        if symbol.name == "__cmp":
            key = str(symbol.arguments[0])
            op, threshold = self.ground.comparisons[symbol.arguments[1].number]
            var = self.source_variable(key)
            return self.mdd.literal(var, _cut_values(op, threshold, self.variables[var].cuts))
        if symbol.name == "__pair":
            a, b = str(symbol.arguments[0]), str(symbol.arguments[1])
            op = self.ground.pair_ops[symbol.arguments[2].number]
            if a == b:  # x OP x
                return TRUE if op in ("<=", ">=", "==") else FALSE
            if b < a:
                a, b, op = b, a, _PAIR_FLIP[op]
            return self.mdd.literal(self.pair_variable(a, b), _PAIR_VALUES[op])
        if self.checked.source_kind(str(symbol)) is SourceKind.CATEGORICAL:
            var = self.source_variable(str(symbol))
            return self.mdd.literal(var, {self.variables[var].categories.index(str(symbol))})
        if symbol.name == "__pc":
            key = str(symbol)
            var = self.var_of.get(key)
            if var is None:
                p = self.ground.clause_probability[symbol.arguments[0].number]
                var = self.new_variable(Variable("clause", key, None, (), p, symbol.arguments[0].number))
            return self.mdd.literal(var, {1})
        return self.mdd.literal(self.source_variable(str(symbol)), {1})

    def body(self, body: tuple[int, ...]) -> int:
        node = TRUE
        for lit in body:
            f = self.atom(abs(lit))
            node = self.mdd.apply_and(node, f if lit > 0 else self.mdd.negate(f))
            if node == FALSE:
                break
        return node

    def atom_once(self, atom: int) -> int:
        """One application of the atom's rules, reading current values of its component."""
        node = FALSE
        for body in self.choices.get(atom, ()):
            symbol = self.ground.symbols.get(atom)
            if symbol is None:  # pragma: no cover - only our own choice rules exist
                raise ResinGroundingError("internal error: anonymous choice atom", path=self.checked.program.path)
            node = self.mdd.apply_or(node, self.mdd.apply_and(self.choice_literal(symbol), self.body(body)))
        for body in self.rules.get(atom, ()):
            node = self.mdd.apply_or(node, self.body(body))
            if node == TRUE:
                break
        return node

    def atom(self, atom: int) -> int:
        found = self.value.get(atom)
        if found is not None:
            return found
        members = self.component.get(atom)
        if members is None:
            result = self.atom_once(atom)
            self.value[atom] = result
            return result
        # Positive recursion: iterate the component from all-false to its least fixpoint.
        current = dict.fromkeys(members, FALSE)
        while True:
            self.value.update(current)
            new = {m: self.atom_once(m) for m in members}
            if new == current:
                break
            current = new
        return current[atom]

    def recursive_components(self, roots: list[int]) -> None:
        """Find the ground atoms on positive cycles (they need fixpoint iteration)."""
        deps: dict[int, list[int]] = {}
        stack = list(roots)
        while stack:
            atom = stack.pop()
            if atom in deps:
                continue
            nxt = [abs(lit) for body in self.rules.get(atom, []) + self.choices.get(atom, []) for lit in body]
            deps[atom] = nxt
            stack.extend(n for n in nxt if n not in deps)
        comp = strongly_connected(list(deps), lambda a: deps.get(a, ()))
        groups: dict[int, list[int]] = {}
        for atom, c in comp.items():
            groups.setdefault(c, []).append(atom)
        self.component: dict[int, list[int]] = {}
        for members in groups.values():
            if len(members) > 1 or members[0] in deps.get(members[0], ()):
                for m in members:
                    self.component[m] = members

    def run(self) -> CompiledDiagram:
        by_text = {str(sym): atom for atom, sym in self.ground.symbols.items()}
        chosen = {atom for atom, _ in self.ground.choices}
        context = [k for k in voc.CONTEXT_ATOMS if k in by_text and by_text[k] in chosen]
        for key in context:  # context atoms first: specialising on them is a cut at the top
            self.source_variable(key)
        clause_symbols = {str(s): s for s in self.ground.symbols.values() if s.name == "__pc"}
        for key in self.order:  # a preferred order (see compile_ground), before first-use order
            if key in clause_symbols:
                self.choice_literal(clause_symbols[key])
            elif key not in self.var_of:
                self.source_variable(key)
        roots_atoms = [by_text[key] for key, _ in self.checked.targets if key in by_text]
        self.recursive_components(roots_atoms)
        roots: dict[str, int] = {}
        with deep_recursion(10 * self.limits.max_variables + 10_000):
            for key, _topic in self.checked.targets:
                if key in self.ground.facts:
                    roots[key] = TRUE
                elif key in by_text:
                    roots[key] = self.atom(by_text[key])
                else:
                    roots[key] = FALSE
        self.check_pairs()
        return CompiledDiagram(self.mdd, self.variables, roots, dict(self.checked.targets), dict(self.sources))


def compile_ground(checked: CheckedProgram, ground: GroundProgram,
                   limits: GroundingLimits | None = None, order: list[str] | None = None) -> CompiledDiagram:
    """Compile the ground program's targets into decision diagrams.

    Variable order: context atoms first (specialising on them cuts the top off), then
    ``order`` if given, then first use in a depth-first walk from the targets, which
    keeps each rule's sources together so independent rules become separate conjuncts
    (see :meth:`MDD.conjuncts`) shared between agent classes.
    """
    return _Compiler(checked, ground, limits or GroundingLimits(), order).run()
