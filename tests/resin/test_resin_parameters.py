"""Clause weights as evaluation inputs: ``evaluate(..., parameters=)``, names, text rewrite."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from resin_strategies import point_values, programs

from tracs_plugins.resin import ResinError, ResinEvaluationError, compile_program, parse_program
from tracs_plugins.resin.parameters import clause_parameters, rewrite_probabilities
from tracs_plugins.resin.reference import brute_force_probability
from tracs_plugins.sources import Normal

TEXT = '''
a <- source("/a", Probability).
b <- source("/b", Probability).
h <- P(0.3) if a.
h <- P(0.6) if b and distance(crossing) < 4.
g <- P(0.2) if over(X) and special(X).
special(crossing). special(bike_lane).
landscape if h and not is_bus.
landscape if g.
landscape -> target("/l").
'''

# P(landscape) for the inputs of _inputs(), computed by main at 4905e22 (before clause
# weights could be inputs): the written-weights path must reproduce them bit for bit.
GOLDEN = ['0x1.0f6e94b28ef19p-1', '0x1.858904c5a734bp-3', '0x1.38273b153034cp-2', '0x1.b5dcdc394542ap-3',
          '0x1.2c3bb2c07f0f8p-2', '0x1.0cd3d0887ab2dp-1']


def _inputs(prog) -> dict:
    rng = np.random.default_rng(23)
    n = 6
    src = {k: rng.random(n) for k in sorted(prog.required_atoms)}
    src["distance(crossing)"] = Normal(rng.random(n) * 8, rng.random(n) + 0.1)
    src["is_bus"] = np.array([0, 1, 0, 1, 0.5, 0.0])
    return src


def test_names_follow_pyresin_parameter_groups() -> None:
    prog = compile_program(TEXT)
    assert prog.parameters == {"h#0": 0.3, "h#1": 0.6, "g#0": 0.2}
    import resin  # pyresin: the same keys from get_parameter_groups()

    text = TEXT.replace("not is_bus", "not c").replace('a <- source("/a", Probability).',
                                                       'a <- source("/a", Probability).\nc <- source("/c", Probability).')
    text = text.replace('over(X) and special(X)', 'a and b')
    ref = resin.Resin.compile(text, semiring="ProbGradient")
    assert set(ref.get_parameter_groups()) == set(compile_program(text).parameters)


def test_written_weights_are_bitwise_unchanged() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    assert [float(x).hex() for x in prog.evaluate(src)] == GOLDEN
    torch_src = {k: Normal(torch.tensor(v.mean), torch.tensor(v.std)) if isinstance(v, Normal) else torch.tensor(v)
                 for k, v in src.items()}
    assert [float(x).hex() for x in prog.evaluate(torch_src)] == GOLDEN
    # and the default circuit still folds the weights as constants (no parameter inputs)
    tape = prog._evaluator.plan("landscape", (-1,))
    assert not any("#" in key for key in tape.inputs)


def test_parameters_default_to_the_written_weights() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    np.testing.assert_allclose(prog.evaluate(src, parameters={}), prog.evaluate(src), rtol=0, atol=1e-15)


def test_parameters_equal_the_rewritten_program() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    new = {"h#0": 0.85, "g#0": 0.05}
    got = prog.evaluate(src, parameters=new)
    rewritten = rewrite_probabilities(parse_program(TEXT), new)
    assert "P(0.85) if a." in rewritten and "P(0.05) if over(X)" in rewritten and "P(0.6)" in rewritten
    np.testing.assert_allclose(got, compile_program(rewritten).evaluate(src), rtol=0, atol=1e-14)


def test_array_parameters_broadcast_per_point() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    weights = np.linspace(0, 1, 6)
    got = prog.evaluate(src, parameters={"h#1": weights})
    for i, w in enumerate(weights):
        one = {k: Normal(v.mean[i], v.std[i]) if isinstance(v, Normal) else v[i] for k, v in src.items()}
        assert got[i] == pytest.approx(float(prog.evaluate(one, parameters={"h#1": float(w)})), abs=1e-15)


def test_gradients_match_finite_differences() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    names = list(prog.parameters)
    w = torch.tensor([0.4, 0.7, 0.1], dtype=torch.float64, requires_grad=True)
    torch_src = {k: Normal(torch.tensor(v.mean), torch.tensor(v.std)) if isinstance(v, Normal) else torch.tensor(v)
                 for k, v in src.items()}
    p = prog.evaluate(torch_src, parameters=dict(zip(names, w, strict=True)))
    p.sum().backward()
    eps = 1e-6
    for i, name in enumerate(names):
        base = dict(zip(names, w.detach().tolist(), strict=True))
        hi, lo = dict(base), dict(base)
        hi[name] += eps
        lo[name] -= eps
        fd = (prog.evaluate(src, parameters=hi).sum() - prog.evaluate(src, parameters=lo).sum()) / (2 * eps)
        assert float(w.grad[i]) == pytest.approx(fd, abs=1e-7)


def test_bad_parameters_are_named() -> None:
    prog = compile_program(TEXT)
    src = _inputs(prog)
    with pytest.raises(ResinEvaluationError, match="unknown clause parameter.*nope#0"):
        prog.evaluate(src, parameters={"nope#0": 0.5})
    with pytest.raises(ResinEvaluationError, match="invalid values for atom 'h#0'"):
        prog.evaluate(src, parameters={"h#0": 1.5})
    with pytest.raises(ResinError, match="unknown clause parameter"):
        rewrite_probabilities(parse_program(TEXT), {"x#3": 0.1})


def test_rewrite_keeps_every_other_character() -> None:
    text = "# weights\na <- source(\"/a\", Probability).\nh <- P( 0.5 )  # half\n   if a.\nh -> target(\"/h\").\n"
    out = rewrite_probabilities(parse_program(text), {"h#0": 0.1234})
    assert out == text.replace("0.5", "0.1234")


@settings(max_examples=60, deadline=None)
@given(programs(), point_values())
def test_parametric_matches_the_oracle_on_random_programs(text: str, values: dict) -> None:
    program = parse_program(text)
    params = clause_parameters(program)
    new = {name: (0.37 + 0.21 * i) % 1.0 for i, name in enumerate(params)}
    got = compile_program(program).evaluate(values, parameters=new)
    expected = brute_force_probability(rewrite_probabilities(program, new), values)
    assert float(np.asarray(got)) == pytest.approx(expected, abs=1e-9)
