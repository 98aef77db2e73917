"""Intervals over draws: the paired, class-stratified bootstrap inside a draw and the t interval across draws."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.reports.draws import combine_draws, draw_changes, draws_table, plot_draws


def _results(seed: int, effect: dict[str, float], n: int = 40) -> ScenarioResults:
    rng = np.random.default_rng(seed)
    classes = np.repeat(list(effect), n)
    base = rng.gamma(2.0, 1.0, size=len(classes))
    tracs = base * (1 + np.array([effect[c] for c in classes])) + rng.normal(0, 0.05, size=len(classes))
    k = 6
    cols = {"scenario_id": np.array([f"s{i}" for i in range(len(classes))], dtype=object),
            "track_id": np.array(["f"] * len(classes), dtype=object), "agent_class": classes.astype(object),
            "p_base": np.full((len(classes), k), 1 / k), "p_symbolic": np.full((len(classes), k), 1 / k),
            "p_fused": np.full((len(classes), k), 1 / k), "min_point_probability": np.ones((len(classes), k)),
            "trust": np.zeros(len(classes)), "gate": np.ones(len(classes)),
            "base_bMinADE1": base, "tracs_bMinADE1": tracs}
    return ScenarioResults(cols)


def test_point_changes_are_table1s_and_intervals_contain_them() -> None:
    effect = {"vehicle": -0.10, "bus": 0.05, "cyclist": 0.0}
    res = _results(0, effect)
    out = draw_changes(res, ["bMinADE1"], n_boot=500, seed=1)["bMinADE1"]
    names = np.asarray(res["agent_class"]).astype(str)
    b, t = res["base_bMinADE1"], res["tracs_bMinADE1"]
    for c in effect:
        m = names == c
        assert out[c]["change_pct"] == pytest.approx(100 * (t[m].mean() - b[m].mean()) / b[m].mean())
        assert out[c]["low"] <= out[c]["change_pct"] <= out[c]["high"] and out[c]["n"] == 40
    assert out["overall"]["change_pct"] == pytest.approx(100 * (t.mean() - b.mean()) / b.mean())
    bal_b = np.mean([b[names == c].mean() for c in effect])
    bal_t = np.mean([t[names == c].mean() for c in effect])
    assert out["balanced"]["change_pct"] == pytest.approx(100 * (bal_t - bal_b) / bal_b)
    assert out["vehicle"]["high"] < 0 < out["bus"]["low"]  # a 10% effect on 40 scenarios is resolved
    assert "pedestrian" not in out  # a class without scenarios has no row


def test_paired_bootstrap_is_tighter_than_resampling_the_arms_apart() -> None:
    """Base and +TraCS are resampled together: the interval is the paired difference's, not two means'."""
    res = _results(3, {"vehicle": -0.02}, n=200)
    out = draw_changes(res, ["bMinADE1"], n_boot=1000, seed=0)["bMinADE1"]["vehicle"]
    b, t = res["base_bMinADE1"], res["tracs_bMinADE1"]
    rng = np.random.default_rng(0)
    unpaired = [100 * (t[rng.integers(0, 200, 200)].mean() - b[rng.integers(0, 200, 200)].mean()) / b.mean()
                for _ in range(1000)]
    assert out["high"] - out["low"] < 0.5 * (np.quantile(unpaired, 0.975) - np.quantile(unpaired, 0.025))


def test_across_draws_is_the_student_t_interval_of_the_draws_changes(tmp_path: Path) -> None:
    per_draw = [draw_changes(_results(s, {"vehicle": -0.05, "bus": 0.02}), ["bMinADE1"], n_boot=200, seed=s)
                for s in range(4)]
    combined = combine_draws(per_draw)["bMinADE1"]
    for g in ("overall", "balanced", "vehicle", "bus"):
        values = np.array([d["bMinADE1"][g]["change_pct"] for d in per_draw])
        half = stats.t.ppf(0.975, 3) * values.std(ddof=1) / math.sqrt(4)
        assert combined[g]["mean"] == pytest.approx(values.mean())
        assert combined[g]["low"] == pytest.approx(values.mean() - half)
        assert combined[g]["n_draws"] == 4 and len(combined[g]["per_draw"]) == 4
    one = combine_draws(per_draw[:1])["bMinADE1"]["vehicle"]
    assert math.isnan(one["low"]) and one["n_draws"] == 1
    table = draws_table(combine_draws(per_draw), ["bMinADE1"])
    assert "over 4 draws" in table and "| vehicle |" in table and "↳ per draw" in table
    assert plot_draws(combine_draws(per_draw), "bMinADE1", tmp_path / "d.png").stat().st_size > 1000
