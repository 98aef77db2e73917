"""``tracs report build`` on generated runs: every figure and its data, checked by an independent route.

The expected values come straight from the runs' ``results.parquet`` (pandas / scipy /
statsmodels called here), never from the report's own helpers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from tracs_plugins.pipeline.results import ScenarioResults


def _frame(out: Path) -> pd.DataFrame:
    r = ScenarioResults.read_parquet(out / "results.parquet")
    return pd.DataFrame({"scenario_id": r["scenario_id"].astype(str), "agent_class": r["agent_class"].astype(str),
                         "base": r["base_bMinADE1"], "tracs": r["tracs_bMinADE1"], "gate": r["gate"]})


def _runs(report_runs) -> dict[str, pd.DataFrame]:
    return {"ToyA": _frame(report_runs.out_a), "ToyB": _frame(report_runs.out_b)}


def test_every_figure_is_written_with_its_data(report_runs) -> None:
    import matplotlib.image as mpimg

    report = report_runs.report
    keys = [f["key"] for f in report.figures]
    assert keys[0] == "fig3_tail_risk" and "fig5_class_kde" in keys and "class_intervals" in keys
    intervals = pd.read_csv(report.out / "class_intervals.csv")  # per run and group: change inside its interval
    assert set(intervals["run"]) == {"ToyA", "ToyB"} and {"overall", "balanced"} <= set(intervals["group"])
    assert ((intervals["low"] <= intervals["change_pct"] + 1e-9) & (intervals["change_pct"] <= intervals["high"] + 1e-9)).all()
    assert sum(k.startswith("fig4_case_") for k in keys) == 4  # the same 2 scenarios for each of the 2 runs
    assert {"fig6_ToyA", "fig7_ToyA"} <= set(keys)
    assert report.notes == ["Figs. 6-7 (ToyB): no trust fit folder known; pass --trust DIR"]
    for fig in report.figures:
        png, data = Path(fig["png"]), Path(fig["csv"])
        assert png.parent == data.parent == report.out
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        h, w = mpimg.imread(png).shape[:2]
        assert h > 100 and w > 100, fig["key"]
        assert len(pd.read_csv(data)) > 0, fig["key"]
        assert fig["title"] and fig["caption"]


def test_fig3_is_statsmodels_lowess_of_the_relative_change(report_runs) -> None:
    from scipy.stats import rankdata
    from statsmodels.nonparametric.smoothers_lowess import lowess

    out = report_runs.report.out
    curve = pd.read_csv(out / "fig3_tail_risk.csv")
    points = pd.read_csv(out / "fig3_tail_risk_points.csv", dtype={"scenario_id": str})
    for name, df in _runs(report_runs).items():
        change = 100.0 * (df["tracs"] - df["base"]) / df["base"]
        percentile = 100.0 * (rankdata(df["base"]) - 0.5) / len(df)
        p = points[points["backbone"] == name].set_index("scenario_id").loc[df["scenario_id"]]
        np.testing.assert_allclose(p["change_pct"], change, rtol=1e-12)
        np.testing.assert_allclose(p["percentile"], percentile, rtol=1e-12)
        c = curve[curve["backbone"] == name]
        frac = float(c["frac"].iloc[0])
        expected = lowess(change.to_numpy(), percentile, frac=frac, it=0, delta=0.0, xvals=c["percentile"].to_numpy())
        np.testing.assert_allclose(c["mean"], expected, rtol=1e-9, atol=1e-9)
        assert c["gate_share"].iloc[0] == pytest.approx(float((df["gate"] > 0).mean()))
        band = c.dropna(subset=["band_lo", "band_hi"])
        assert len(band) > 0.5 * len(c) and (band["band_lo"] <= band["band_hi"] + 1e-12).all()
    assert set(curve["backbone"]) == {"ToyA", "ToyB"}


def test_fig5_kde_inputs_are_the_gated_scenarios_relative_changes(report_runs) -> None:
    from scipy.stats import gaussian_kde

    out = report_runs.report.out
    inputs = pd.read_csv(out / "fig5_class_kde_inputs.csv", dtype={"scenario_id": str})
    density = pd.read_csv(out / "fig5_class_kde.csv")
    summary = pd.read_csv(out / "fig5_class_kde_summary.csv")
    runs = _runs(report_runs)
    assert (runs["ToyB"]["gate"] == 0).any(), "the trust-gated run should abstain somewhere"
    for name, df in runs.items():
        gated = df[df["gate"] > 0]
        for cls, g in gated.groupby("agent_class"):
            expected = np.sort((100.0 * (g["tracs"] - g["base"]) / g["base"]).to_numpy())
            got = inputs[(inputs["backbone"] == name) & (inputs["agent_class"] == cls)]
            np.testing.assert_allclose(np.sort(got["change_pct"].to_numpy()), expected, rtol=1e-12)
            s = summary[(summary["backbone"] == name) & (summary["agent_class"] == cls)].iloc[0]
            assert int(s["n"]) == len(g)
            d = density[(density["backbone"] == name) & (density["agent_class"] == cls)]
            if len(expected) >= 2 and np.ptp(expected) > 0:
                np.testing.assert_allclose(d["density"], gaussian_kde(expected)(d["x"].to_numpy()), rtol=1e-9)
                masses = s[["improved_mass", "regressed_mass", "unchanged_mass"]].to_numpy(dtype=float)
                assert masses.min() >= -1e-12 and masses.sum() == pytest.approx(1.0)
            else:
                assert d.empty
        assert set(inputs.loc[inputs["backbone"] == name, "scenario_id"]) == set(gated["scenario_id"])


def test_fig4_case_studies_recompute_the_runs_scores(report_runs) -> None:
    out = report_runs.report.out
    a = _frame(report_runs.out_a)
    worst = a.sort_values(["base", "scenario_id"], ascending=[False, True])["scenario_id"].head(2).tolist()
    keys = [f["key"] for f in report_runs.report.figures if f["key"].startswith("fig4")]
    # the first run's worst scenarios, drawn for every run, ordered by scenario then run (side by side)
    assert keys == [f"fig4_case_{s}_{name}" for s in worst for name in ("ToyA", "ToyB")]
    for name, folder in (("ToyA", report_runs.out_a), ("ToyB", report_runs.out_b)):
        r = ScenarioResults.read_parquet(folder / "results.parquet")
        for sid in worst:
            i = int(np.flatnonzero(r["scenario_id"].astype(str) == sid)[0])
            modes = pd.read_csv(out / f"fig4_case_{sid}_{name}.csv")
            np.testing.assert_allclose(modes["p_base"], r["p_base"][i], rtol=1e-12)
            np.testing.assert_allclose(modes["p_fused"], r["p_fused"][i], rtol=1e-12)
            # per-state compliance recomputed from the scene + stored candidates reproduces the run's eq. 3 scores
            np.testing.assert_allclose(modes["p_symbolic_recomputed"], r["p_symbolic"][i], atol=1e-9)
            np.testing.assert_allclose(modes["min_compliance"], r["min_point_probability"][i], atol=1e-9)
            components = [c for c in modes.columns if c.startswith("min_compliance[")]
            assert len(components) == 7  # the seven programs all.resin is made of
            for _, row in modes.iterrows():
                failed = {c[len("min_compliance["):-1] for c in components if row[c] < 0.5}
                listed = set(str(row["failed_components"]).split(";")) - {"", "nan"}
                assert failed == listed
            offline = pd.read_csv(out / f"fig4_case_{sid}_{name}_states.csv")
            states = offline[offline["mode"] == 1]
            assert states["compliance"].min() == pytest.approx(modes["min_compliance"][0], abs=1e-9)
            if name == "ToyA":  # candidates read back from submission.parquet equal the callback's in-memory ones
                inline = pd.read_csv(report_runs.out_a / "report" / f"fig4_case_{sid}_states.csv")
                np.testing.assert_allclose(offline[["x", "y"]], inline[["x", "y"]], atol=1e-4)
    # the two backbones' candidates are the same toy paths, their probabilities differ
    sid = worst[0]
    pa = pd.read_csv(out / f"fig4_case_{sid}_ToyA.csv")["p_base"].to_numpy()
    pb = pd.read_csv(out / f"fig4_case_{sid}_ToyB.csv")["p_base"].to_numpy()
    assert np.abs(pa - pb).max() > 1e-3


def test_fig4_case_studies_explain_each_candidates_score(report_runs) -> None:
    """The case study's explanation (tracs rules explain's) describes the very per-state P(C) of the figure."""
    out = report_runs.report.out
    figures = [f for f in report_runs.report.figures if f["key"].startswith("fig4")]
    assert figures
    for fig in figures:
        stem = fig["key"]
        states = pd.read_csv(out / f"{stem}_states.csv")
        explain = pd.read_csv(out / f"{stem}_explain.csv")
        k = int(states["mode"].max())
        assert sorted(set(explain["mode"])) == list(range(1, k + 1)) and len(fig["explain"]) == k
        for mode, rows in explain.groupby("mode"):
            p = states.loc[states["mode"] == mode, "compliance"].to_numpy()
            assert rows["step"].tolist() == (np.argsort(p, kind="stable")[:2] + 1).tolist()
            np.testing.assert_allclose(rows["p"], np.sort(p)[:2], atol=1e-12)
        assert all(line.startswith(f"τ{m}: ") for m, line in zip(range(1, k + 1), fig["explain"], strict=True))
        html = (out / "index.html").read_text(encoding="utf-8")
        assert "least compliant at step" in html


def test_table1_has_every_run_and_their_means(report_runs) -> None:
    table = pd.read_csv(report_runs.report.out / "table1.csv")
    assert list(dict.fromkeys(table["backbone"])) == ["ToyA", "ToyB"]
    for name, df in _runs(report_runs).items():
        row = table[(table["backbone"] == name) & (table["mode"] == "Overall")].iloc[0]
        assert row["bMinADE1_base"] == pytest.approx(df["base"].mean(), rel=1e-9)
        assert row["bMinADE1_tracs"] == pytest.approx(df["tracs"].mean(), rel=1e-9)
    # every table says its metric convention (both runs: the callback's default, AV2's)
    assert set(table["metric_convention"]) == {"av2"}
    assert "Metric convention: av2, AV2" in (report_runs.report.out / "index.html").read_text()
    assert "Metric convention: `av2`" in (report_runs.out_a / "table1.md").read_text()
    gates = pd.read_csv(report_runs.report.out / "gate_rates.csv")
    b = gates[(gates["backbone"] == "ToyB") & (gates["group"] == "overall")].iloc[0]
    assert b["gate_share"] == pytest.approx(float((_runs(report_runs)["ToyB"]["gate"] > 0).mean()))


def test_figs_6_7_data_are_the_trust_runs_files(report_runs) -> None:
    out, trust = report_runs.report.out, report_runs.trust_dir
    summary = json.loads((trust / "summary.json").read_text())
    log = pd.read_csv(trust / "logs" / "fit" / "metrics.csv")
    curves = pd.read_csv(out / "fig6_learning_curves_ToyA.csv")
    val = log.dropna(subset=["val_loss"]).groupby("epoch")["val_loss"].last()
    np.testing.assert_allclose(curves.set_index("epoch")["val_loss"].loc[val.index], val, rtol=1e-12)
    assert (curves["best_epoch"] == summary["best_epoch"]).all()
    sweep = pd.read_csv(out / "fig7_threshold_sweep_ToyA.csv")
    pd.testing.assert_frame_equal(sweep.drop(columns="selected_theta"), pd.read_csv(trust / "sweep_test.csv"))
    assert (sweep["selected_theta"] == summary["theta"]).all()


def test_callback_report_is_built_and_logged(report_runs) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folder = report_runs.out_a / "report"
    assert (folder / "index.html").is_file() and (folder / "fig3_tail_risk.png").is_file()
    expected = {"fig3_tail_risk", "fig5_class_kde"} | {p.stem for p in folder.glob("fig4_case_*.png")}
    images = report_runs.recorder.images
    assert {f"tracs_report/{k}" for k in expected} <= set(images)
    assert all(Path(p[0]).is_file() for k, p in images.items() if k.startswith("tracs_report/"))
    events = EventAccumulator(str(report_runs.tensorboard_dir), size_guidance={"images": 0})
    events.Reload()
    assert {f"tracs_report/{k}" for k in expected} <= set(events.Tags()["images"])


def test_cli_build_and_its_errors(report_runs, tmp_path: Path, capsys) -> None:
    from tracs_plugins.reports.cli import main

    sid = _frame(report_runs.out_a)["scenario_id"].iloc[0]
    out = tmp_path / "rep"
    trust = str(report_runs.trust_dir)
    rc = main(["build", f"A={report_runs.out_a}", "--compare", f"B={report_runs.out_b}", "-o", str(out),
               "--trust", trust, f"B={trust}", "--data-root", str(report_runs.data_root),
               "--scenarios", sid, "--bootstrap", "5"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'index.html'}" in printed and "note:" not in printed
    for name in ("A", "B"):  # one plain --data-root serves both runs; --trust per run
        assert (out / f"fig4_case_{sid}_{name}.png").is_file() and (out / f"fig7_threshold_sweep_{name}.png").is_file()
    assert list(dict.fromkeys(pd.read_csv(out / "table1.csv")["backbone"])) == ["A", "B"]
    assert main(["build", str(tmp_path / "nothing"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no results.parquet" in err
    assert main(["build", str(report_runs.out_a), "--compare", str(report_runs.out_a), "-o", str(out)]) == 2
    assert "distinct backbone names" in capsys.readouterr().err
    assert main(["build", f"A={report_runs.out_a}", "-o", str(out), "--trust", f"Z={trust}"]) == 2
    assert "no run is named 'Z'" in capsys.readouterr().err
    assert main(["build", f"A={report_runs.out_a}", "-o", str(out), "--trust", trust, trust]) == 2
    assert "2 plain folders for 1 runs" in capsys.readouterr().err
    assert main(["build", f"A={report_runs.out_a}", "-o", str(out), "--data-root", str(tmp_path / "none")]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_a_run_whose_gate_never_fires(report_runs, tmp_path: Path) -> None:
    """Base == +TraCS everywhere: Fig. 3 is flat zero, Fig. 5 has no panel data for it, nothing breaks."""
    from tracs_plugins.reports.build import build_report
    from tracs_plugins.reports.run_data import load_run

    r = ScenarioResults.read_parquet(report_runs.out_b / "results.parquet")
    cols = dict(r.columns)
    cols["gate"] = np.zeros(len(r))
    cols["p_fused"] = cols["p_base"]
    for m in r.metric_names:
        cols[f"tracs_{m}"] = cols[f"base_{m}"]
    folder = tmp_path / "never"
    folder.mkdir()
    ScenarioResults(cols).write_parquet(folder / "results.parquet")
    report = build_report([load_run(f"Never={folder}")], tmp_path / "rep", n_cases=0, n_boot=5)
    curve = pd.read_csv(report.out / "fig3_tail_risk.csv")
    assert np.allclose(curve["mean"], 0.0) and (curve["gate_share"] == 0).all()
    assert pd.read_csv(report.out / "fig5_class_kde_inputs.csv").empty
    assert any("no trust fit" in n for n in report.notes)
    assert (report.out / "index.html").is_file() and (report.out / "fig5_class_kde.png").stat().st_size > 0


def test_fig4_recomputes_with_the_runs_settings_and_other_agents(report_runs) -> None:
    """Fig. 4 recomputes with what the run recorded (StaR Map settings, eps, agent selection) and,
    where the backbone predicted them, its other agents: the same as scoring that forecast directly."""
    from dataclasses import asdict

    from tracs_plugins.contracts import Forecast, OtherAgentsForecast
    from tracs_plugins.other_agents import AgentSelection
    from tracs_plugins.reports.case_study import compute_case
    from tracs_plugins.reports.run_data import load_forecasts
    from tracs_plugins.scene import load_scene
    from tracs_plugins.scorer import TraCSScorer
    from tracs_plugins.starmap import StarMapConfig

    run = report_runs.runs[0]
    info = run.info
    assert info["starmap"] == asdict(StarMapConfig(dt=info["starmap"]["dt"])) and info["other_agents"] is False
    assert info["agent_selection"] is None and info["eps"] == pytest.approx(1e-6)
    sid = str(run.results["scenario_id"][0])
    traj = load_forecasts(run, [sid])[sid]
    # one predicted vehicle driving 1.5 m beside candidate 4 (the toy's speed factor 1: it moves), one far away
    beside = torch.from_numpy(traj[3] + np.array([0.0, 1.5]))
    positions = torch.stack([beside, beside + 500.0])[None].double()
    others = OtherAgentsForecast(positions, torch.ones(1, 2, dtype=torch.bool), torch.zeros(1, 2, dtype=torch.long))
    case = compute_case(run, sid, traj, other_agents=others)
    p = np.asarray(run.results["p_base"][0], dtype=np.float64)
    forecast = Forecast([sid], ["x"], torch.tensor([-1]), torch.from_numpy(traj)[None], torch.from_numpy(p / p.sum())[None],
                        torch.zeros(1, 1), torch.zeros(1, 1), other_agents=others)
    scene = load_scene(run.scenario_dir(sid), int(info.get("num_history_steps") or 50))
    direct = TraCSScorer(info["rules"], starmap=info["starmap"]).score([scene], forecast)
    np.testing.assert_allclose(case.states["compliance"], direct.point_probability[0].reshape(-1), atol=1e-12)
    without = compute_case(run, sid, traj)
    assert np.abs(without.states["compliance"].to_numpy() - case.states["compliance"].to_numpy()).max() > 1e-3
    assert without.max_score_difference < 1e-9  # the run itself had no other agents: its own scores come back
    # a recorded agent selection is applied (the authors' filter drops the far agent; the StaR Map's
    # per-agent draws follow the agents kept, so the numbers are those of the filtered forecast)
    run.info = {**info, "agent_selection": asdict(AgentSelection())}
    try:
        filtered = compute_case(run, sid, traj, other_agents=others)
    finally:
        run.info = info
    selected = TraCSScorer(info["rules"], starmap=info["starmap"], agent_selection=AgentSelection()).score(
        [scene], forecast)
    np.testing.assert_allclose(filtered.states["compliance"], selected.point_probability[0].reshape(-1), atol=1e-12)
    assert filtered.states["compliance"].max() > 0 and filtered.states["compliance"].to_numpy()[
        (filtered.states["mode"] == 4).to_numpy()].min() < 1e-3  # the kept agent still violates the distance
