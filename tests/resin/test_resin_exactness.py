"""Exactness: compiled P(target) equals a brute-force sum over all possible worlds."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from resin_strategies import language_programs, language_values, point_values, programs

from tracs_plugins.resin import ResinCheckError, compile_program, load_rules, parse_program
from tracs_plugins.resin.checker import analyse
from tracs_plugins.resin.reference import brute_force_probability
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules"
PAPER = ["pedestrians", "cyclists", "motorcyclists", "buses", "lanes", "vehicles", "safety_distances"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs(), point_values())
def test_random_stratified_programs_match_brute_force(text: str, values: dict) -> None:
    compiled = compile_program(text)
    needed = {k: values[k] for k in compiled.required_atoms}
    assert compiled.probability(needed) == pytest.approx(brute_force_probability(text, values), abs=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs(), point_values(), point_values(), point_values())
def test_batched_equals_pointwise(text: str, v1: dict, v2: dict, v3: dict) -> None:
    compiled = compile_program(text)
    keys = list(compiled.required_atoms)
    batch = {}
    for k in keys:
        if isinstance(v1[k], Normal):
            batch[k] = Normal(np.array([v[k].mean for v in (v1, v2, v3)]), np.array([v[k].std for v in (v1, v2, v3)]))
        else:
            batch[k] = np.array([v[k] for v in (v1, v2, v3)])
    got = compiled.evaluate(batch)
    want = [brute_force_probability(text, v) for v in (v1, v2, v3)]
    np.testing.assert_allclose(got, want, atol=1e-9)


def _random_point(compiled_sources: dict[str, SourceKind], rng: random.Random, fractional_context: bool = True
                  ) -> dict:
    values: dict = {}
    for key, kind in compiled_sources.items():
        if kind is SourceKind.DENSITY:
            values[key] = Normal(rng.choice([2.0, 3.0, 5.0, rng.uniform(0, 10)]),
                                 rng.choice([0.0, rng.uniform(0.1, 3.0)]))
        elif kind is SourceKind.NUMBER:
            values[key] = rng.choice([0.0, 0.4, 5.0, 25.0, 50.0, rng.uniform(-10, 60)])
        elif key.startswith("is_"):
            values[key] = rng.choice([0.0, 1.0, rng.random()] if fractional_context else [0.0, 1.0])
        else:
            values[key] = rng.choice([0.0, 1.0, rng.random()])
    return values


@pytest.mark.parametrize("name", PAPER + ["all"])
def test_paper_programs_match_brute_force(name: str) -> None:
    path = RULES / f"{name}.resin"
    text = path.read_text()
    compiled = load_rules(path)
    all_sources = {k: b.kind for k, b in analyse(parse_program(text)).sources.items()}
    rng = random.Random(name)
    # The conjunction has 2^10 boolean worlds times the distance intervals: keep its sample
    # small, and mostly with exact agent classes (as in real use), some fractional.
    for i in range(40 if name != "all" else 10):
        values = _random_point(all_sources, rng, fractional_context=name != "all" or i < 2)
        needed = {k: values[k] for k in compiled.required_atoms}
        assert compiled.probability(needed) == pytest.approx(brute_force_probability(text, values), abs=1e-9)


def test_conjunction_of_files_equals_all_resin() -> None:
    combined = load_rules([RULES / f"{n}.resin" for n in PAPER])
    single = load_rules(RULES / "all.resin")
    assert set(combined.required_atoms) == set(single.required_atoms)
    rng = random.Random(7)
    for _ in range(30):
        values = _random_point(single.required_atoms, rng)
        assert combined.probability(values) == pytest.approx(single.probability(values), abs=1e-12)


def test_thresholds_on_one_source_stay_consistent() -> None:
    prog = compile_program("""
        d <- source("/d", Density).
        impossible if d < 5 and d > 10.
        below if d < 5.
        above if d >= 5.
        either if below.
        either if above.
        both if below and above.
        impossible -> target("/i"). either -> target("/e"). both -> target("/b"). below -> target("/l").
    """)
    for mean, std in [(4.0, 1.0), (5.0, 0.0), (12.0, 3.0), (7.0, 2.5)]:
        v = {"d": Normal(mean, std)}
        assert prog.probability(v, "impossible") == 0.0
        assert prog.probability(v, "either") == pytest.approx(1.0, abs=1e-15)
        assert prog.probability(v, "both") == 0.0
    from math import erfc, sqrt
    assert prog.probability({"d": Normal(6.0, 2.0)}, "below") == pytest.approx(0.5 * erfc(-(5 - 6) / 2 / sqrt(2)))


def test_strict_and_inclusive_comparisons() -> None:
    prog = compile_program("""
        x <- source("/x", Number). d <- source("/d", Density).
        lt if x < 5. le if x <= 5. dlt if d < 5. dle if d <= 5.
        lt -> target("/lt"). le -> target("/le"). dlt -> target("/dlt"). dle -> target("/dle").
    """)
    assert prog.probability({"x": 5.0}, "lt") == 0.0
    assert prog.probability({"x": 5.0}, "le") == 1.0
    # a continuous Density puts no mass on the threshold: < and <= agree
    assert prog.probability({"d": Normal(5.0, 1.0)}, "dlt") == pytest.approx(0.5)
    assert prog.probability({"d": Normal(5.0, 1.0)}, "dle") == pytest.approx(0.5)
    # std 0 is a point mass and behaves like Number
    assert prog.probability({"d": Normal(5.0, 0.0)}, "dlt") == 0.0
    assert prog.probability({"d": Normal(5.0, 0.0)}, "dle") == 1.0


def test_positive_recursion_reaches_least_fixpoint() -> None:
    text = """
        a <- source("/a", Probability). b <- source("/b", Probability). c <- source("/c", Probability).
        p if q and a.
        q if p and b.
        p if c.
        q if not c and a.
        goal if q.
        goal -> target("/g").
    """
    values = {"a": 0.3, "b": 0.6, "c": 0.45}
    assert compile_program(text).probability(values) == pytest.approx(brute_force_probability(text, values), abs=1e-12)


def test_first_order_rules_ground_like_their_expansion() -> None:
    first_order = compile_program("""
        special(bike_lane). special(bus_lane).
        on_special if special(X) and over(X).
        near(X) if special(X) and distance(X) < 2.
        landscape if not on_special and not near(bike_lane).
    """)
    ground = compile_program("""
        on_special if over(bike_lane).
        on_special if over(bus_lane).
        landscape if not on_special and not distance(bike_lane) < 2.
    """)
    assert set(first_order.required_atoms) == set(ground.required_atoms)
    values = {"over(bike_lane)": 0.2, "over(bus_lane)": 0.7, "distance(bike_lane)": Normal(2.5, 1.0)}
    assert first_order.probability(values) == pytest.approx(ground.probability(values), abs=1e-12)


def test_probabilistic_clause_instances_are_independent() -> None:
    prog = compile_program("""
        a <- source("/a", Probability).
        hit <- P(0.5) if a.
        hit <- P(0.5) if a.
        hit -> target("/hit").
    """)
    # two independent ground clauses: 1 - (1 - 0.5)^2 given a
    assert prog.probability({"a": 1.0}) == pytest.approx(0.75)
    assert prog.probability({"a": 0.4}) == pytest.approx(0.4 * 0.75)


def test_circuit_equals_diagram_weighted_count() -> None:
    """The arithmetic tape (Abel form, complements, conjunct products) computes the diagram's count."""
    from math import erfc, sqrt

    prog = load_rules(RULES / "all.resin")
    diagram = prog.diagram
    rng = random.Random(11)
    for _ in range(20):
        values = _random_point(prog.required_atoms, rng)
        for key, v in values.items():  # std > 0: interval weights from the CDF
            if isinstance(v, Normal):
                values[key] = Normal(v.mean, max(v.std, 0.2))
        weights = []
        for var in diagram.variables:
            if var.key not in values and var.role != "clause":
                weights.append([0.5] * var.arity)  # simplified away: does not matter
            elif var.role == "interval":
                v = values[var.key]
                cum = [0.5 * erfc(-(t - v.mean) / v.std / sqrt(2)) if isinstance(v, Normal)
                       else float(v <= t if inclusive else v < t) for t, inclusive in var.cuts]
                cum = [0.0] + cum + [1.0]
                weights.append([cum[i + 1] - cum[i] for i in range(len(cum) - 1)])
            else:
                p = values[var.key] if var.key in values else var.probability
                weights.append([1.0 - p, p])
        want = diagram.mdd.probability(diagram.roots["landscape"], weights)
        assert prog.probability(values) == pytest.approx(want, abs=1e-12)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(language_programs(), language_values())
def test_language_programs_match_brute_force(text: str, values: dict) -> None:
    """Variables over declared sources, ==/!=, categorical, atom-vs-atom, the four densities.

    ``sel(z).`` binds X to a constant no source declares: a rule that reaches ``flag(z)`` etc.
    through it is refused (an atom nothing defines), never silently false."""
    try:
        compiled = compile_program(text)
    except ResinCheckError as exc:
        assert "sel(z)." in text, text
        assert {d.code for d in exc.diagnostics} == {"undefined-atom"}, exc
        assert all("(z)'" in d.message for d in exc.diagnostics), exc
        return
    needed = {k: values[k] for k in compiled.required_atoms}
    assert compiled.probability(needed) == pytest.approx(brute_force_probability(text, values), abs=1e-9), text
