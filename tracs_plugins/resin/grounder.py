"""Grounding with clingo: checked program -> ground rules over numbered atoms.

Random inputs become free choice atoms so clingo keeps them open while it grounds:
boolean sources ``{ over(crossing) }.``, comparisons ``{ __cmp(distance(crossing), k) }.``
(``k`` indexes the (operator, threshold) table) and one ``__pc(i, Vars)`` per ground
instance of probabilistic clause ``i``. The rules clingo emits are read back through
its observer interface; the circuit compiler then gives every choice atom its meaning.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tracs_plugins import vocabulary as voc

from .checker import CheckedProgram
from .errors import Diagnostic, ResinCheckError, ResinGroundingError
from .syntax import Atom, Clause, Comparison, Literal

__all__ = ["GroundProgram", "GroundingLimits", "ground_program"]


@dataclass(frozen=True)
class GroundingLimits:
    """Documented limits: grounding or compilation stops with ResinGroundingError past them."""

    max_ground_rules: int = 200_000
    max_variables: int = 2_000  # random variables (sources, comparison groups, clause instances)
    max_nodes: int = 500_000  # decision-diagram nodes during compilation
    max_circuit_ops: int = 200_000  # arithmetic operations in one compiled circuit


@dataclass
class GroundProgram:
    """Ground rules as clingo's observer reported them (atom ids are clingo's aspif ids)."""

    rules: list[tuple[int, tuple[int, ...]]] = field(default_factory=list)  # (head, body literals)
    choices: list[tuple[int, tuple[int, ...]]] = field(default_factory=list)  # (head atom, body literals)
    symbols: dict[int, object] = field(default_factory=dict)  # atom id -> clingo.Symbol
    facts: set[str] = field(default_factory=set)  # symbols clingo derived as facts
    comparisons: list[tuple[str, float]] = field(default_factory=list)  # k -> (op, threshold)
    pair_ops: list[str] = field(default_factory=list)  # k of __pair(a, b, k) -> op of 'a OP b'
    clause_probability: dict[int, float] = field(default_factory=dict)  # clause index -> p


class _Observer:
    """clingo observer: collects normal and choice rules and the symbol table."""

    def __init__(self, ground: GroundProgram, limits: GroundingLimits, path: str | None) -> None:
        self.ground = ground
        self.limits = limits
        self.path = path
        self.count = 0

    def rule(self, choice: bool, head, body) -> None:
        self.count += 1
        if self.count > self.limits.max_ground_rules:
            raise ResinGroundingError(Diagnostic(
                f"grounding produced more than {self.limits.max_ground_rules} ground rules", path=self.path,
                hint="the program's variables join too many constants; restrict them with more specific body "
                     "atoms, or raise GroundingLimits.max_ground_rules", code="grounding-limit"))
        body = tuple(body)
        if choice:
            for atom in head:
                self.ground.choices.append((atom, body))
        else:
            for atom in head:  # normal rules have one head; an empty head would be an integrity constraint
                self.ground.rules.append((atom, body))

    def weight_rule(self, choice: bool, head, lower_bound, body) -> None:  # pragma: no cover - never emitted
        raise ResinGroundingError("internal error: clingo emitted a weight rule", path=self.path)

    def output_atom(self, symbol, atom: int) -> None:
        if atom == 0:
            self.ground.facts.add(str(symbol))
        else:
            self.ground.symbols[atom] = symbol


def _cmp_index(table: dict[tuple[str, float], int], item: Comparison) -> int:
    return table.setdefault((item.op, item.value), len(table))


def _pair_index(pairs: dict[str, int], item: Comparison) -> int:
    return pairs.setdefault(item.op, len(pairs))


def _literal(item, table, pairs) -> str:
    if isinstance(item, Comparison) and item.other is not None:
        text = f"__pair({item.atom.key},{item.other.key},{_pair_index(pairs, item)})"
    elif isinstance(item, Comparison):
        text = f"__cmp({item.atom.key},{_cmp_index(table, item)})"
    else:
        text = item.atom.key
    return f"not {text}" if item.negated else text


def _clause_variables(clause: Clause) -> list[str]:
    names: list[str] = []
    for atom in [clause.head] + [item.atom for item in clause.body]:
        for var in atom.variables:
            if var not in names:
                names.append(var)
    return names


def _matches(key: str, atom) -> bool:
    """Whether the ground atom text ``key`` can be an instance of ``atom`` (same signature)."""
    if not atom.args:
        return key == atom.name
    args = _split_args(key[len(atom.name) + 1:-1])
    return len(args) == len(atom.args) and all(t.is_variable or t.text == a for t, a in zip(atom.args, args,
                                                                                               strict=True))


def _split_args(text: str) -> list[str]:
    """Top-level comma split of an argument list (strings may hold commas)."""
    out, depth, quoted, start = [], 0, False, 0
    i = 0
    while i < len(text):
        ch = text[i]
        if quoted:
            if ch == "\\":
                i += 1
            elif ch == '"':
                quoted = False
        elif ch == '"':
            quoted = True
        elif ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
        i += 1
    out.append(text[start:])
    return out


def translate(checked: CheckedProgram) -> tuple[str, list[tuple[str, float]], dict[int, float], list[str]]:
    """The ASP text clingo grounds, the comparison table, the clause probabilities and the
    operators of atom-vs-atom comparisons."""
    table: dict[tuple[str, float], int] = {}
    pairs: dict[str, int] = {}
    lines: list[str] = []
    probabilities: dict[int, float] = {}
    var_cmps: list[tuple[Comparison, int]] = []  # comparisons on atoms with variables
    for index, clause in enumerate(checked.program.clauses):
        body = [_literal(item, table, pairs) for item in clause.body]
        for item in clause.body:
            if isinstance(item, Comparison) and item.other is None and not item.atom.is_ground:
                var_cmps.append((item, _cmp_index(table, item)))
        if clause.probability is None:
            lines.append(clause.head.key + (" :- " + ", ".join(body) if body else "") + ".")
        else:
            probabilities[index] = clause.probability
            args = ",".join([str(index)] + _clause_variables(clause))
            choice = f"__pc({args})"
            lines.append("{ " + choice + " }" + (" :- " + ", ".join(body) if body else "") + ".")
            lines.append(f"{clause.head.key} :- {choice}" + (", " + ", ".join(body) if body else "") + ".")
    choices: list[str] = []
    for key, bound in checked.sources.items():
        if not bound.kind.is_numeric:
            choices.append(key)
    numeric = [(key, b) for key, b in checked.sources.items() if b.kind.is_numeric]
    for clause in checked.program.clauses:
        for item in clause.body:
            if isinstance(item, Comparison) and item.other is not None:
                lefts = [k for k, b in numeric if b.signature == item.atom.signature and _matches(k, item.atom)]
                rights = [k for k, b in numeric if b.signature == item.other.signature and _matches(k, item.other)]
                k = _pair_index(pairs, item)
                choices.extend(f"__pair({a},{b},{k})" for a in lefts for b in rights)
            elif isinstance(item, Comparison) and item.atom.is_ground:
                choices.append(f"__cmp({item.atom.key},{_cmp_index(table, item)})")
    # A comparison on an atom with variables ranges over every numeric source it unifies
    # with (declared or vocabulary, bound by the checker); clingo picks the instances.
    for item, k in var_cmps:
        for key, bound in checked.sources.items():
            if bound.kind.is_numeric and bound.signature == item.atom.signature and _matches(key, item.atom):
                choices.append(f"__cmp({key},{k})")
    lines.extend("{ " + c + " }." for c in dict.fromkeys(choices))
    comparisons = [pair for pair, _ in sorted(table.items(), key=lambda kv: kv[1])]
    return "\n".join(lines) + "\n", comparisons, probabilities, list(pairs)


def ground_program(checked: CheckedProgram, limits: GroundingLimits | None = None) -> GroundProgram:
    """Ground ``checked`` with clingo; raise ResinGroundingError past ``limits`` or on clingo errors."""
    import clingo

    limits = limits or GroundingLimits()
    path = checked.program.path
    text, comparisons, probabilities, pair_ops = translate(checked)
    ground = GroundProgram(comparisons=comparisons, clause_probability=probabilities, pair_ops=pair_ops)
    messages: list[str] = []
    ctl = clingo.Control(["--warn=none"], logger=lambda code, msg: messages.append(msg), message_limit=20)
    ctl.register_observer(_Observer(ground, limits, path))
    try:
        ctl.add("base", [], text)
        ctl.ground([("base", [])])
    except ResinGroundingError:
        raise
    except RuntimeError as exc:
        detail = "; ".join(m.strip() for m in messages) or str(exc)
        raise ResinGroundingError(Diagnostic(f"clingo could not ground the program: {detail}", path=path,
                                             code="clingo")) from exc
    _warn_unreached(checked, ground)
    _check_instances(checked, text)
    return ground


def _instance_probes(checked: CheckedProgram) -> list[tuple[str, Clause, object, Atom]]:
    """One probe rule per source-relation atom with variables that other body atoms bind.

    ``near if special(X) and over(X).`` with the fact ``special(park).`` reaches ``over(park)``,
    which nothing defines: false in every world (pyresin's answer, silently). The probe
    ``__need(i, j, over(X)) :- special(X).`` lists every instance the rule can reach.
    """
    heads = {c.head.signature for c in checked.program.clauses}
    probes: list[tuple[str, Clause, object, Atom]] = []
    for i, clause in enumerate(checked.program.clauses):
        binders = [item for item in clause.body
                   if isinstance(item, Literal) and not item.negated and item.atom.signature in heads]
        bound = {v for item in binders for v in item.atom.variables}
        body = ", ".join(item.atom.key for item in binders)
        for j, item in enumerate(clause.body):
            atoms = [item.atom] + ([item.other] if isinstance(item, Comparison) and item.other is not None else [])
            for atom in atoms:
                if atom.is_ground or atom.signature in heads or not atom.variables:
                    continue
                if not set(atom.variables) <= bound:  # ranges over the sources themselves: defined by construction
                    continue
                probes.append((f"__need({i},{j},{atom.key}) :- {body}.", clause, item, atom))
    return probes


def _check_instances(checked: CheckedProgram, text: str) -> None:
    """Refuse an instance of a source relation that a rule reaches but nothing defines (line:col, hint)."""
    probes = _instance_probes(checked)
    if not probes:
        return
    import clingo

    ctl = clingo.Control(["--warn=none"])
    ctl.add("base", [], text + "\n".join(p for p, _, _, _ in probes) + "\n")
    ctl.ground([("base", [])])
    defined = set(checked.sources) | {d.atom.key for d in checked.program.sources}
    defined |= {a.key for d in checked.program.sources for a in d.categories}
    errors: list[Diagnostic] = []
    seen: set[tuple[int, int, str]] = set()
    for sym in ctl.symbolic_atoms.by_signature("__need", 3):
        i, j, key = sym.symbol.arguments[0].number, sym.symbol.arguments[1].number, str(sym.symbol.arguments[2])
        if key in defined or voc.lookup(key) is not None or (i, j, key) in seen:
            continue
        seen.add((i, j, key))
        _, clause, item, atom = next(p for p in probes if p[0].startswith(f"__need({i},{j},"))
        span = item.span
        errors.append(Diagnostic(
            f"undefined atom '{key}': '{atom.key}' in the rule for '{clause.head.key}' reaches it, and no source "
            "line, vocabulary atom or rule defines it", span.line, span.column,
            f"declare it (e.g. '{key} <- source(\"/topic\", Probability).') or restrict the rule's variables to "
            "defined atoms; left undefined it would be false in every world", span.path or checked.program.path,
            "error", "undefined-atom"))
    if errors:
        raise ResinCheckError(errors)


def _warn_unreached(checked: CheckedProgram, ground: GroundProgram) -> None:
    """Warn about declared sources that a body atom names but no ground rule uses.

    ``near(X) if critical(X) and distance(X) < 20.`` with ``distance(hospital)`` declared
    but no ``critical(hospital)`` fact grounds no rule on ``distance(hospital)``: that
    source can never matter. pyresin runs such programs too, so it is a warning
    (``unreached-source``), not an error.
    """
    used: set[str] = set()
    for _head, body in ground.rules + ground.choices:
        for lit in body:
            symbol = ground.symbols.get(abs(lit))
            if symbol is None:
                continue
            if symbol.name == "__cmp":
                used.add(str(symbol.arguments[0]))
            elif symbol.name == "__pair":
                used.update(str(a) for a in symbol.arguments[:2])
            else:
                used.add(str(symbol))
    declared = {d.atom.key: d for d in checked.program.sources}
    for key, bound in checked.sources.items():
        decl = declared.get(key)
        if bound.explicit and decl is not None and key not in used and key not in ground.facts:
            checked.diagnostics.append(Diagnostic(
                f"source '{key}' is declared and named by a rule, but no grounding of the rules uses it",
                decl.span.line, decl.span.column,
                "the variables of the rules that could use it never take its arguments: check the facts that "
                "bind them", decl.span.path or checked.program.path, "warning", "unreached-source"))

