"""The wider language (issue 23): variables over declared sources, context facts, categorical
sources, ==/!=, atom-vs-atom comparisons, string/integer arguments, the four densities.
Each against the brute-force oracle (``reference.py``) or a closed form written here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tracs_plugins.resin import ResinCheckError, ResinEvaluationError, ResinGroundingError, compile_program
from tracs_plugins.resin.reference import brute_force_probability
from tracs_plugins.sources import Exponential, LogNormal, Normal, Uniform
from tracs_plugins.vocabulary import CONTEXT_ATOMS, SourceKind


def _phi(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2))


HOSPITAL = '''
distance(hospital) <- source("/map/distance/hospital", Density).
over(park) <- source("/map/over/park", Probability).
near(X) if distance(X) < 20.
landscape if near(hospital) and over(park).
landscape -> target("/landscape").
'''


def test_variable_reaches_declared_non_vocabulary_argument() -> None:
    """The issue's silent zero: distance(X) must range over the declared distance(hospital)."""
    prog = compile_program(HOSPITAL)
    assert set(prog.required_atoms) == {"distance(hospital)", "over(park)"}
    assert not [d for d in prog.diagnostics if d.code in ("unused-source", "unreached-source")]
    values = {"distance(hospital)": Normal(10.0, 5.0), "over(park)": 0.5}
    want = 0.5 * _phi(2.0)
    assert prog.probability(values) == pytest.approx(want, abs=1e-12)
    assert brute_force_probability(HOSPITAL, values) == pytest.approx(want, abs=1e-12)


def test_variable_over_vocabulary_and_declared_together() -> None:
    text = 'distance(hospital) <- source("/d/h", Density).\nnear if distance(X) < 5.\nnear -> target("/n").'
    prog = compile_program(text)
    assert "distance(hospital)" in prog.required_atoms and "distance(crossing)" in prog.required_atoms


def test_unreached_declared_source_is_a_warning_with_location() -> None:
    text = ('distance(hospital) <- source("/d/h", Density).\ndistance(airport) <- source("/d/a", Density).\n'
            'critical(airport).\nnear(X) if critical(X) and distance(X) < 20.\nany if near(X).\n'
            'any -> target("/any").')
    prog = compile_program(text)
    (warning,) = [d for d in prog.diagnostics if d.code == "unreached-source"]
    assert (warning.line, warning.column) == (1, 1) and "distance(hospital)" in warning.message
    assert set(prog.required_atoms) == {"distance(airport)"}


def test_mixed_kinds_under_one_variable_are_refused() -> None:
    text = ('size(a) <- source("/s/a", Number).\nsize(b) <- source("/s/b", Probability).\n'
            'big if size(X) > 3.\nbig -> target("/big").')
    with pytest.raises(ResinCheckError) as info:
        compile_program(text)
    assert info.value.diagnostics[0].code == "mixed-kinds"


def test_rule_head_unifying_with_a_declared_source_is_refused() -> None:
    text = 'level(a) <- source("/l", Probability).\nlevel(X) if over(X).\nlevel(a) -> target("/t").'
    with pytest.raises(ResinCheckError) as info:
        compile_program(text)
    assert any(d.code == "source-as-head" for d in info.value.diagnostics)


@pytest.mark.parametrize("cls", sorted(CONTEXT_ATOMS))
def test_context_fact_equals_the_context(cls: str) -> None:
    """'is_<class>.' gives the numbers of is_<class>=1 and every other context atom 0."""
    body = ('ok if not is_pedestrian.\nok if speed <= 5.\nok2 if ok and not is_bus.\nok2 if is_cyclist.\n'
            'ok2 -> target("/t").\n')
    with_fact = compile_program(f"{cls}.\n" + body)
    plain = compile_program(body)
    assert not any(k in CONTEXT_ATOMS for k in with_fact.required_atoms)
    for speed in (3.0, 5.0, 9.0):
        context = {k: float(k == cls) for k in CONTEXT_ATOMS}
        want = plain.probability({**context, "speed": speed})
        assert with_fact.probability({"speed": speed}) == want
        assert brute_force_probability(f"{cls}.\n" + body, {"speed": speed}) == want


def test_context_atom_as_rule_head_stays_refused() -> None:
    with pytest.raises(ResinCheckError) as info:
        compile_program('is_bus if over(bus_lane).\nok if is_bus.\nok -> target("/t").')
    assert "only be stated as a fact" in info.value.diagnostics[0].hint


WEATHER = '''{sunny, rainy, snowy} <- source("/weather", Categorical).
slow_ok if speed < 30.
ok if sunny.
ok if rainy and slow_ok.
bad if sunny and rainy.
ok -> target("/ok").
bad -> target("/bad").
'''


def test_categorical_is_one_variable_batched_and_validated() -> None:
    prog = compile_program(WEATHER)
    assert prog.required_atoms["sunny"] is SourceKind.CATEGORICAL
    sunny, rainy = np.array([0.2, 0.5, 1.0]), np.array([0.3, 0.5, 0.0])
    values = {"sunny": sunny, "rainy": rainy, "snowy": 1 - sunny - rainy, "speed": np.array([10.0, 40.0, 10.0])}
    np.testing.assert_allclose(prog.evaluate(values), [0.5, 0.5, 1.0], atol=1e-12)
    assert np.all(prog.evaluate(values, "bad") == 0)
    for i in range(3):
        point = {k: float(v[i]) for k, v in values.items()}
        assert brute_force_probability(WEATHER, point) == pytest.approx(prog.evaluate(values)[i], abs=1e-12)
    with pytest.raises(ResinEvaluationError) as info:
        prog.evaluate({**values, "snowy": np.zeros(3)})
    assert info.value.diagnostics[0].code == "categorical-sum" and "{sunny, rainy, snowy}" in str(info.value)
    torch_values = {k: torch.tensor(v, requires_grad=k == "sunny") for k, v in values.items()}
    p = prog.evaluate(torch_values)
    np.testing.assert_allclose(p.detach().numpy(), [0.5, 0.5, 1.0], atol=1e-12)
    p.sum().backward()
    np.testing.assert_allclose(torch_values["sunny"].grad.numpy(), [1.0, 1.0, 1.0])
    with pytest.raises(ResinEvaluationError):
        prog.evaluate({**torch_values, "snowy": torch.zeros(3)})


def test_categorical_as_a_plain_source_line_is_a_syntax_error() -> None:
    with pytest.raises(Exception) as info:
        compile_program('sunny <- source("/w", Categorical).\nok if sunny.\nok -> target("/t").')
    assert "categories" in str(info.value)


@pytest.mark.parametrize("op", ["<", "<=", ">", ">=", "==", "!="])
@pytest.mark.parametrize(("a", "b"), [(2.0, 2.0), (1.0, 2.0), (3.0, 2.0)])
def test_atom_vs_atom_on_numbers_at_ties(op: str, a: float, b: float) -> None:
    text = f'x <- source("/x", Number).\ny <- source("/y", Number).\nt if x {op} y and x < 10.\nt -> target("/t").'
    want = float(eval(f"{a} {op} {b}"))  # noqa: S307 - the six operators on two literals
    assert compile_program(text).probability({"x": a, "y": b}) == want
    assert brute_force_probability(text, {"x": a, "y": b}) == want
    # the same with point-mass Normals (std 0): identical
    dens = text.replace("Number", "Density").replace(" and x < 10", "")
    assert compile_program(dens).probability({"x": Normal(a, 0.0), "y": Normal(b, 0.0)}) == want


def test_atom_vs_atom_normals_closed_form_and_gradient() -> None:
    text = 'x <- source("/x", Density).\ny <- source("/y", Density).\nt if x > y.\nt -> target("/t").'
    prog = compile_program(text)
    mx, sx, my, sy = 1.0, 1.5, 0.2, 0.5
    want = _phi((mx - my) / math.hypot(sx, sy))
    values = {"x": Normal(mx, sx), "y": Normal(my, sy)}
    assert prog.probability(values) == pytest.approx(want, abs=1e-12)
    assert brute_force_probability(text, values) == pytest.approx(want, abs=1e-9)  # quadrature
    mean = torch.tensor([mx], dtype=torch.float64, requires_grad=True)
    p = prog.evaluate({"x": Normal(mean, torch.tensor([sx], dtype=torch.float64)), "y": Normal(my, sy)})
    p.sum().backward()
    s = math.hypot(sx, sy)
    dens = math.exp(-0.5 * ((mx - my) / s) ** 2) / (s * math.sqrt(2 * math.pi))
    assert float(mean.grad[0]) == pytest.approx(dens, rel=1e-9)


def test_density_compared_with_a_number_atom() -> None:
    text = 'd <- source("/d", Density).\nlim <- source("/l", Number).\nt if d < lim and lim > 2.\nt -> target("/t").'
    prog = compile_program(text)
    assert prog.probability({"d": Normal(3.0, 2.0), "lim": 4.0}) == pytest.approx(_phi(0.5), abs=1e-12)
    assert prog.probability({"d": Normal(3.0, 2.0), "lim": 1.0}) == 0.0


def test_correlated_density_pair_is_refused_and_other_families_need_normal() -> None:
    with pytest.raises(ResinGroundingError) as info:
        compile_program('x <- source("/x", Density).\ny <- source("/y", Density).\n'
                        't if x > y.\nt if y < 5.\nt -> target("/t").')
    assert info.value.diagnostics[0].code == "correlated-comparison"
    prog = compile_program('x <- source("/x", Density).\ny <- source("/y", Density).\nt if x > y.\nt -> target("/t").')
    with pytest.raises(ResinEvaluationError):
        prog.probability({"x": Exponential(1.0), "y": Normal(0.0, 1.0)})


@pytest.mark.parametrize(("value", "lo_hi"), [
    (LogNormal(1.0, 0.5), lambda t: _phi((math.log(t) - 1.0) / 0.5)),
    (Exponential(0.3), lambda t: 1 - math.exp(-0.3 * t)),
    (Uniform(2.0, 9.0), lambda t: min(1.0, max(0.0, (t - 2.0) / 7.0))),
])
def test_densities_numpy_torch_and_oracle(value, lo_hi) -> None:
    text = 'd <- source("/d", Density).\nmid if d > 3 and d <= 5.\nlow if d < 1.\nmid if low.\nmid -> target("/m").'
    want = lo_hi(5.0) - lo_hi(3.0) + lo_hi(1.0)
    prog = compile_program(text)
    assert prog.probability({"d": value}) == pytest.approx(want, abs=1e-12)
    assert brute_force_probability(text, {"d": value}) == pytest.approx(want, abs=1e-12)
    params = [torch.tensor([float(x)], dtype=torch.float64, requires_grad=True) for x in value]
    p = prog.evaluate({"d": type(value)(*params)})
    assert float(p.detach()[0]) == pytest.approx(want, abs=1e-12)
    p.sum().backward()
    eps = 1e-6
    for i, x in enumerate(value):
        up = list(value)
        up[i] = x + eps
        down = list(value)
        down[i] = x - eps
        fd = (prog.probability({"d": type(value)(*up)}) - prog.probability({"d": type(value)(*down)})) / (2 * eps)
        assert float(params[i].grad[0]) == pytest.approx(fd, abs=1e-6)


@pytest.mark.parametrize(("value", "problem"), [
    (LogNormal(1.0, -0.5), "sigma >= 0"), (Exponential(0.0), "> 0"), (Uniform(3.0, 2.0), "low <= high"),
])
def test_invalid_distribution_parameters(value, problem: str) -> None:
    prog = compile_program('d <- source("/d", Density).\nt if d < 5.\nt -> target("/t").')
    with pytest.raises(ResinEvaluationError, match=problem):
        prog.probability({"d": value})


def test_point_masses_of_every_family_at_the_threshold() -> None:
    """A zero-spread distribution at t: '<' false, '<=' true (as a Number)."""
    for value, t in ((Normal(5.0, 0.0), 5), (LogNormal(0.0, 0.0), 1), (Uniform(5.0, 5.0), 5)):
        text = (f'd <- source("/d", Density).\nlt if d < {t}.\nle if d <= {t}.\nlt -> target("/lt").\n'
                'le -> target("/le").')
        prog = compile_program(text)
        assert prog.probability({"d": value}, "lt") == 0.0, value
        assert prog.probability({"d": value}, "le") == 1.0, value
        assert brute_force_probability(text, {"d": value}, "le") == 1.0


def test_string_and_integer_arguments_are_distinct_terms() -> None:
    text = ('over("park") <- source("/p", Probability).\nover(park) <- source("/q", Probability).\n'
            'lane(-2) <- source("/l", Probability).\nok if over("park") and not over(park) and lane(-2).\n'
            'ok -> target("/t").')
    prog = compile_program(text)
    assert set(prog.required_atoms) == {'over("park")', "over(park)", "lane(-2)"}
    values = {'over("park")': 0.5, "over(park)": 0.2, "lane(-2)": 0.9}
    assert prog.probability(values) == pytest.approx(0.5 * 0.8 * 0.9, abs=1e-12)
    assert brute_force_probability(text, values) == pytest.approx(0.5 * 0.8 * 0.9, abs=1e-12)


def test_context_fact_applies_to_a_conjunction_of_files(tmp_path) -> None:
    from tracs_plugins.resin import load_rules

    a = tmp_path / "a.resin"
    a.write_text("is_pedestrian.\nlandscape if not is_bus and speed < 5.\n")
    b = tmp_path / "b.resin"
    b.write_text("landscape if is_pedestrian and not over(drivable_area).\n")
    prog = load_rules([a, b])
    assert set(prog.required_atoms) == {"speed", "over(drivable_area)"}
    assert prog.probability({"speed": 3.0, "over(drivable_area)": 0.25}) == pytest.approx(0.75)


@pytest.mark.parametrize("cls", sorted(CONTEXT_ATOMS))
def test_shipped_conjunction_with_an_appended_class_fact(cls: str) -> None:
    """What the TraCS authors' pipeline does: all.resin + 'is_<class>.' = the context given as 0/1."""
    from tracs_plugins.resources import locate_rules

    text = locate_rules("all").read_text()
    with_fact = compile_program(text + f"\n{cls}.\n")
    plain = compile_program(text)
    rng = np.random.default_rng(5)
    n = 2000
    values: dict = {}
    for key, kind in plain.required_atoms.items():
        if kind is SourceKind.DENSITY:
            values[key] = Normal(rng.uniform(0, 12, n), rng.choice([0.0, 2.0], n))
        elif kind is SourceKind.NUMBER:
            values[key] = rng.choice([0.0, 5.0, rng.uniform(-3, 40)], n)
        else:
            values[key] = np.full(n, float(key == cls)) if key in CONTEXT_ATOMS else rng.uniform(0, 1, n)
    assert not any(k in CONTEXT_ATOMS for k in with_fact.required_atoms)
    np.testing.assert_allclose(with_fact.evaluate({k: v for k, v in values.items() if k not in CONTEXT_ATOMS}),
                               plain.evaluate(values), rtol=0, atol=1e-12)  # other diagram: rounding only


@pytest.mark.parametrize(("text", "code"), [
    ('{a, a} <- source("/w", Categorical).\nt if a.\nt -> target("/t").', "duplicate-source"),
    ('{a(X), b} <- source("/w", Categorical).\nt if b.\nt -> target("/t").', "non-ground-source"),
    ('{a, b} <- source("/w", Categorical).\nt if a < 3.\nt -> target("/t").', "comparison-on-boolean"),
    ('x <- source("/x", Density).\nt if x > over(crossing).\nt -> target("/t").', "comparison-on-boolean"),
])
def test_new_check_errors(text: str, code: str) -> None:
    with pytest.raises(ResinCheckError) as info:
        compile_program(text)
    assert code in [d.code for d in info.value.diagnostics]
    assert all(d.line is not None for d in info.value.diagnostics)


@pytest.mark.parametrize("text", [
    '{a, b} <- source("/w", Probability).', '{a, b <- source("/w", Categorical).', '{} <- source("/w", Categorical).',
    'a if x > .', 'a if over(3.5).',
])
def test_new_syntax_errors(text: str) -> None:
    from tracs_plugins.resin import ResinSyntaxError

    with pytest.raises(ResinSyntaxError) as info:
        compile_program(text)
    assert info.value.line == 1 and info.value.column is not None


def test_draw_names_categorical_and_pair_values() -> None:
    from tracs_plugins.resin.diagram_graph import value_label, variable_label

    prog = compile_program('{sunny, rainy} <- source("/w", Categorical).\nx <- source("/x", Density).\n'
                           'y <- source("/y", Density).\nok if sunny.\nok if rainy and x > y.\nok -> target("/ok").')
    labels = {variable_label(prog.diagram, i): [value_label(v, j) for j in range(v.arity)]
              for i, v in enumerate(prog.diagram.variables)}
    assert labels == {"{sunny, rainy}": ["sunny", "rainy"], "x vs y": ["< y", "= y", "> y"]}


def test_explanations_cover_categorical_pair_and_other_densities() -> None:
    """The semirings read the new variables: the critical query's P equals evaluate, and the most
    probable explanation is the best world by explicit enumeration."""
    from tracs_plugins.resin.semirings import critical_atoms, most_probable

    prog = compile_program('{sunny, rainy, foggy} <- source("/w", Categorical).\nx <- source("/x", Density).\n'
                           'y <- source("/y", Density).\nd <- source("/d", Density).\nok if sunny.\n'
                           'ok if rainy and x > y and d < 3.\nok -> target("/ok").')
    w = {"sunny": np.array([0.1, 0.6]), "rainy": np.array([0.8, 0.2]), "foggy": np.array([0.1, 0.2])}
    values = {**w, "x": Normal(np.array([2.0, 0.0]), np.ones(2)), "y": Normal(np.zeros(2), np.ones(2)),
              "d": LogNormal(np.zeros(2), np.full(2, 0.5))}
    np.testing.assert_allclose(critical_atoms(prog, values).probability, prog.evaluate(values), atol=1e-12)
    p_gt = np.array([_phi(2 / math.sqrt(2)), 0.5])
    p_d = _phi(math.log(3) / 0.5)
    # a full world: sunny with the likeliest pair and d values, or rainy with x > y and d < 3
    best = np.maximum(w["sunny"] * np.maximum(p_gt, 1 - p_gt) * max(p_d, 1 - p_d), w["rainy"] * p_gt * p_d)
    np.testing.assert_allclose(most_probable(prog, values).probability, best, atol=1e-12)
