"""The abstract syntax of Resin programs (the parser's output, the checker's input).

Nodes are frozen dataclasses carrying their source location, so every later stage
can point back at the text it is complaining about.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tracs_plugins.vocabulary import SourceKind

__all__ = [
    "Span",
    "Term",
    "Atom",
    "Literal",
    "Comparison",
    "BodyItem",
    "Clause",
    "SourceDecl",
    "TargetDecl",
    "Statement",
    "Program",
    "COMPARISON_OPS",
]

#: Comparison operators.
COMPARISON_OPS: tuple[str, ...] = ("<", "<=", ">", ">=", "==", "!=")


@dataclass(frozen=True)
class Span:
    """Where a node starts in the text (1-based line and column) and in which file."""

    line: int
    column: int
    path: str | None = None


@dataclass(frozen=True)
class Term:
    """An argument of an atom: a constant (``bike_lane``), an integer, a string (``"park"``, text
    with its quotes, a clingo string) or a variable (``X``)."""

    text: str
    is_variable: bool = False

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Atom:
    """``name`` or ``name(arg, ...)``; its ``key`` is the canonical text, e.g. ``over(bike_lane)``."""

    name: str
    args: tuple[Term, ...]
    span: Span

    @property
    def key(self) -> str:
        if not self.args:
            return self.name
        return f"{self.name}({','.join(a.text for a in self.args)})"

    @property
    def signature(self) -> tuple[str, int]:
        return (self.name, len(self.args))

    @property
    def is_ground(self) -> bool:
        return not any(a.is_variable for a in self.args)

    @property
    def variables(self) -> tuple[str, ...]:
        return tuple(a.text for a in self.args if a.is_variable)

    def __str__(self) -> str:
        return self.key


@dataclass(frozen=True)
class Literal:
    """A boolean body literal: ``atom`` or ``not atom``."""

    atom: Atom
    negated: bool
    span: Span


@dataclass(frozen=True)
class Comparison:
    """``atom OP value`` on a numeric atom, or ``atom OP other`` between two numeric atoms
    (then ``value`` is unused); ``negated`` for ``not atom OP ...``."""

    atom: Atom
    op: str
    value: float
    span: Span
    negated: bool = False
    other: Atom | None = None

    @property
    def atoms(self) -> tuple[Atom, ...]:
        return (self.atom,) if self.other is None else (self.atom, self.other)

    @property
    def variables(self) -> tuple[str, ...]:
        return tuple(v for a in self.atoms for v in a.variables)

    def __str__(self) -> str:
        right = f"{self.value:g}" if self.other is None else self.other.key
        text = f"{self.atom.key} {self.op} {right}"
        return f"not {text}" if self.negated else text


BodyItem = Literal | Comparison


@dataclass(frozen=True)
class Clause:
    """``head.``, ``head if body.`` or the probabilistic ``head <- P(p) [if body].``"""

    head: Atom
    body: tuple[BodyItem, ...]
    span: Span
    probability: float | None = None


@dataclass(frozen=True)
class SourceDecl:
    """``atom <- source("/topic", Kind).``, or ``{a, b} <- source("/topic", Categorical).``
    (then ``atom`` is the first category and ``categories`` all of them)."""

    atom: Atom
    topic: str
    kind: SourceKind
    span: Span
    topic_span: Span
    categories: tuple[Atom, ...] = ()


@dataclass(frozen=True)
class TargetDecl:
    """``atom -> target("/topic").``"""

    atom: Atom
    topic: str
    span: Span
    topic_span: Span


Statement = Clause | SourceDecl | TargetDecl


@dataclass(frozen=True)
class Program:
    """A parsed program: its statements in text order, and where it came from."""

    statements: tuple[Statement, ...]
    path: str | None = None
    text: str = field(default="", repr=False)

    @property
    def clauses(self) -> list[Clause]:
        return [s for s in self.statements if isinstance(s, Clause)]

    @property
    def sources(self) -> list[SourceDecl]:
        return [s for s in self.statements if isinstance(s, SourceDecl)]

    @property
    def targets(self) -> list[TargetDecl]:
        return [s for s in self.statements if isinstance(s, TargetDecl)]
