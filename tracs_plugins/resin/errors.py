"""Diagnostics and the exception family of the Resin engine.

Every message reads ``path:line:col: severity: message (hint: ...)`` because the
messages are fed back verbatim to an LLM coder (the verifier's feedback): the
location says where, the message what, and the hint what to do.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from tracs_plugins.errors import TracsError

__all__ = [
    "Diagnostic",
    "ResinError",
    "ResinSyntaxError",
    "ResinCheckError",
    "ResinGroundingError",
    "ResinEvaluationError",
]


@dataclass(frozen=True)
class Diagnostic:
    """One finding about a program, with its location (1-based line and column)."""

    message: str
    line: int | None = None
    column: int | None = None
    hint: str | None = None
    path: str | None = None
    severity: str = "error"  # "error" or "warning"
    code: str = "error"  # short machine-readable kind, e.g. "undefined-atom"

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def format(self) -> str:
        """The one-line form ``path:line:col: severity: message (hint: ...)``."""
        where = self.path or "<program>"
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        text = f"{where}: {self.severity}: {self.message}"
        if self.hint:
            text += f" (hint: {self.hint})"
        return text

    def __str__(self) -> str:
        return self.format()


class ResinError(TracsError):
    """Base class of every error the engine raises on bad programs or inputs.

    Attributes mirror the first diagnostic (``line``, ``column``, ``hint``, ``path``);
    ``diagnostics`` holds all of them (a checker reports every problem at once).
    """

    def __init__(self, diagnostics: Diagnostic | Sequence[Diagnostic] | str, **location: object) -> None:
        if isinstance(diagnostics, ResinError):  # re-raised by a library that rebuilds exceptions
            diagnostics = diagnostics.diagnostics
        if isinstance(diagnostics, str):
            diagnostics = Diagnostic(diagnostics, **location)  # type: ignore[arg-type]
        if isinstance(diagnostics, Diagnostic):
            diagnostics = [diagnostics]
        self.diagnostics: list[Diagnostic] = list(diagnostics)
        first = self.diagnostics[0] if self.diagnostics else Diagnostic("unknown error")
        self.message = first.message
        self.line = first.line
        self.column = first.column
        self.hint = first.hint
        self.path = first.path
        super().__init__("\n".join(d.format() for d in self.diagnostics))


class ResinSyntaxError(ResinError):
    """The text is not a Resin program (lexing or parsing failed)."""


class ResinCheckError(ResinError):
    """The program parses but is ill-formed (undefined atoms, types, stratification...)."""


class ResinGroundingError(ResinError):
    """Grounding or compilation exceeded a documented limit, or clingo rejected the program."""


class ResinEvaluationError(ResinError):
    """Source values given to a compiled program are missing, mistyped or malformed."""


@dataclass
class DiagnosticSink:
    """Collects diagnostics while a stage runs, so all problems are reported at once."""

    path: str | None = None
    items: list[Diagnostic] = field(default_factory=list)

    def error(self, message: str, line: int | None, column: int | None, hint: str | None = None,
              code: str = "error", path: str | None = None) -> None:
        self.items.append(Diagnostic(message, line, column, hint, path or self.path, "error", code))

    def warning(self, message: str, line: int | None, column: int | None, hint: str | None = None,
                code: str = "warning", path: str | None = None) -> None:
        self.items.append(Diagnostic(message, line, column, hint, path or self.path, "warning", code))

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.items if d.is_error]
