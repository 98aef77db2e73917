"""Checker: binds atoms to sources or rules, checks types, safety and stratification.

Resolution of an atom, in order: an explicit source line, a rule head (derived), the
vocabulary table (:mod:`tracs_plugins.vocabulary`). A body atom with variables ranges
over every declared source and vocabulary atom it unifies with, and over the rule heads
of its name. Anything else is an error rather than silently false, because a
silently-false atom makes a rule quietly vacuous. ``is_<class>.`` facts fix the context:
the other context atoms are then false, not sources.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field

from tracs_plugins import vocabulary as voc
from tracs_plugins.vocabulary import SourceKind

from .errors import Diagnostic, DiagnosticSink, ResinCheckError
from .graphs import shortest_path, strongly_connected
from .syntax import Atom, Clause, Comparison, Literal, Program, Span, Term

__all__ = ["BoundSource", "CheckedProgram", "check_program", "analyse", "DEFAULT_TARGET", "DEFAULT_TOPIC"]

DEFAULT_TARGET = "landscape"
DEFAULT_TOPIC = "/landscape"
_TOPIC = re.compile(r"^(/[A-Za-z0-9_.\-]+)+$")


@dataclass(frozen=True)
class BoundSource:
    """A source atom as the evaluator sees it: its key, kind and topic."""

    key: str
    kind: SourceKind
    topic: str
    explicit: bool  # declared by a source line (else bound from the vocabulary)
    signature: tuple[str, int] = ("", 0)  # (name, arity) of the atom, for variable arguments
    categories: tuple[str, ...] = ()  # a Categorical source's category atoms (this one among them)


@dataclass
class CheckedProgram:
    """A program that passed the checker, with everything the grounder needs."""

    program: Program
    sources: dict[str, BoundSource]  # ground source atoms by key (explicit + vocabulary)
    targets: list[tuple[str, str]]  # (atom key, topic)
    relation_variables: set[str]  # relations (vocabulary or declared) used with a variable argument
    diagnostics: list[Diagnostic] = field(default_factory=list)

    def source_kind(self, key: str) -> SourceKind | None:
        """Kind of the ground source atom ``key`` (explicit line first, then vocabulary)."""
        bound = self.sources.get(key)
        if bound is not None:
            return bound.kind
        entry = voc.lookup(key)
        return entry.kind if entry is not None else None


def _vocabulary_summary() -> str:
    rels = ", ".join(f"{r}(X)" for r in voc.RELATIONS)
    return (f"vocabulary atoms are {rels} for X in {', '.join(voc.FEATURE_TYPES)}; "
            f"{', '.join(voc.KINEMATICS)}; {', '.join(voc.CONTEXT_ATOMS)}")


class _Checker:
    def __init__(self, program: Program) -> None:
        self.program = program
        self.sink = DiagnosticSink(program.path)
        self.explicit: dict[str, tuple[SourceKind, str, Span]] = {}
        self.explicit_atoms: dict[str, Atom] = {}
        self.groups: dict[str, tuple[str, ...]] = {}  # category atom -> its source's categories
        self.context_facts: set[str] = set()  # context atoms written as facts: 'is_pedestrian.'
        self.heads: dict[tuple[str, int], list[Atom]] = {}
        self.used_sources: dict[str, BoundSource] = {}
        self.relation_variables: set[str] = set()
        self.used_explicit: set[str] = set()

    def err(self, message: str, span: Span, hint: str | None = None, code: str = "error") -> None:
        self.sink.error(message, span.line, span.column, hint, code, span.path)

    def warn(self, message: str, span: Span | None, hint: str | None = None, code: str = "warning") -> None:
        self.sink.warning(message, span.line if span else None, span.column if span else None, hint, code,
                          span.path if span else None)

    # -- declarations ----------------------------------------------------------------
    def collect(self) -> None:
        for decl in self.program.sources:
            for atom in decl.categories or (decl.atom,):
                self.declare(decl, atom)
            if decl.categories:
                keys = tuple(a.key for a in decl.categories)
                if len(set(keys)) != len(keys):
                    self.err(f"a category is listed twice in {{{', '.join(keys)}}}", decl.span,
                             "list each category once", "duplicate-source")
                for key in keys:
                    self.groups.setdefault(key, keys)
        self.context_facts = {c.head.key for c in self.program.clauses
                              if c.head.key in voc.CONTEXT_ATOMS and not c.body and c.probability is None
                              and c.head.key not in self.explicit}
        for clause in self.program.clauses:
            self.heads.setdefault(clause.head.signature, []).append(clause.head)
            head = clause.head
            if head.key in self.context_facts:
                continue  # 'is_pedestrian.': the program states its agent class (see classify)
            if head.key in self.explicit or (head.is_ground and voc.lookup(head.key) is not None) or (
                    head.name in voc.RELATIONS and len(head.args) == 1) or any(
                    _unifies(a, head) for a in self.explicit_atoms.values() if a.signature == head.signature):
                hint = (f"sources get their values from the StaR Map or sensors; derive a new name such as "
                        f"'my_{head.name}'")
                if head.key in voc.CONTEXT_ATOMS:
                    hint = f"a context atom may only be stated as a fact: '{head.key}.'"
                self.err(f"'{head.key}' is a source atom and cannot be the head of a rule", head.span, hint,
                         "source-as-head")

    def declare(self, decl, atom: Atom) -> None:
        key = atom.key
        if not atom.is_ground:
            self.err(f"source atom '{key}' has variables", decl.span,
                     "declare one source line per ground atom, e.g. over(crossing)", "non-ground-source")
            return
        if not _TOPIC.match(decl.topic):
            self.err(f"malformed topic '{decl.topic}'", decl.topic_span,
                     "topics look like \"/star_map/over/crossing\": '/'-separated names of letters, "
                     "digits, '_', '-', '.'", "malformed-topic")
        if key in self.explicit:
            kind, topic, span = self.explicit[key]
            if (kind, topic) != (decl.kind, decl.topic) or decl.categories:
                self.err(f"source '{key}' declared twice with different topic or type (first at line "
                         f"{span.line})", decl.span, "keep one source line per atom", "duplicate-source")
            return
        entry = voc.lookup(key)
        if entry is not None and entry.kind != decl.kind:
            self.warn(f"source type {decl.kind.value} of '{key}' differs from the vocabulary's "
                      f"{entry.kind.value}", decl.span,
                      f"the StaR Map provides {entry.kind.value} values for this atom", "kind-override")
        self.explicit[key] = (decl.kind, decl.topic, decl.span)
        self.explicit_atoms[key] = atom

    # -- atoms -----------------------------------------------------------------------
    def bind_source(self, key: str, span: Span) -> SourceKind:
        if key in self.explicit:
            for member in self.groups.get(key, (key,)):  # a category binds its whole source
                if member not in self.explicit:
                    continue  # a malformed category (already an error)
                kind, topic, _ = self.explicit[member]
                self.used_explicit.add(member)
                self.used_sources[member] = BoundSource(member, kind, topic, True,
                                                        self.explicit_atoms[member].signature,
                                                        self.groups.get(member, ()))
            return self.explicit[key][0]
        entry = voc.lookup(key)
        assert entry is not None
        self.used_sources.setdefault(key, BoundSource(key, entry.kind, entry.topic, False,
                                                      (entry.name, 0 if entry.argument is None else 1)))
        return entry.kind

    def source_candidates(self, atom: Atom) -> list[str]:
        """Ground source atoms (declared, then vocabulary) a non-ground body atom can match."""
        keys = [k for k, a in self.explicit_atoms.items() if a.signature == atom.signature and _unifies(a, atom)]
        if atom.name in voc.RELATIONS and len(atom.args) == 1:
            keys += [voc.atom_key(atom.name, f) for f in voc.FEATURE_TYPES
                     if voc.atom_key(atom.name, f) not in self.explicit and _unifies(Atom(atom.name, (Term(f),),
                                                                                         atom.span), atom)]
        return keys

    def classify(self, atom: Atom) -> str | None:
        """'boolean' or 'numeric' for a defined atom; None (after an error) otherwise."""
        key = atom.key
        if atom.is_ground and key in self.explicit:
            return "numeric" if self.bind_source(key, atom.span).is_numeric else "boolean"
        if atom.signature in self.heads:
            if not atom.is_ground and self.source_candidates(atom):
                return self.classify_variable_atom(atom, self.source_candidates(atom))
            if not any(_unifies(h, atom) for h in self.heads[atom.signature]):
                heads = ", ".join(sorted({h.key for h in self.heads[atom.signature]}))
                self.err(f"atom '{key}' matches no rule head", atom.span,
                         f"rules define {heads}", "undefined-atom")
                return None
            return "boolean"
        if atom.is_ground and key in self.context_facts.union(voc.CONTEXT_ATOMS) and self.context_facts:
            return "boolean"  # with 'is_<class>.' facts the others are false, as in pyresin
        if atom.is_ground and voc.lookup(key) is not None:
            return "numeric" if self.bind_source(key, atom.span).is_numeric else "boolean"
        if not atom.is_ground:
            candidates = self.source_candidates(atom)
            if candidates:
                return self.classify_variable_atom(atom, candidates)
        self.err(f"undefined atom '{key}'", atom.span, self.undefined_hint(atom), "undefined-atom")
        return None

    def classify_variable_atom(self, atom: Atom, candidates: list[str]) -> str | None:
        """A body atom with variables ranges over every ground source atom it unifies with
        (and over the rule heads of its name): all must be numeric, or all boolean."""
        kinds = {key: self.bind_source(key, atom.span) for key in candidates}
        self.relation_variables.add(atom.name)
        numeric = sorted(k for k, kind in kinds.items() if kind.is_numeric)
        boolean = sorted(k for k, kind in kinds.items() if not kind.is_numeric)
        if atom.signature in self.heads:
            boolean.append(f"the rule heads {atom.name}/{len(atom.args)}")
        if numeric and boolean:
            self.err(f"'{atom.key}' ranges over numeric atoms ({', '.join(numeric[:3])}) and boolean ones "
                     f"({', '.join(boolean[:3])})", atom.span,
                     "a variable argument must range over atoms of one kind: rename the numeric or the boolean "
                     "sources", "mixed-kinds")
            return None
        return "numeric" if numeric else "boolean"

    def undefined_hint(self, atom: Atom) -> str:
        known = list(voc.vocabulary()) + list(self.explicit)
        known += sorted({h.key for hs in self.heads.values() for h in hs})
        close = difflib.get_close_matches(atom.key, list(dict.fromkeys(known)), n=3, cutoff=0.6)
        hint = ""
        if close:
            hint = "did you mean " + " or ".join(f"'{c}'" for c in close) + "? "
        if atom.name in voc.RELATIONS and len(atom.args) == 1:
            hint += "feature types are " + ", ".join(voc.FEATURE_TYPES)
            return hint
        return hint + "define it by a rule, declare it with a source line, or use a vocabulary atom; " + \
            _vocabulary_summary()

    # -- clauses ---------------------------------------------------------------------
    def check_clause(self, clause: Clause) -> None:
        bound: set[str] = set()
        for item in clause.body:
            if isinstance(item, Comparison):
                for atom in item.atoms:
                    if self.classify(atom) == "boolean":
                        self.err(f"comparison on boolean atom '{atom.key}'", item.span,
                                 f"use it as a literal: '{atom.key}' or 'not {atom.key}'", "comparison-on-boolean")
                if not item.negated:
                    bound.update(item.variables)
                continue
            if self.classify(item.atom) == "numeric":
                self.err(f"numeric atom '{item.atom.key}' used as a boolean", item.span,
                         f"compare it with a number, e.g. '{item.atom.key} < 5'", "numeric-as-boolean")
            if not item.negated:
                bound.update(item.atom.variables)
        for var, span, where in self.variable_uses(clause):
            if var not in bound:
                self.err(f"unsafe variable '{var}' in {where} of the rule for '{clause.head.key}'", span,
                         "every variable must also appear in a positive body atom", "unsafe-variable")

    @staticmethod
    def variable_uses(clause: Clause):
        seen: set[str] = set()
        for var in clause.head.variables:
            if var not in seen:
                seen.add(var)
                yield var, clause.head.span, "the head"
        for item in clause.body:
            if item.negated:
                names = item.variables if isinstance(item, Comparison) else item.atom.variables
                for var in names:
                    if var not in seen:
                        seen.add(var)
                        yield var, item.span, "a negated literal"

    # -- stratification ----------------------------------------------------------------
    def check_stratification(self) -> None:
        graph: dict[tuple[str, int], list[tuple[tuple[str, int], bool, Span]]] = {s: [] for s in self.heads}
        for clause in self.program.clauses:
            for item in clause.body:
                if isinstance(item, Literal) and item.atom.signature in self.heads:
                    graph[clause.head.signature].append((item.atom.signature, item.negated, item.span))
        comp = strongly_connected(list(graph), lambda s: [t for t, _, _ in graph[s]])
        reported: set[tuple[str, int]] = set()
        for src, edges in graph.items():
            for dst, negated, span in edges:
                if negated and comp[src] == comp[dst] and comp[src] not in reported:
                    reported.add(comp[src])  # one error per cycle, at its first negative literal
                    path = shortest_path(graph, dst, src) or [dst, src]
                    cycle = " -> ".join([_sig(src), "not " + _sig(dst)] + [_sig(p) for p in path[1:]])
                    self.err(f"non-stratified negation: '{_sig(src)}' depends on 'not {_sig(dst)}' inside a "
                             f"cycle ({cycle})", span,
                             "an atom may not depend on its own negation; break the cycle", "non-stratified")

    # -- targets -----------------------------------------------------------------------
    def check_targets(self) -> list[tuple[str, str]]:
        targets: list[tuple[str, str]] = []
        seen: set[str] = set()
        for decl in self.program.targets:
            key = decl.atom.key
            if not _TOPIC.match(decl.topic):
                self.err(f"malformed topic '{decl.topic}'", decl.topic_span,
                         'topics look like "/landscape"', "malformed-topic")
            if not decl.atom.is_ground:
                self.err(f"target '{key}' has variables", decl.span, "targets are ground atoms", "non-ground-target")
                continue
            if self.classify(decl.atom) is None:
                continue
            if key in seen:
                self.warn(f"target '{key}' declared twice", decl.span, None, "duplicate-target")
                continue
            seen.add(key)
            targets.append((key, decl.topic))
        if not self.program.targets:
            if (DEFAULT_TARGET, 0) in self.heads:
                self.warn(f"no target declared; using '{DEFAULT_TARGET}'", None,
                          f"add '{DEFAULT_TARGET} -> target(\"{DEFAULT_TOPIC}\").'", "default-target")
                targets.append((DEFAULT_TARGET, DEFAULT_TOPIC))
            else:
                self.sink.error("no target: the program declares no target and derives no 'landscape'", None, None,
                                f"close the program with 'landscape if ...' and 'landscape -> "
                                f"target(\"{DEFAULT_TOPIC}\").'", "no-target")
        return targets

    def run(self) -> CheckedProgram:
        self.collect()
        for clause in self.program.clauses:
            self.check_clause(clause)
        self.check_stratification()
        targets = self.check_targets()
        for key, (_, _, span) in self.explicit.items():
            if key not in self.used_explicit:
                self.warn(f"source '{key}' is declared but never used", span, None, "unused-source")
        return CheckedProgram(self.program, dict(self.used_sources), targets, set(self.relation_variables),
                              list(self.sink.items))


def _unifies(head: Atom, atom: Atom) -> bool:
    return all(h.is_variable or a.is_variable or h.text == a.text for h, a in zip(head.args, atom.args, strict=True))


def _sig(sig: tuple[str, int]) -> str:
    return sig[0] if sig[1] == 0 else f"{sig[0]}/{sig[1]}"


def check_program(program: Program) -> list[Diagnostic]:
    """All diagnostics (errors and warnings) for a parsed program; never raises."""
    return _Checker(program).run().diagnostics


def analyse(program: Program) -> CheckedProgram:
    """Check ``program``; raise :class:`ResinCheckError` with every error, else return the bound program."""
    checked = _Checker(program).run()
    errors = [d for d in checked.diagnostics if d.is_error]
    if errors:
        raise ResinCheckError(errors)
    return checked
