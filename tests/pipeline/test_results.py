"""Per-scenario results: parquet round trip, de-duplication, aggregation against brute force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.jobs.run_outputs import write_run_outputs
from tracs_plugins.pipeline.results import ScenarioResults, write_submission
from tracs_plugins.pipeline.run_result import RESULT_FILE, RunResult
from tracs_plugins.vocabulary import AGENT_CLASSES


def _rows(n: int, seed: int = 0, classes: tuple[str, ...] = AGENT_CLASSES, k: int = 6) -> ScenarioResults:
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(k), size=n)
    cols = {
        "scenario_id": np.array([f"s{i:04d}" for i in range(n)], dtype=object),
        "track_id": np.array([f"t{i}" for i in range(n)], dtype=object),
        "agent_class": np.array([classes[i % len(classes)] for i in range(n)], dtype=object),
        "p_base": p,
        "p_symbolic": rng.dirichlet(np.ones(k), size=n),
        "p_fused": rng.dirichlet(np.ones(k), size=n),
        "trust": rng.uniform(size=n),
        "gate": (rng.uniform(size=n) > 0.5).astype(np.float64),
        "base_bMinADE1": rng.uniform(0.5, 5.0, size=n),
        "tracs_bMinADE1": rng.uniform(0.5, 5.0, size=n),
        "base_minADE6": rng.uniform(0.5, 2.0, size=n),
        "tracs_minADE6": rng.uniform(0.5, 2.0, size=n),
    }
    return ScenarioResults(cols)


def test_parquet_round_trip(tmp_path: Path) -> None:
    rows = _rows(17)
    rows.write_parquet(tmp_path / "r.parquet")
    back = ScenarioResults.read_parquet(tmp_path / "r.parquet")
    assert list(back.columns) == list(rows.columns)
    for name, col in rows.columns.items():
        if col.dtype == object:
            assert back[name].tolist() == col.tolist()
        else:
            np.testing.assert_array_equal(back[name], col)
    assert back["p_base"].shape == (17, 6)
    import pandas as pd

    df = pd.read_parquet(tmp_path / "r.parquet")  # a plain pandas user can read it too
    assert len(df) == 17 and "tracs_bMinADE1" in df.columns


def test_unreadable_parquet_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(ValueError, match="bad.parquet"):
        ScenarioResults.read_parquet(bad)


def test_concat_rejects_parts_with_other_columns() -> None:
    a = _rows(3)
    b = ScenarioResults({k: v for k, v in _rows(3).columns.items() if not k.startswith("tracs_")})
    with pytest.raises(ValueError, match="columns"):
        ScenarioResults.concat([a, b])


def _brute_force(rows: ScenarioResults, metric: str, arm: str) -> dict[str, float]:
    values = rows[f"{arm}_{metric}"]
    out = {"overall": float(np.mean(values))}
    means = []
    for c in AGENT_CLASSES:
        sel = [v for v, cls in zip(values, rows["agent_class"], strict=True) if cls == c]
        if sel:
            out[c] = sum(sel) / len(sel)
            means.append(out[c])
    out["balanced"] = sum(means) / len(means)
    return out


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=40),
    seed=st.integers(min_value=0, max_value=10_000),
    num_classes=st.integers(min_value=1, max_value=5),
    dup=st.integers(min_value=0, max_value=7),
)
def test_aggregate_equals_brute_force_and_ignores_padding(n: int, seed: int, num_classes: int, dup: int) -> None:
    rows = _rows(n, seed, AGENT_CLASSES[:num_classes])
    # DistributedSampler-style padding: the first `dup` rows repeated, on another "rank"
    rng = np.random.default_rng(seed + 1)
    padded = ScenarioResults.concat([rows.take(rng.permutation(n)), rows.take(np.arange(min(dup, n)))])
    metrics = RunResult.from_rows(padded.deduplicated(), "toy").flat()
    assert metrics["count/overall"] == n
    for arm in ("base", "tracs"):
        expected = _brute_force(rows, "bMinADE1", arm)
        for group, value in expected.items():
            assert math.isclose(metrics[f"{arm}/bMinADE1/{group}"], value, rel_tol=1e-12), (arm, group)
    for c in AGENT_CLASSES[num_classes:]:
        assert math.isnan(metrics[f"base/bMinADE1/{c}"]) and metrics[f"count/{c}"] == 0
    base, tracs = metrics["base/bMinADE1/overall"], metrics["tracs/bMinADE1/overall"]
    assert math.isclose(metrics["delta_pct/bMinADE1/overall"], 100 * (tracs - base) / base, rel_tol=1e-12)
    assert metrics["gate_rate/overall"] == pytest.approx(float((rows["gate"] > 0).mean()))


def test_run_outputs_write_the_result_and_its_csv(tmp_path: Path) -> None:
    rows = _rows(10)
    result = RunResult.from_rows(rows, "toy", convention="av2", theta=0.4, split="test")
    written = write_run_outputs(tmp_path, rows, result, {"split": "test"}, plots=False)
    assert RunResult.read(tmp_path / RESULT_FILE) == result
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert lines[0] == "backbone,arm,metric,group,value"
    assert any(line.startswith("toy,base,bMinADE1,overall,") for line in lines)
    assert any(line.startswith("toy,,count,overall,10") for line in lines)
    assert "table1" in written and (tmp_path / "table1.md").read_text().count("toy") == 1
    assert not (tmp_path / "metrics.json").exists()  # one result file, not two


def test_run_outputs_without_ground_truth(tmp_path: Path) -> None:
    """A test split without futures still gets its rows and info, and no table or plots."""
    rows = ScenarioResults({k: v for k, v in _rows(4).columns.items() if not k.endswith(("ADE1", "ADE6"))})
    written = write_run_outputs(tmp_path, rows, None, {"split": "test"})
    assert written["plots"] == [] and "table1" not in written and "result" not in written
    assert (tmp_path / "results.parquet").is_file() and not (tmp_path / RESULT_FILE).exists()


def test_submission_round_trip(tmp_path: Path) -> None:
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    rng = np.random.default_rng(0)
    traj = rng.normal(size=(3, 6, 60, 2)).astype(np.float32)
    probs = rng.dirichlet(np.ones(6), size=3).astype(np.float32)
    path = write_submission(tmp_path / "sub.parquet", ["a", "b", "c"], ["1", "2", "3"], traj, probs)
    sub = ChallengeSubmission.from_parquet(path)
    assert sorted(sub.predictions) == ["a", "b", "c"]
    p, tracks = sub.predictions["b"]
    assert list(tracks) == ["2"]
    np.testing.assert_allclose(np.sort(p), np.sort(probs[1] / probs[1].sum()), atol=1e-6)
