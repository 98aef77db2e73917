"""The typed run result: built from rows and from group means alike, its file, its one change definition."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.metrics.change import balanced_mean, relative_change_pct
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RESULT_SCHEMA, ResultError, RunResult
from tracs_plugins.vocabulary import AGENT_CLASSES


def _rows(n: int, seed: int, classes: tuple[str, ...]) -> ScenarioResults:
    rng = np.random.default_rng(seed)
    return ScenarioResults({
        "scenario_id": np.array([f"s{i}" for i in range(n)], dtype=object),
        "track_id": np.array(["t"] * n, dtype=object),
        "agent_class": np.array([classes[i % len(classes)] for i in range(n)], dtype=object),
        "gate": (rng.uniform(size=n) > 0.3).astype(np.float64),
        "base_bMinADE1": rng.uniform(0.5, 5.0, size=n),
        "tracs_bMinADE1": rng.uniform(0.5, 5.0, size=n),
    })


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 30), seed=st.integers(0, 1000), num_classes=st.integers(1, 5))
def test_rows_and_group_means_give_the_same_result(n: int, seed: int, num_classes: int) -> None:
    """The callback's path (rows) and the trust evaluation's path (group means) agree, balanced included."""
    rows = _rows(n, seed, AGENT_CLASSES[:num_classes])
    from_rows = RunResult.from_rows(rows, "m")
    names = rows["agent_class"]
    means = []
    for arm in ("base", "tracs"):
        v = rows[f"{arm}_bMinADE1"]
        arm_means = {"bMinADE1/overall": float(v.mean())}
        arm_means |= {f"bMinADE1/{c}": float(v[names == c].mean()) for c in AGENT_CLASSES if (names == c).any()}
        means.append(arm_means)  # no balanced key: the result fills it in
    from_means = RunResult.from_group_means(*means, "m")
    for arm in ("base", "tracs"):
        for group in from_rows.groups:
            a, b = from_rows.value(arm, "bMinADE1", group), from_means.value(arm, "bMinADE1", group)
            assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-12), (arm, group)
    present = [from_rows.value("base", "bMinADE1", c) for c in AGENT_CLASSES if from_rows.count(c) > 0]
    assert math.isclose(from_rows.value("base", "bMinADE1", "balanced"), sum(present) / len(present), rel_tol=1e-12)
    base, tracs = from_rows.value("base", "bMinADE1", "overall"), from_rows.value("tracs", "bMinADE1", "overall")
    assert math.isclose(from_rows.change_pct("bMinADE1", "overall"), 100 * (tracs - base) / base, rel_tol=1e-12)
    assert from_rows.gate_rate["overall"] == pytest.approx(float((rows["gate"] > 0).mean()))


def test_file_round_trip_keeps_nan_and_context(tmp_path: Path) -> None:
    result = RunResult.from_rows(_rows(7, 0, ("bus", "vehicle")), "QCNet", convention="paper", theta=0.3, w=None,
                                 split="test", scoring={"rules": ["all.resin"], "rules_digest": "abc"})
    path = result.write(tmp_path / "result.json")
    data = json.loads(path.read_text())
    assert data["schema"] == RESULT_SCHEMA and data["values"]["base"]["bMinADE1"]["cyclist"] is None
    back = RunResult.read(path)
    assert math.isnan(back.value("base", "bMinADE1", "cyclist"))
    assert back.flat().keys() == result.flat().keys()
    assert (back.convention, back.theta, back.split, back.scoring["rules_digest"]) == ("paper", 0.3, "test", "abc")


def test_foreign_or_broken_files_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "metrics.json").write_text(json.dumps({"base/bMinADE1/overall": 1.0}))
    with pytest.raises(ResultError, match=r"metrics\.json.*schema"):
        RunResult.read(tmp_path / "metrics.json")
    (tmp_path / "half.json").write_text(json.dumps({"schema": RESULT_SCHEMA, "backbone": "x"}))
    with pytest.raises(ResultError, match=r"half\.json.*malformed"):
        RunResult.read(tmp_path / "half.json")


def test_arms_must_hold_the_same_metrics() -> None:
    with pytest.raises(ResultError, match="different metrics"):
        RunResult.from_group_means({"a/overall": 1.0, "b/overall": 2.0}, {"a/overall": 1.0}, "x").__class__(
            "x", {"base": {"a": {}}, "tracs": {"b": {}}})


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6) | st.just(math.nan), min_size=0, max_size=6))
def test_balanced_mean_is_the_mean_of_finite_values(values: list[float]) -> None:
    finite = [v for v in values if math.isfinite(v)]
    got = balanced_mean(values)
    assert (math.isnan(got) and not finite) or math.isclose(got, sum(finite) / len(finite), rel_tol=1e-9, abs_tol=1e-9)


def test_balanced_mean_of_arrays_is_element_wise() -> None:
    got = balanced_mean([np.array([1.0, np.nan]), np.array([3.0, np.nan])])
    assert got[0] == 2.0 and math.isnan(got[1])


@settings(max_examples=50, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_relative_change_scalar_and_array_agree(base: float, tracs: float) -> None:
    scalar = relative_change_pct(base, tracs)
    array = relative_change_pct(np.array([base]), np.array([tracs]))[0]
    if base == 0:
        assert math.isnan(scalar) and math.isnan(array)
    else:
        assert scalar == array and math.isclose(scalar, 100 * (tracs - base) / base, rel_tol=1e-12, abs_tol=1e-12)
