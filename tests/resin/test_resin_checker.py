"""Checker: every class of error is found, located, and comes with an actionable hint."""

from __future__ import annotations

import pytest

from tracs_plugins.resin import ResinCheckError, check_program, compile_program, parse_program


def _errors(text: str) -> list:
    return [d for d in check_program(parse_program(text, "r.resin")) if d.is_error]


@pytest.mark.parametrize(("text", "code", "where", "needle"), [
    ("ok if over(bike_lanes).\nok -> target(\"/ok\").", "undefined-atom", (1, 7), "did you mean 'over(bike_lane)'"),
    ("ok if fast.\nok -> target(\"/ok\").", "undefined-atom", (1, 7), "vocabulary atoms are"),
    ('x <- source("x", Probability).\nok if x.\nok -> target("/ok").', "malformed-topic", (1, 13), "topics look like"),
    ("ok if speed.\nok -> target(\"/ok\").", "numeric-as-boolean", (1, 7), "compare it"),
    ("ok if is_bus < 1.\nok -> target(\"/ok\").", "comparison-on-boolean", (1, 7), "use it as a literal"),
    ("a if not b.\nb if not a.\na -> target(\"/a\").", "non-stratified", (1, 6), "a -> not b -> a"),
    ("ok if speed < 5.", "no-target", (None, None), "landscape if"),
    ("p(X) if over(crossing).\nok if p(a).\nok -> target(\"/ok\").", "unsafe-variable", (1, 1), "positive body atom"),
    ("over(crossing) if speed < 3.\nok if over(crossing).\nok -> target(\"/ok\").", "source-as-head", (1, 1), "my_over"),
    ("p(a) if is_bus.\nok if p(b).\nok -> target(\"/ok\").", "undefined-atom", (2, 7), "rules define p(a)"),
    ("ok if is_bus.\nnothing -> target(\"/n\").", "undefined-atom", (2, 1), "undefined atom 'nothing'"),
])
def test_check_errors(text: str, code: str, where: tuple, needle: str) -> None:
    errors = _errors(text)
    assert [e.code for e in errors] == [code], errors
    err = errors[0]
    assert (err.line, err.column) == where
    assert needle in err.format()


def test_unknown_source_type_has_suggestion() -> None:
    with pytest.raises(Exception) as info:
        parse_program('d <- source("/d", Densty).')
    assert "did you mean Density?" in str(info.value)


def test_all_errors_at_once_and_raise() -> None:
    text = "a if speed.\nb if is_bus > 2.\nc if over(nowhere).\nc -> target(\"/c\")."
    with pytest.raises(ResinCheckError) as info:
        compile_program(text, "r.resin")
    assert [d.code for d in info.value.diagnostics] == ["numeric-as-boolean", "comparison-on-boolean",
                                                         "undefined-atom"]
    assert info.value.path == "r.resin" and info.value.line == 1 and info.value.hint


def test_default_target_is_landscape_with_a_warning() -> None:
    prog = compile_program("landscape if not over(crossing).\nlandscape if speed < 5.0.")
    assert prog.targets == ["landscape"] and prog.topics["landscape"] == "/landscape"
    assert [d.code for d in prog.diagnostics] == ["default-target"]


def test_explicit_source_overrides_vocabulary() -> None:
    prog = compile_program('speed <- source("/my/speed", Density).\nslow if speed < 5.\nslow -> target("/s").')
    assert prog.required_atoms["speed"].value == "Density"
    assert any(d.code == "kind-override" for d in prog.diagnostics)


def test_context_atoms_bind_without_source_lines() -> None:
    prog = compile_program("ok if not is_pedestrian.\nok if speed <= 5.\nok -> target(\"/ok\").")
    assert prog.required_atoms["is_pedestrian"].value == "Boolean"
    assert prog.required_atoms["speed"].value == "Number"
