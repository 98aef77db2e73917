"""Table 1 writer: the paper's own numbers reproduce the paper's LaTeX rows and colours."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracs_plugins.reports.cli import main as report_main
from tracs_plugins.reports.table1 import Table1Error, load_results, table1_frame, write_table1

DATA = Path(__file__).parent / "data"
METRICS = ("bMinADE6", "bMinADE1", "bMinFDE1")
ROW = re.compile(r"^\s*&\s*(\w+)\s*&(.*)\\\\\s*$")
CELL = re.compile(r"([\d.]+)\s*&\s*([\d.]+)\\(dgood|dbad|dflat)\{([\d.]+)\}")


def paper_rows() -> tuple[dict[str, dict[str, float]], list[tuple[str, str, list[tuple[str, str]]]]]:
    """Parse the paper's Table 1: flat metrics per backbone and the expected (macro, change) cells."""
    flat: dict[str, dict[str, float]] = {}
    expected = []
    backbone = ""
    for line in (DATA / "paper_table1_rows.tex").read_text().splitlines():
        if m := re.search(r"\\multirow\{6\}\{\*\}\{(\w+)\}", line):
            backbone = m.group(1)
            flat[backbone] = {"count/overall": 100.0}
            continue
        if not (m := ROW.match(line)):
            continue
        mode, rest = m.group(1), m.group(2)
        cells = CELL.findall(rest)
        assert len(cells) == 3, line
        for metric, (base, tracs, _, _) in zip(METRICS, cells, strict=True):
            flat[backbone][f"base/{metric}/{mode.lower()}"] = float(base)
            flat[backbone][f"tracs/{metric}/{mode.lower()}"] = float(tracs)
        expected.append((backbone, mode, [(macro, change) for *_, macro, change in cells]))
    return flat, expected


def test_paper_numbers_give_paper_colours_and_changes(tmp_path: Path) -> None:
    flat, expected = paper_rows()
    assert len(expected) == 18
    paths = write_table1(flat, tmp_path, balanced=False)
    tex = paths["latex"].read_text()
    got = {}
    for line in tex.splitlines():
        if m := ROW.match(
            line.replace(r"\multirow{6}{*}{DeMo}", "")
            .replace(r"\multirow{6}{*}{Polaris}", "")
            .replace(r"\multirow{6}{*}{QCNet}", "")
        ):
            got.setdefault(m.group(1), []).append([(mac, ch) for *_, mac, ch in CELL.findall(m.group(2))])
    mismatches = []
    for i, (backbone, mode, cells) in enumerate(expected):
        mine = got[mode][i // 6]
        for metric, want, have in zip(METRICS, cells, mine, strict=True):
            if want != have:
                mismatches.append((backbone, mode, metric, want, have))
    assert not mismatches, mismatches  # all 54 cells: same macro (colour) and same magnitude
    assert r"\multirow{6}{*}{DeMo}" in tex and tex.count(r"\midrule") == 3


def test_balanced_row_is_mean_over_present_classes(tmp_path: Path) -> None:
    flat, _ = paper_rows()
    demo = {k: v for k, v in flat["DeMo"].items() if "/bus" not in k}  # no buses in this run
    df = table1_frame({"DeMo": demo})
    classes = ["cyclist", "motorcyclist", "pedestrian", "vehicle"]
    balanced = df[df["mode"] == "Balanced"].iloc[0]
    assert balanced["bMinADE1_base"] == pytest.approx(np.mean([demo[f"base/bMinADE1/{c}"] for c in classes]))
    bus = df[df["mode"] == "Bus"].iloc[0]
    assert math.isnan(bus["bMinADE1_base"]) and bus["bMinADE1_status"] == ""
    md = write_table1({"DeMo": demo}, tmp_path)["markdown"].read_text()
    assert "| Bus | – | – |" in md.replace("  ", " ")


def test_balanced_bminade1_deltas_quoted_in_the_paper() -> None:
    # Section 4.2 quotes -0.020 (DeMo) and -0.015 (QCNet); the mean over the five classes of
    # Table 1 gives exactly these. (Polaris: the text says -0.014, Table 1's classes give -0.010.)
    df = table1_frame(paper_rows()[0])
    balanced = df[df["mode"] == "Balanced"].set_index("backbone")["bMinADE1_delta"]
    assert round(balanced["DeMo"], 3) == -0.020 and round(balanced["QCNet"], 3) == -0.015
    assert round(balanced["Polaris"], 3) == -0.010


def test_every_input_form_gives_the_same_table(tmp_path: Path) -> None:
    flat, _ = paper_rows()
    ref = table1_frame(flat)
    # callback metrics.json per backbone + a suite JSON naming them by relative path
    for name, metrics in flat.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps({**metrics, "delta_pct/x/overall": 1.0}))
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"backbones": {n: f"{n}/metrics.json" for n in flat}}))
    pd.testing.assert_frame_equal(table1_frame(suite), ref)
    # NAME=PATH strings
    pd.testing.assert_frame_equal(table1_frame([f"{n}={tmp_path / n / 'metrics.json'}" for n in flat]), ref)
    # a long CSV with a backbone column, and parquet
    long = load_results(flat)
    long.to_csv(tmp_path / "long.csv", index=False)
    long.to_parquet(tmp_path / "long.parquet")
    pd.testing.assert_frame_equal(table1_frame(tmp_path / "long.csv"), ref)
    pd.testing.assert_frame_equal(table1_frame(tmp_path / "long.parquet"), ref)


def test_per_scenario_results_parquet(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    n = 50
    classes = rng.choice(["vehicle", "pedestrian", "bus"], n)
    df = pd.DataFrame(
        {
            "scenario_id": [f"s{i}" for i in range(n)],
            "agent_class": classes,
            "base_bMinADE1": rng.uniform(1, 3, n),
            "tracs_bMinADE1": rng.uniform(1, 3, n),
        }
    )
    df.to_parquet(tmp_path / "results.parquet")
    out = table1_frame(f"QCNet={tmp_path / 'results.parquet'}", metrics=("bMinADE1",))
    ped = out[out["mode"] == "Pedestrian"].iloc[0]
    assert ped["bMinADE1_tracs"] == pytest.approx(df.loc[classes == "pedestrian", "tracs_bMinADE1"].mean())
    assert ped["n"] == (classes == "pedestrian").sum() and out["backbone"].iloc[0] == "QCNet"
    means = [df.loc[classes == c, "base_bMinADE1"].mean() for c in ("vehicle", "pedestrian", "bus")]
    assert out[out["mode"] == "Balanced"].iloc[0]["bMinADE1_base"] == pytest.approx(np.mean(means))


def test_colour_rule_threshold() -> None:
    flat = {
        "base/bMinADE1/overall": 2.0,
        "tracs/bMinADE1/overall": 2.0 * (1 - 0.000499),
        "base/bMinFDE1/overall": 2.0,
        "tracs/bMinFDE1/overall": 2.0 * (1 + 0.00051),
        "base/bMinADE6/overall": 2.0,
        "tracs/bMinADE6/overall": 2.0 * (1 - 0.0006),
    }
    row = table1_frame({"m": flat}).iloc[0]
    assert (row["bMinADE1_status"], row["bMinFDE1_status"], row["bMinADE6_status"]) == (
        "negligible",
        "degraded",
        "improved",
    )


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(Table1Error, match="no such results file"):
        load_results(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"foo/bar": 1}))
    with pytest.raises(Table1Error, match=r"bad.json: no '<arm>/<metric>/<group>' keys"):
        load_results(bad)
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(Table1Error, match="unsupported results format"):
        load_results(tmp_path / "x.txt")
    with pytest.raises(Table1Error, match=r"\['minADE6'\] are missing"):
        table1_frame(
            {"m": {"base/bMinADE1/overall": 1.0, "tracs/bMinADE1/overall": 1.0}}, metrics=("minADE6",)
        )


def test_cli_writes_three_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    flat, _ = paper_rows()
    path = tmp_path / "demo.json"
    path.write_text(json.dumps(flat["DeMo"]))
    from tracs_plugins.cli import main as tracs_main

    assert tracs_main(["report", "table", f"DeMo={path}", "-o", str(tmp_path / "out"), "--no-balanced"]) == 0
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"table1.md", "table1.csv", "table1.tex"}
    assert "**DeMo**" in capsys.readouterr().out
    assert report_main(["table", str(tmp_path / "nope.json"), "-o", str(tmp_path)]) == 2


def test_callback_metrics_files_feed_the_table(tmp_path: Path) -> None:
    """The TraCS callback's metrics.json / metrics.csv (tracs_plugins.pipeline.results)."""
    from tracs_plugins.pipeline import results
    flat, _ = paper_rows()
    metrics = {
        **flat["QCNet"],
        "count/bus": 3.0,
        "gate_rate/overall": 0.4,
        "delta_pct/bMinADE1/overall": -0.2,
    }
    json_path, csv_path = results.write_metrics_files(metrics, tmp_path)
    from_json = table1_frame(f"QCNet={json_path}")
    from_csv = table1_frame(f"QCNet={csv_path}")
    pd.testing.assert_frame_equal(from_json, from_csv)
    pd.testing.assert_frame_equal(from_json, table1_frame({"QCNet": flat["QCNet"]}).assign(n=from_json["n"]))
    assert from_json.loc[from_json["mode"] == "Bus", "n"].item() == 3.0


def test_forecast_metrics_compute_results_by_arm(tmp_path: Path) -> None:
    import torch

    from tracs_plugins.metrics import ForecastMetrics

    g = torch.Generator().manual_seed(0)
    traj = torch.randn(40, 6, 10, 2, generator=g).cumsum(2)
    gt = torch.randn(40, 10, 2, generator=g).cumsum(1)
    cls = torch.randint(0, 5, (40,), generator=g)
    arms = {}
    for arm, seed in (("base", 1), ("tracs", 2)):
        prob = torch.softmax(torch.randn(40, 6, generator=torch.Generator().manual_seed(seed)), -1)
        metric = ForecastMetrics()
        metric.update(traj, prob, gt, cls)
        arms[arm] = metric.compute()
    df = table1_frame({"Ref": arms}, metrics=("bMinADE1", "minFDE6"))
    row = df[df["mode"] == "Balanced"].iloc[0]
    assert row["bMinADE1_tracs"] == pytest.approx(float(arms["tracs"]["bMinADE1/balanced"]))
    assert row["minFDE6_status"] == "negligible"  # re-weighting cannot move minFDE6
    single = table1_frame(arms, metrics=("bMinADE1",))
    assert single["backbone"].iloc[0] == "model" and len(write_table1({"Ref": arms}, tmp_path)) == 3


def test_every_table_says_its_metric_convention(tmp_path: Path) -> None:
    flat, _ = paper_rows()
    plain = write_table1({"DeMo": flat["DeMo"]}, tmp_path / "none")
    assert "convention" not in plain["markdown"].read_text() and "metric_convention" not in pd.read_csv(plain["csv"])
    one = write_table1({"DeMo": flat["DeMo"]}, tmp_path / "paper", convention="paper")
    assert "Metric convention: `paper`, the TraCS authors' evaluation script" in one["markdown"].read_text()
    assert one["latex"].read_text().startswith("% Metric convention: `paper`")
    assert set(pd.read_csv(one["csv"])["metric_convention"]) == {"paper"}
    # the table's numbers are the same: the convention is a label of the inputs, not a transformation
    pd.testing.assert_frame_equal(pd.read_csv(one["csv"]).drop(columns="metric_convention"),
                                  pd.read_csv(plain["csv"]))
    mixed = write_table1({"DeMo": flat["DeMo"], "QCNet": flat["QCNet"]}, tmp_path / "mixed",
                         convention={"DeMo": "av2", "QCNet": "paper"})
    assert "differ between backbones (DeMo: `av2`, QCNet: `paper`)" in mixed["markdown"].read_text()
    csv = pd.read_csv(mixed["csv"])
    assert set(csv.loc[csv["backbone"] == "QCNet", "metric_convention"]) == {"paper"}
    assert report_main(["table", str(one["csv"].parent / "nope.json"), "-o", str(tmp_path), "--convention",
                        "paper"]) == 2
