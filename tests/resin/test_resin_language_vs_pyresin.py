"""The issue-23 language features against pyresin 0.2.0 (``import resin``) on the same random inputs.

Only what pyresin 0.2.0 runs: ``<`` / ``>`` thresholds (no ``<=``, ``==``, atom-vs-atom or
string arguments: docs/resin.md lists those differences), variables over declared
sources, categorical sources, the four densities, ``is_<class>.`` facts, integer
arguments. Inputs avoid exact ties (pyresin's Number ``<`` holds at equality).
pyresin's Normal CDF is accurate to ~1e-9, so agreement is asserted to 1e-6.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from tracs_plugins.resin import ResinCheckError, compile_program
from tracs_plugins.sources import Exponential, LogNormal, Normal, Uniform

resin = pytest.importorskip("resin")

N = 64


def _pyresin(text: str, writes: dict, n: int = N) -> dict[str, np.ndarray]:
    """Compile ``text`` in pyresin, write every source, return {topic: values}."""
    engine = resin.Resin.compile(text, value_size=n)
    for channel, value in writes.items():
        if channel.startswith("categorical:"):
            engine.make_categorical_writer(channel.split(":", 1)[1]).write(np.concatenate(value).tolist())
        elif isinstance(value, tuple):
            engine.make_writer(channel).write(value[0], [np.asarray(x, float).tolist() for x in value[1]])
        else:
            engine.make_writer(channel).write(np.asarray(value, float).tolist())
    time.sleep(0.05)  # writes reach the circuit asynchronously
    return {k: np.asarray(v) for k, v in engine.get_reactive_circuit().full_update().items()}


RNG = np.random.default_rng(23)


def test_variables_over_declared_density_sources() -> None:
    text = '''distance(hospital) <- source("/map/distance/hospital", Density).
distance(airport) <- source("/map/distance/airport", Density).
over(park) <- source("/map/over/park", Probability).
critical(hospital).
critical(airport).
near(X) if critical(X) and distance(X) < 20.
near_any if near(X).
calm if over(park) and not near_any.
calm if near(X) and distance(X) > 10.
calm -> target("/calm").
'''
    mh, ma = RNG.uniform(0, 40, N), RNG.uniform(0, 40, N)
    sh, sa = RNG.uniform(0.5, 10, N), RNG.uniform(0.5, 10, N)
    park = RNG.uniform(0, 1, N)
    theirs = _pyresin(text, {"/map/distance/hospital": ("normal", [mh, sh]),
                             "/map/distance/airport": ("normal", [ma, sa]), "/map/over/park": park})["/calm"]
    ours = compile_program(text).evaluate({"distance(hospital)": Normal(mh, sh), "distance(airport)": Normal(ma, sa),
                                           "over(park)": park})
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_variables_over_declared_number_sources_noisy_or() -> None:
    text = '''flight_hours(w1) <- source("/metrics/hours/w1", Number).
flight_hours(w2) <- source("/metrics/hours/w2", Number).
flight_hours(w3) <- source("/metrics/hours/w3", Number).
wing(w1). wing(w2). wing(w3).
checkup(W) <- P(0.7) if flight_hours(W) > 100 and wing(W).
any_checkup if checkup(W).
any_checkup -> target("/checkup").
'''
    hours = {f"w{i}": RNG.uniform(50, 150, N) + 0.5 for i in (1, 2, 3)}
    feeds = {f"/metrics/hours/{w}": h for w, h in hours.items()}
    theirs = _pyresin(text, feeds)["/checkup"]
    ours = compile_program(text).evaluate({f"flight_hours({w})": h for w, h in hours.items()})
    np.testing.assert_allclose(ours, theirs, atol=1e-6)
    # A fourth wing without its source line: pyresin makes flight_hours(w4) false silently (the same
    # numbers), we refuse it at the literal that reaches it (one of the two refusals kept on purpose).
    undeclared = text.replace("wing(w3).", "wing(w3). wing(w4).")
    np.testing.assert_allclose(_pyresin(undeclared, feeds)["/checkup"], theirs, atol=1e-12)
    with pytest.raises(ResinCheckError) as info:
        compile_program(undeclared)
    assert [d.code for d in info.value.diagnostics] == ["undefined-atom"]
    assert "flight_hours(w4)" in info.value.diagnostics[0].message and info.value.diagnostics[0].line == 5


def test_categorical_source() -> None:
    text = '''{sunny, rainy, foggy} <- source("/weather", Categorical).
speed <- source("/sensors/speed", Number).
ok if sunny.
ok if rainy and speed < 30.
ok if foggy and speed < 10.
ok if sunny and rainy.
ok -> target("/ok").
'''
    w = RNG.dirichlet([1, 1, 1], N).T
    speed = RNG.uniform(0, 50, N) + 0.25
    theirs = _pyresin(text, {"categorical:/weather": list(w), "/sensors/speed": speed})["/ok"]
    ours = compile_program(text).evaluate({"sunny": w[0], "rainy": w[1], "foggy": w[2], "speed": speed})
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


@pytest.mark.parametrize("family", ["lognormal", "exponential", "uniform"])
def test_densities(family: str) -> None:
    text = '''d <- source("/d", Density).
mid if d > 2 and d < 6.
out if d > 9.
either if mid.
either if out.
either -> target("/either").
'''
    if family == "lognormal":
        params = [RNG.uniform(-0.5, 2.5, N), RNG.uniform(0.05, 1.5, N)]
        value = LogNormal(*params)
    elif family == "exponential":
        params = [RNG.uniform(0.05, 2.0, N)]
        value = Exponential(*params)
    else:
        low = RNG.uniform(-2, 8, N)
        params = [low, low + RNG.uniform(0.1, 10, N)]
        value = Uniform(*params)
    theirs = _pyresin(text, {"/d": (family, params)})["/either"]
    ours = compile_program(text).evaluate({"d": value})
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_context_fact_and_integer_arguments() -> None:
    text = '''is_pedestrian.
lane(3) <- source("/lane/3", Probability).
lane(4) <- source("/lane/4", Probability).
speed <- source("/sensors/speed", Number).
in_lane if lane(L).
slow if speed < 5.
ok if is_pedestrian and slow and not is_bus.
ok if is_cyclist.
ok if in_lane and not is_vehicle.
ok -> target("/ok").
'''
    l3, l4, speed = RNG.uniform(0, 1, N), RNG.uniform(0, 1, N), RNG.uniform(0, 10, N) + 0.125
    theirs = _pyresin(text, {"/lane/3": l3, "/lane/4": l4, "/sensors/speed": speed})["/ok"]
    ours = compile_program(text).evaluate({"lane(3)": l3, "lane(4)": l4, "speed": speed})
    np.testing.assert_allclose(ours, theirs, atol=1e-6)
