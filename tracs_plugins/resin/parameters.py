"""Clause parameters: the ``P(p)`` weights of probabilistic clauses, named and rewritable.

Every ground instance of one clause ``h <- P(p) if body.`` shares one parameter, named
as pyresin names its parameter groups: ``"{head}#{i}"`` with ``i`` the index of the
clause among the probabilistic clauses with the same head predicate (``lucky#0``,
``lucky#1``). The names cannot collide with atom keys (``#`` starts a comment), so the
evaluator takes them as extra inputs beside the sources (see
``CompiledProgram.evaluate(..., parameters=)``). :func:`rewrite_probabilities` writes a
program's text back with new numbers, every other character unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from .errors import Diagnostic, ResinError
from .lexer import tokenize
from .syntax import Program, Span

__all__ = ["ClauseParameter", "clause_parameters", "rewrite_probabilities", "format_probability"]


@dataclass(frozen=True)
class ClauseParameter:
    """One learnable weight: its name, the clause index the grounder uses, the written p."""

    name: str
    clause: int  # index into Program.clauses (the grounder's __pc index)
    probability: float
    span: Span


def clause_parameters(program: Program) -> dict[str, ClauseParameter]:
    """Name -> parameter for every ``P(...)`` clause of ``program``, in text order."""
    out: dict[str, ClauseParameter] = {}
    per_head: dict[str, int] = {}
    for index, clause in enumerate(program.clauses):
        if clause.probability is None:
            continue
        i = per_head.get(clause.head.name, 0)
        per_head[clause.head.name] = i + 1
        name = f"{clause.head.name}#{i}"
        out[name] = ClauseParameter(name, index, float(clause.probability), clause.span)
    return out


def format_probability(p: float, digits: int = 6) -> str:
    """``p`` to ``digits`` significant digits, the shortest form (``0.8``, ``0.794575``, ``1e-05``)."""
    return f"{float(p):.{digits}g}"


def rewrite_probabilities(program: Program, values: Mapping[str, float]) -> str:
    """``program.text`` with the number of each named clause's ``P(...)`` replaced.

    The clause's number is the first ``<- P ( NUMBER )`` token run at or after the
    clause's head; comments, layout and every other statement are kept byte for byte.
    """
    params = clause_parameters(program)
    unknown = sorted(set(values) - set(params))
    if unknown:
        raise ResinError(Diagnostic(f"unknown clause parameter(s): {', '.join(unknown)}", path=program.path,
                                    code="unknown-parameter",
                                    hint="parameters are " + (", ".join(params) or "none (no P(...) clauses)")))
    text = program.text
    line_starts = [0]
    for i, ch in enumerate(text):
        if ch == "\n":
            line_starts.append(i + 1)
    tokens = tokenize(text)
    edits: list[tuple[int, int, str]] = []
    for name, value in values.items():
        param = params[name]
        start = (param.span.line, param.span.column)
        k = next(i for i, t in enumerate(tokens) if (t.line, t.column) >= start)
        while k + 4 < len(tokens) and not (
                tokens[k].kind == "LARROW" and tokens[k + 1].text == "P" and tokens[k + 2].kind == "LPAREN"
                and tokens[k + 3].kind == "NUMBER" and tokens[k + 4].kind == "RPAREN"):
            k += 1
        if k + 4 >= len(tokens):
            raise ResinError(Diagnostic(f"cannot find the P(...) number of clause '{name}' in the text",
                                        path=program.path, line=param.span.line, column=param.span.column,
                                        code="rewrite", hint="write the weight as P(0.8), a plain number"))
        tok = tokens[k + 3]
        offset = line_starts[tok.line - 1] + tok.column - 1
        edits.append((offset, offset + len(tok.text), format_probability(float(value))))
    for lo, hi, new in sorted(edits, reverse=True):
        text = text[:lo] + new + text[hi:]
    return text
