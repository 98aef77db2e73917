"""The run's own pictures and the colour rule: titles, legends, grey for an unchanged bar."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.reports import run_plots
from tracs_plugins.reports.style import BETTER, UNCHANGED, WORSE, change_colour, relative_change_pct


def test_colour_rule() -> None:
    assert [change_colour(x) for x in (-1.0, -0.049, 0.0, 0.049, 0.05, float("nan"), -0.05)] == [
        BETTER, UNCHANGED, UNCHANGED, UNCHANGED, WORSE, UNCHANGED, BETTER]
    np.testing.assert_allclose(relative_change_pct(np.array([2.0, 0.0]), np.array([1.0, 1.0])), [-50.0, np.nan])


def _results(delta: np.ndarray) -> ScenarioResults:
    n = len(delta)
    base = np.linspace(1.0, 3.0, n)
    return ScenarioResults({"scenario_id": np.array([f"s{i}" for i in range(n)], dtype=object),
                            "agent_class": np.array(["vehicle"] * n, dtype=object), "gate": np.ones(n),
                            "base_bMinADE1": base, "tracs_bMinADE1": base + delta})


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> list:
    figs: list = []

    def keep(fig, path, dpi=150):  # noqa: ANN001, ANN202
        figs.append(fig)
        return Path(path)

    monkeypatch.setattr(run_plots, "save_png", keep)
    return figs


def test_tail_risk_bars_follow_the_rule_and_have_title_and_legend(captured: list, tmp_path: Path) -> None:
    # 10 bins of 2 scenarios each: bins 0-3 unchanged (Δ = 0), 4-6 better, 7-9 worse
    delta = np.repeat([0.0] * 4 + [-0.5] * 3 + [0.5] * 3, 2)
    run_plots.plot_tail_risk(_results(delta), tmp_path / "t.png", bins=10)
    ax = captured[0].axes[0]
    bars = [p for p in ax.patches if p.get_width() > 1.0]
    assert [b.get_facecolor() for b in bars] == [to_rgba(c) for c in [UNCHANGED] * 4 + [BETTER] * 3 + [WORSE] * 3]
    assert ax.get_title() and ax.get_legend() is not None and "[m]" in ax.get_ylabel()
    assert {t.get_text().split(" ")[0] for t in ax.get_legend().get_texts()} == {"better", "worse", "unchanged"}


def test_delta_by_class_has_title_legend_and_grey_for_unchanged(captured: list, tmp_path: Path) -> None:
    delta = np.array([0.0, 0.0, -0.4, 0.3, 1e-7, -0.2])
    run_plots.plot_delta_by_class(_results(delta), tmp_path / "d.png")
    fig = captured[0]
    assert fig._suptitle is not None and fig._suptitle.get_text()
    assert len(fig.legends) == 1
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[0].startswith("better") and labels[1].startswith("unchanged") and labels[2].startswith("worse")
    # the stacked histogram's middle layer (grey) holds the three unchanged scenarios (|change| < 0.05 %)
    grey = [p for p in fig.axes[0].patches if p.get_facecolor()[:3] == to_rgba(UNCHANGED)[:3]]
    assert sum(p.get_height() for p in grey) == 3
