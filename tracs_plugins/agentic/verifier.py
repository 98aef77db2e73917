"""The verifier: this project's Resin front end (parse, check, ground, compile) on a candidate.

It runs the same stages as ``tracs rules check`` and reports every diagnostic with its
line, column, the offending text of that line and the hint, in a form meant for the coder.
One extra check belongs to the agentic setting: every atom the program needs must be one
the StaR Map computes (a vocabulary atom); a made-up source line would compile but could
never be fed at test time.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

from tracs_plugins.resin.checker import check_program
from tracs_plugins.resin.errors import Diagnostic, ResinError
from tracs_plugins.resin.parser import parse_with_diagnostics
from tracs_plugins.resin.program import CompiledProgram, compile_program
from tracs_plugins.vocabulary import lookup

__all__ = ["VerifierResult", "format_diagnostics", "verify"]

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\([^()]*\))?|\S")


@dataclass
class VerifierResult:
    """What the front end said about one candidate.

    Attributes:
        compiled: it parsed, checked, grounded and compiled without error.
        diagnostics: every diagnostic as a dict (code, severity, line, column, message, hint, text, excerpt).
        summary: one line: targets and required atoms if compiled, else the error count.
        seconds: wall time of the verification.
        program: the compiled program (not serialised), for the probe.
    """

    compiled: bool
    diagnostics: list[dict[str, Any]]
    summary: str
    seconds: float = 0.0
    program: CompiledProgram | None = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "compiled": self.compiled,
            "diagnostics": self.diagnostics,
            "summary": self.summary,
            "seconds": self.seconds,
        }


def _excerpt(lines: list[str], d: Diagnostic) -> tuple[str, str]:
    """The offending text (token at the column) and the source line with a caret under it."""
    if d.line is None or not 1 <= d.line <= len(lines):
        return "", ""
    source = lines[d.line - 1]
    col = max(1, d.column or 1)
    match = _TOKEN.search(source, col - 1)
    token = match.group(0) if match and match.start() == col - 1 else source[col - 1 : col - 1 + 1]
    caret = " " * (col - 1) + "^" * max(1, len(token))
    return token, f"{source}\n{caret}"


def _as_dict(d: Diagnostic, lines: list[str]) -> dict[str, Any]:
    token, excerpt = _excerpt(lines, d)
    return {
        "code": d.code,
        "severity": d.severity,
        "line": d.line,
        "column": d.column,
        "message": d.message,
        "hint": d.hint,
        "text": token,
        "excerpt": excerpt,
    }


def _locate(text: str, key: str) -> tuple[int | None, int | None]:
    for i, line in enumerate(text.splitlines(), 1):
        col = line.find(key)
        if col >= 0 and not line[:col].lstrip().startswith("#"):
            return i, col + 1
    return None, None


def verify(text: str, path: str = "candidate.resin") -> VerifierResult:
    """Parse, check, ground and compile ``text``; every diagnostic, located, with its hint."""
    start = time.perf_counter()
    lines = text.splitlines()
    if not text.strip():
        d = Diagnostic(
            "the answer holds no program",
            1,
            1,
            "answer with the Resin program itself",
            path,
            code="empty-program",
        )
        return VerifierResult(False, [_as_dict(d, lines)], "empty answer", time.perf_counter() - start)
    program, syntax, failed = parse_with_diagnostics(text, path)
    diagnostics = check_program(program)
    if syntax:  # statements that failed to parse define nothing: drop the errors that follow from it
        diagnostics = syntax + [
            d
            for d in diagnostics
            if not (
                (d.code == "undefined-atom" and any(f"'{name}" in d.message for name in failed))
                or d.code in ("no-target", "unused-source")
            )
        ]
    compiled: CompiledProgram | None = None
    if not any(d.is_error for d in diagnostics):
        try:
            compiled = compile_program(program)
        except ResinError as exc:
            diagnostics = diagnostics + exc.diagnostics
    if compiled is not None:
        for key in compiled.required_atoms:
            if lookup(key) is None:
                line, col = _locate(text, key)
                diagnostics.append(
                    Diagnostic(
                        f"atom '{key}' is declared as a source but is not computed by the StaR Map",
                        line,
                        col,
                        "use only vocabulary atoms (listed in the system prompt) or atoms derived by rules; "
                        "remove the source(...) line",
                        path,
                        code="not-in-vocabulary",
                    )
                )
    diagnostics = sorted(diagnostics, key=lambda d: (d.line or 0, d.column or 0))
    ok = compiled is not None and not any(d.is_error for d in diagnostics)
    if ok and compiled is not None:
        atoms = ", ".join(compiled.required_atoms) or "none"
        summary = f"ok: targets {', '.join(compiled.targets)}; atoms: {atoms}"
    else:
        errors = sum(d.is_error for d in diagnostics)
        summary = f"{errors} error(s), {len(diagnostics) - errors} warning(s)"
    return VerifierResult(
        ok,
        [_as_dict(d, lines) for d in diagnostics],
        summary,
        time.perf_counter() - start,
        compiled if ok else None,
    )


def format_diagnostics(diagnostics: list[dict[str, Any]]) -> str:
    """The diagnostics as the coder reads them: location, message, the line with a caret, the hint."""
    out = []
    for d in diagnostics:
        where = f"line {d['line']}, column {d['column']}" if d.get("line") else "program"
        text = f" at '{d['text']}'" if d.get("text") else ""
        out.append(f"{where}: {d['severity']} [{d['code']}]{text}: {d['message']}")
        if d.get("excerpt"):
            out.extend("    " + line for line in d["excerpt"].splitlines())
        if d.get("hint"):
            out.append(f"  hint: {d['hint']}")
    return "\n".join(out)
