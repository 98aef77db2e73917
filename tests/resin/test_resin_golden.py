"""Golden programs: each file under golden/ states its expected P(target) or errors in its header.

Header lines: ``# given: atom=value; ...`` with ``# expect: p``, or ``# expect-error: LINE:COL CODE``
(``-`` for an error without a location).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tracs_plugins.resin.program import load_rules
from tracs_plugins.rules.cli import check_file, parse_assignment

GOLDEN = sorted((Path(__file__).parent / "golden").glob("*.resin"))


def _header(path: Path, key: str) -> list[str]:
    return [line.split(":", 1)[1].strip() for line in path.read_text().splitlines()
            if line.startswith(f"# {key}:")]


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
def test_golden(path: Path) -> None:
    errors = _header(path, "expect-error")
    if errors:
        diagnostics, summary = check_file(str(path))
        got = [(f"{d.line}:{d.column}" if d.line else "-", d.code) for d in diagnostics if d.is_error]
        want = [tuple(e.split()) for e in errors]
        assert summary is None
        assert got == want, [d.format() for d in diagnostics]
        return
    (given,) = _header(path, "given")
    (expect,) = _header(path, "expect")
    values = dict(parse_assignment(part) for part in given.split(";"))
    program = load_rules(path)
    assert program.probability({k: values[k] for k in program.required_atoms}) == pytest.approx(float(expect),
                                                                                                   abs=1e-9)
