"""Parser: the paper's listings verbatim, located syntax errors, and fuzzing."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.resin import ResinError, ResinSyntaxError, compile_program, parse_program
from tracs_plugins.resin.syntax import Clause, Comparison, SourceDecl, TargetDecl

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules"


@pytest.mark.parametrize("path", sorted(RULES.glob("*.resin")), ids=lambda p: p.stem)
def test_shipped_rules_parse(path: Path) -> None:
    program = parse_program(path.read_text(), path)
    assert program.targets and program.clauses
    assert all(s.span.path == str(path) for s in program.statements)


def test_statement_forms_and_locations() -> None:
    prog = parse_program('d <- source("/d", Density).\n'
                         'ok if not over(crossing) and 3 < d and speed <= 5.\n'
                         'lucky <- P(0.25) if ok.\n'
                         'ok -> target("/ok").\n', "x.resin")
    src, rule, prob, tgt = prog.statements
    assert isinstance(src, SourceDecl) and src.kind.value == "Density"
    assert isinstance(rule, Clause) and rule.body[0].negated
    flipped = rule.body[1]
    assert isinstance(flipped, Comparison) and (flipped.atom.key, flipped.op, flipped.value) == ("d", ">", 3.0)
    assert (rule.body[2].span.line, rule.body[2].span.column) == (2, 40)
    assert isinstance(prob, Clause) and prob.probability == 0.25
    assert isinstance(tgt, TargetDecl) and tgt.topic == "/ok"


@pytest.mark.parametrize(("text", "where", "needle"), [
    ("a :- b.", (1, 3), "head if body"),
    ("a if b, c.", (1, 7), "join body literals with 'and'"),
    ("a if b or c.", (1, 8), "one clause per alternative"),
    ("a if b", (1, 7), "end every statement with '.'"),
    ('x <- source("/x, Probability).', (1, 13), "unterminated string"),
    ("a if speed < .", (1, 14), "expected a number"),
    ("a <- P(1.5).", (1, 8), "outside [0, 1]"),
    ("a if X.", (1, 6), "capitalised words are variables"),
    ("a if b = 3.", (1, 8), "comparisons are"),
    ("speed <-5.", (1, 9), "speed < -5"),
    ("_a if b.", (1, 1), "lowercase"),
])
def test_syntax_errors_are_located(text: str, where: tuple[int, int], needle: str) -> None:
    with pytest.raises(ResinSyntaxError) as info:
        parse_program(text, "bad.resin")
    err = info.value
    assert (err.line, err.column) == where
    assert err.path == "bad.resin"
    assert needle in str(err)
    assert str(err).startswith(f"bad.resin:{where[0]}:{where[1]}: error: ")


def test_every_syntax_error_is_reported() -> None:
    with pytest.raises(ResinSyntaxError) as info:
        parse_program("a :- b.\nok if c.\nb if c, d.\n")
    assert [d.line for d in info.value.diagnostics] == [1, 3]


def test_number_followed_by_statement_end() -> None:
    prog = parse_program("a if speed <= 5.\nb if speed > 5.0.\nc if speed < -2.5e1.\n")
    assert [c.body[0].value for c in prog.clauses] == [5.0, 5.0, -25.0]


_ALPHABET = st.sampled_from(list("abcXY_ (),.<>=-+#\"/\n:01259") + ["if ", "and ", "not ", "<-", "->",
                                                                     "source", "target", "P(", "Density"])


@settings(max_examples=300, deadline=None)
@given(st.lists(_ALPHABET, max_size=60).map("".join))
def test_fuzz_parser_raises_only_resin_errors(text: str) -> None:
    try:
        parse_program(text)
    except ResinError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_fuzz_any_text_compiles_or_raises_resin_errors(text: str) -> None:
    try:
        compile_program(text)
    except ResinError:
        pass
