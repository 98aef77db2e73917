"""A rule program and every atom it derives, compiled so that each can be evaluated on its own.

An audit asks not only "does the ground truth satisfy ``bus_ok``?" but which clause of it
fails: ``no_sharp_turn``, ``no_hard_accel`` or ``use_bus_lane``. Each derived atom without
variables (every clause head of the shipped programs) becomes one extra target of the same
program, so the one compiled circuit gives P of the program's target and of each of its
components from the same source values.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tracs_plugins.resin import CompiledProgram, compile_program
from tracs_plugins.resin.parser import parse_program
from tracs_plugins.resin.syntax import Clause
from tracs_plugins.resources import resolve_rules

__all__ = ["AuditProgram", "audit_programs", "AUDIT_TOPIC_PREFIX"]

#: Topic prefix of the targets added for the components (never a user topic).
AUDIT_TOPIC_PREFIX = "/tracs_audit/"


@dataclass(frozen=True)
class AuditProgram:
    """One rules file with its components as extra targets.

    Attributes:
        name: the file's stem (``buses``), as tables show it.
        path: the rules file.
        target: the program's own (first declared) target.
        components: the derived ground atoms in order of first definition; the target last
            if it is one of them.
        program: compiled with every component as a target.
    """

    name: str
    path: str
    target: str
    components: tuple[str, ...]
    program: CompiledProgram


def _derived_ground_atoms(text: str, path: str) -> list[str]:
    program = parse_program(text, path)
    seen: dict[str, None] = {}
    for statement in program.statements:
        if isinstance(statement, Clause) and not any(t.is_variable for t in statement.head.args):
            seen.setdefault(statement.head.key, None)
    return list(seen)


def audit_program(path: str | Path) -> AuditProgram:
    """Compile ``path`` with each derived ground atom as an extra target (see the module doc)."""
    path = str(path)
    text = Path(path).read_text(encoding="utf-8")
    own = compile_program(text, path)  # errors point at the user's file, before anything is added
    target = own.targets[0]
    derived = [a for a in _derived_ground_atoms(text, path) if a not in own.targets]
    extra = "".join(f'\n{atom} -> target("{AUDIT_TOPIC_PREFIX}{atom}").' for atom in derived)
    program = compile_program(text + "\n" + extra + "\n", path)
    return AuditProgram(Path(path).stem, path, target, (*derived, target), program)


def audit_programs(rules: str | Path | list[str | Path]) -> list[AuditProgram]:
    """One :class:`AuditProgram` per rules file (paths or shipped names, e.g. ``"buses,all"``)."""
    items = rules.split(",") if isinstance(rules, str) else rules
    return [audit_program(p) for p in resolve_rules([str(i).strip() for i in items if str(i).strip()])]
