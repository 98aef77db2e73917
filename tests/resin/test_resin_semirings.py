"""Max-product (MPE) and critical atoms against the brute-force world table, and against pyresin."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from resin_strategies import point_values, programs

from tracs_plugins.resin import ResinEvaluationError, compile_program
from tracs_plugins.resin.reference import brute_force_probability
from tracs_plugins.resin.reference_semirings import world_table
from tracs_plugins.resin.semirings import critical_atoms, describe_value, evaluate_semiring, most_probable
from tracs_plugins.sources import Normal


def _batch(points: list[dict], keys) -> dict:
    out = {}
    for k in keys:
        if isinstance(points[0][k], Normal):
            out[k] = Normal(np.array([float(p[k].mean) for p in points]), np.array([float(p[k].std) for p in points]))
        else:
            out[k] = np.array([float(p[k]) for p in points])
    return out


def _table(text: str, values: dict):
    try:
        return world_table(text, values, max_worlds=3000)
    except ValueError:
        return None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(programs(), point_values(), point_values())
def test_mpe_matches_brute_force(text: str, v1: dict, v2: dict) -> None:
    compiled = compile_program(text)
    tables = [_table(text, v) for v in (v1, v2)]
    assume(all(t is not None for t in tables))
    batch = _batch([v1, v2], v1)
    order = [var.key for var in compiled.diagram.variables]
    for value in (True, False):
        got = most_probable(compiled, batch, value=value)
        keys = [var.key for var in got.variables]
        for i, table in enumerate(tables):
            assert set(keys) == table.support()
            p, assignment, ambiguous = table.most_probable(value, order)
            assert got.probability[i] == pytest.approx(p, rel=1e-9, abs=1e-12)
            if assignment is None:
                assert (got.assignment[:, i] == -1).all()
            elif not ambiguous:
                assert dict(zip(keys, got.assignment[:, i].tolist(), strict=True)) == assignment
                if keys:  # the weakest fact of the explanation (pyresin's CriticalExplanation tag and w)
                    w = [table.weights[table.names.index(k)][assignment[k]] for k in keys]
                    assert got.weakest_probability[i] == pytest.approx(min(w), abs=1e-12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(programs(), point_values(), point_values())
def test_critical_atoms_match_brute_force(text: str, v1: dict, v2: dict) -> None:
    compiled = compile_program(text)
    tables = [_table(text, v) for v in (v1, v2)]
    assume(all(t is not None for t in tables))
    batch = _batch([v1, v2], v1)
    got = critical_atoms(compiled, batch, include_context=True)
    for i, table in enumerate(tables):
        p = table.probability()
        assert got.probability[i] == pytest.approx(p, abs=1e-9)
        assert {var.key for var in got.variables} == table.support()
        for k, var in enumerate(got.variables):
            for v in range(var.arity):
                want = table.probability({var.key: v})
                assert got.conditional[k, v, i] == pytest.approx(want, abs=1e-9)
                assert got.value_probability[k, v, i] == pytest.approx(table.weights[table.names.index(var.key)][v],
                                                                       abs=1e-12)
                if abs(p - 0.5) > 1e-9 and abs(want - 0.5) > 1e-9:
                    assert bool(got.flips[k, v, i]) == ((want >= 0.5) != (p >= 0.5))
            assert np.isnan(got.conditional[k, var.arity:, i]).all()


def test_the_world_table_agrees_with_the_probability_oracle() -> None:
    text = """
    a <- source("/a", Probability).
    d <- source("/d", Density).
    t if a and d < 5.
    t <- P(0.3) if not a and d >= 2.
    t -> target("/t")."""
    values = {"a": 0.4, "d": Normal(3.0, 2.0)}
    assert world_table(text, values).probability() == pytest.approx(brute_force_probability(text, values), abs=1e-12)


OR_PROGRAM = """
a <- source("/a", Probability).
b <- source("/b", Probability).
t if a.
t if b.
t -> target("/t").
"""


def test_dont_cares_are_maximised_and_outside_atoms_left_out() -> None:
    # t = a: b is a don't-care on every path and not in the support
    program = compile_program(OR_PROGRAM.replace("t if b.", "u if b.\nt if a and b.\nt if a and not b."))
    m = most_probable(program, {"a": np.array([0.9]), "b": np.array([0.6])})
    assert [v.key for v in m.variables] == ["a"]
    assert m.probability[0] == pytest.approx(0.9)
    # t = a or b: a skipped on the path "a true" is maximised (b true, 0.6), not summed out
    program = compile_program(OR_PROGRAM)
    m = most_probable(program, {"a": np.array([0.9]), "b": np.array([0.6])})
    assert m.probability[0] == pytest.approx(0.54)
    assert sorted(m.describe(program, 0)) == ["a", "b"]
    f = most_probable(program, {"a": np.array([0.9]), "b": np.array([0.6])}, value=False)
    assert f.probability[0] == pytest.approx(0.04)
    assert sorted(f.describe(program, 0)) == ["not a", "not b"]


def test_tie_rule_lowest_value_first_in_diagram_order() -> None:
    program = compile_program(OR_PROGRAM)
    m = most_probable(program, {"a": np.array([0.5]), "b": np.array([0.5])})
    order = [v.key for v in m.variables]
    # three worlds of 0.25 make t true; the least in diagram order sets the first variable false
    assert m.probability[0] == pytest.approx(0.25)
    assert dict(zip(order, m.assignment[:, 0].tolist(), strict=True)) == {order[0]: 0, order[1]: 1}


def test_impossible_value_has_no_assignment() -> None:
    program = compile_program("""
    s <- source("/s", Number).
    t if s < 5.
    t -> target("/t").""")
    m = most_probable(program, {"s": np.array([3.0, 7.0])})
    assert m.probability.tolist() == [1.0, 0.0]
    assert m.assignment[:, 1].tolist() == [-1]
    assert m.describe(program, 0) == ["s < 5"]


def test_intervals_clauses_and_criticals_are_described() -> None:
    program = compile_program("""
    d <- source("/d", Density).
    t if d < 5.
    t if d > 10.
    t <- P(0.3) if d <= 7.
    t -> target("/t").""")
    values = {"d": Normal(np.array([7.0]), np.array([2.0]))}
    m = most_probable(program, values)
    assert m.describe(program, 0) == ["d < 5", "P(0.3) clause for t (line 5) did not fire"]
    d = m.variables[0]
    assert [describe_value(program, d, v) for v in range(d.arity)] == ["d < 5", "d in [5, 7]", "d in (7, 10]",
                                                                      "d > 10"]
    c = critical_atoms(program, values)
    assert not c.verdict[0]
    facts = {fact: after for fact, after, _ in c.describe(program, 0)}
    assert facts["d < 5"] == pytest.approx(1.0)
    # fired: t holds wherever d <= 7 or d > 10
    assert facts["P(0.3) clause for t (line 5) fired"] == pytest.approx(0.5 + 0.5 * math.erfc(1.5 / math.sqrt(2)))


def test_shapes_batches_and_errors() -> None:
    program = compile_program(OR_PROGRAM)
    rng = np.random.default_rng(0)
    a, b = rng.random((3, 40)), rng.random((3, 40))
    m = most_probable(program, {"a": a, "b": b})
    assert m.probability.shape == (3, 40) and m.assignment.shape == (2, 3, 40)
    np.testing.assert_allclose(m.probability, np.maximum.reduce([a * b, a * (1 - b), (1 - a) * b]))
    c = evaluate_semiring(program, {"a": a, "b": b}, "critical")
    np.testing.assert_allclose(c.probability, program.evaluate({"a": a, "b": b}))
    with pytest.raises(ResinEvaluationError, match="missing"):
        most_probable(program, {"a": a})
    with pytest.raises(ResinEvaluationError, match="unknown semiring"):
        evaluate_semiring(program, {"a": a, "b": b}, "fuzzy")


def test_paper_conjunction_batched_over_many_points() -> None:
    from tracs_plugins.resin import load_rules

    program = load_rules("all")
    rng = np.random.default_rng(1)
    n = 20_000
    values = {}
    for key, kind in program.required_atoms.items():
        if kind.value == "Density":
            values[key] = Normal(rng.uniform(0, 20, n), rng.uniform(0.1, 3, n))
        elif kind.value == "Number":
            values[key] = rng.uniform(-5, 60, n)
        elif key.startswith("is_"):
            values[key] = np.zeros(n)
        else:
            values[key] = rng.random(n)
    values["is_vehicle"] = np.ones(n)
    t0 = time.perf_counter()
    m = most_probable(program, values, value=False)
    c = critical_atoms(program, values)
    elapsed = time.perf_counter() - t0
    p = program.evaluate(values)
    np.testing.assert_allclose(c.probability, p, atol=1e-12)
    assert (m.probability <= 1 - p + 1e-12).all()  # one world of the violation is at most P(violation)
    assert elapsed < 60


# ---------------------------------------------------------------- pyresin
def _pyresin(code: str, values: dict, semiring: str) -> np.ndarray:
    resin = pytest.importorskip("resin")
    first = next(iter(values.values()))
    n = len(first.mean if isinstance(first, Normal) else first)
    engine = resin.Resin.compile(code, value_size=n, semiring=semiring)
    for topic, v in values.items():
        if isinstance(v, Normal):
            engine.make_writer(topic).write("normal", [list(v.mean), list(v.std)])
        else:
            engine.make_writer(topic).write(list(v))
    time.sleep(0.2)  # pyresin's writers deliver asynchronously
    return np.asarray(next(iter(engine.get_reactive_circuit().full_update().values())))


PYRESIN_PROGRAMS = [
    OR_PROGRAM,
    OR_PROGRAM.replace("t if b.", "t if a and not b.\nu if b.\nt if not a and b."),
    """
a <- source("/a", Probability).
b <- source("/b", Probability).
c <- source("/c", Probability).
t if a and b.
s if not t and c.
s if a and not c.
s -> target("/s").
""",
]


@pytest.mark.parametrize("code", PYRESIN_PROGRAMS)
def test_max_product_and_weakest_fact_agree_with_pyresin(code: str) -> None:
    """Where every source of the program is in the target's support, pyresin's MaxProduct is our MPE of
    the target true, and its CriticalExplanation's (v, w) our (probability, weakest_probability)."""
    rng = np.random.default_rng(2)
    n = 64
    topics = {k: f"/{k}" for k in ("a", "b", "c") if f'"/{k}"' in code}
    data = {k: rng.uniform(0.02, 0.98, n) for k in topics}
    program = compile_program(code)
    ours = most_probable(program, data)
    assert {v.key for v in ours.variables} == set(topics)
    theirs = _pyresin(code, {topics[k]: v for k, v in data.items()}, "MaxProduct")
    np.testing.assert_allclose(ours.probability, theirs, atol=1e-7)
    crit = _pyresin(code, {topics[k]: v for k, v in data.items()}, "CriticalExplanation").reshape(4, n)
    np.testing.assert_allclose(program.evaluate(data), crit[0], atol=1e-7)
    np.testing.assert_allclose(ours.probability, crit[1], atol=1e-7)
    np.testing.assert_allclose(ours.weakest_probability, crit[3], atol=1e-7)


def test_max_product_on_a_density_agrees_with_pyresin() -> None:
    """Intervals of one Density: the MPE is the most probable interval where the target holds."""
    code = """
d <- source("/d", Density).
a <- source("/a", Probability).
t if d < 5 and a.
t if d > 10.
t -> target("/t").
"""
    rng = np.random.default_rng(3)
    n = 64
    d = Normal(rng.uniform(0, 15, n), rng.uniform(0.5, 4, n))
    a = rng.uniform(0.02, 0.98, n)
    program = compile_program(code)
    ours = most_probable(program, {"d": d, "a": a})
    theirs = _pyresin(code, {"/d": d, "/a": a}, "MaxProduct")
    np.testing.assert_allclose(ours.probability, theirs, atol=1e-6)


def test_pyresin_maximises_atoms_outside_the_support_we_leave_them_out() -> None:
    """The documented difference: pyresin's MaxProduct also maximises sources the target does not depend on."""
    code = OR_PROGRAM.replace("t if b.", "u if b.")  # t = a; b only feeds u
    a, b = np.array([0.9, 0.3, 0.7]), np.array([0.6, 0.2, 0.5])
    ours = most_probable(compile_program(code), {"a": a, "b": b})
    assert [v.key for v in ours.variables] == ["a"]
    np.testing.assert_allclose(ours.probability, a)  # t true needs a
    theirs = _pyresin(code, {"/a": a, "/b": b}, "MaxProduct")
    np.testing.assert_allclose(theirs, ours.probability * np.maximum(b, 1 - b), atol=1e-7)


def test_torch_inputs_give_the_numpy_answers() -> None:
    torch = pytest.importorskip("torch")
    program = compile_program(OR_PROGRAM)
    a, b = np.array([0.9, 0.3]), np.array([0.6, 0.8])
    m_np = most_probable(program, {"a": a, "b": b}, value=False)
    m_t = most_probable(program, {"a": torch.tensor(a, requires_grad=True), "b": torch.tensor(b)}, value=False)
    np.testing.assert_array_equal(m_np.probability, m_t.probability)
    np.testing.assert_array_equal(m_np.assignment, m_t.assignment)
