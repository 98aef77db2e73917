"""Table 1 writer: the paper's own numbers reproduce the paper's LaTeX rows and colours."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracs_plugins.pipeline.run_result import RESULT_FILE, RunResult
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


def as_result(name: str, flat: dict[str, float], **context: object) -> RunResult:
    """Flat ``<arm>/<metric>/<group>`` numbers (here: the paper's) as a run result."""
    arms = [{k.split("/", 1)[1]: v for k, v in flat.items() if k.startswith(f"{arm}/")} for arm in ("base", "tracs")]
    counts = {k.split("/", 1)[1]: v for k, v in flat.items() if k.startswith("count/")}
    return RunResult.from_group_means(*arms, name, counts=counts, **context)


def paper_results() -> dict[str, RunResult]:
    return {name: as_result(name, flat) for name, flat in paper_rows()[0].items()}


def test_paper_numbers_give_paper_colours_and_changes(tmp_path: Path) -> None:
    results = paper_results()
    expected = paper_rows()[1]
    assert len(expected) == 18
    paths = write_table1(results, tmp_path, balanced=False)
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
    df = table1_frame(as_result("DeMo", demo))
    classes = ["cyclist", "motorcyclist", "pedestrian", "vehicle"]
    balanced = df[df["mode"] == "Balanced"].iloc[0]
    assert balanced["bMinADE1_base"] == pytest.approx(np.mean([demo[f"base/bMinADE1/{c}"] for c in classes]))
    bus = df[df["mode"] == "Bus"].iloc[0]
    assert math.isnan(bus["bMinADE1_base"]) and bus["bMinADE1_status"] == ""
    md = write_table1(as_result("DeMo", demo), tmp_path)["markdown"].read_text()
    assert "| Bus | – | – |" in md.replace("  ", " ")


def test_balanced_bminade1_deltas_quoted_in_the_paper() -> None:
    # Section 4.2 quotes -0.020 (DeMo) and -0.015 (QCNet); the mean over the five classes of
    # Table 1 gives exactly these. (Polaris: the text says -0.014, Table 1's classes give -0.010.)
    df = table1_frame(paper_results())
    balanced = df[df["mode"] == "Balanced"].set_index("backbone")["bMinADE1_delta"]
    assert round(balanced["DeMo"], 3) == -0.020 and round(balanced["QCNet"], 3) == -0.015
    assert round(balanced["Polaris"], 3) == -0.010


def test_every_input_form_gives_the_same_table(tmp_path: Path) -> None:
    """Objects, their files, run folders holding them (callback output, demo run), NAME=PATH: one schema."""
    results = paper_results()
    ref = table1_frame(list(results.values()))
    paths = {}
    for name, result in results.items():
        folder = tmp_path / (name if name != "QCNet" else "demo-run/test/tracs")
        folder.mkdir(parents=True)
        paths[name] = result.renamed("unnamed").write(folder / RESULT_FILE)
    pd.testing.assert_frame_equal(table1_frame(results), ref)
    pd.testing.assert_frame_equal(table1_frame({n: p for n, p in paths.items()}), ref)
    pd.testing.assert_frame_equal(table1_frame([f"{n}={p}" for n, p in paths.items()]), ref)
    folders = [f"DeMo={tmp_path / 'DeMo'}", f"Polaris={tmp_path / 'Polaris'}", f"QCNet={tmp_path / 'demo-run'}"]
    pd.testing.assert_frame_equal(table1_frame(folders), ref)
    assert [r.backbone for r in load_results(paths["DeMo"])] == ["unnamed"]  # the file's own name without NAME=


def test_per_scenario_rows_give_the_class_means() -> None:
    from tracs_plugins.pipeline.results import ScenarioResults

    rng = np.random.default_rng(0)
    n = 50
    classes = rng.choice(["vehicle", "pedestrian", "bus"], n).astype(object)
    rows = ScenarioResults({"scenario_id": np.array([f"s{i}" for i in range(n)], dtype=object),
                            "agent_class": classes, "base_bMinADE1": rng.uniform(1, 3, n),
                            "tracs_bMinADE1": rng.uniform(1, 3, n)})
    out = table1_frame(RunResult.from_rows(rows, "QCNet"), metrics=("bMinADE1",))
    ped = out[out["mode"] == "Pedestrian"].iloc[0]
    assert ped["bMinADE1_tracs"] == pytest.approx(rows["tracs_bMinADE1"][classes == "pedestrian"].mean())
    assert ped["n"] == (classes == "pedestrian").sum() and out["backbone"].iloc[0] == "QCNet"
    means = [rows["base_bMinADE1"][classes == c].mean() for c in ("vehicle", "pedestrian", "bus")]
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
    row = table1_frame(as_result("m", flat)).iloc[0]
    assert (row["bMinADE1_status"], row["bMinFDE1_status"], row["bMinADE6_status"]) == (
        "negligible",
        "degraded",
        "improved",
    )


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(Table1Error, match=r"missing\.json: no run result here"):
        load_results(tmp_path / "missing.json")
    old = tmp_path / "metrics.json"  # the flat metrics file runs wrote before result.json
    old.write_text(json.dumps({"base/bMinADE1/overall": 1.0}))
    with pytest.raises(Table1Error, match=r"metrics\.json: schema None, expected 'tracs.run_result/1'"):
        load_results(old)
    with pytest.raises(Table1Error, match=r"\['minADE6'\] are missing"):
        table1_frame(as_result("m", {"base/bMinADE1/overall": 1.0, "tracs/bMinADE1/overall": 1.0}),
                     metrics=("minADE6",))
    with pytest.raises(Table1Error, match="Expected run results"):
        load_results(3)


def test_cli_writes_three_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = paper_results()["DeMo"].write(tmp_path / "run" / RESULT_FILE)
    from tracs_plugins.cli import main as tracs_main

    assert tracs_main(["report", "table", f"DeMo={path.parent}", "-o", str(tmp_path / "out"), "--no-balanced"]) == 0
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"table1.md", "table1.csv", "table1.tex"}
    assert "**DeMo**" in capsys.readouterr().out
    assert report_main(["table", str(tmp_path / "nope.json"), "-o", str(tmp_path)]) == 2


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
    result = RunResult.from_group_means(arms["base"], arms["tracs"], "Ref")
    df = table1_frame(result, metrics=("bMinADE1", "minFDE6"))
    row = df[df["mode"] == "Balanced"].iloc[0]
    assert row["bMinADE1_tracs"] == pytest.approx(float(arms["tracs"]["bMinADE1/balanced"]))
    assert row["minFDE6_status"] == "negligible"  # re-weighting cannot move minFDE6
    assert len(write_table1(result, tmp_path)) == 3


def test_every_table_says_its_metric_convention(tmp_path: Path) -> None:
    flat, _ = paper_rows()
    plain = write_table1(as_result("DeMo", flat["DeMo"]), tmp_path / "none")
    assert "convention" not in plain["markdown"].read_text() and "metric_convention" not in pd.read_csv(plain["csv"])
    one = write_table1(as_result("DeMo", flat["DeMo"], convention="paper"), tmp_path / "paper")
    assert "Metric convention: `paper`, the TraCS authors' evaluation script" in one["markdown"].read_text()
    assert one["latex"].read_text().startswith("% Metric convention: `paper`")
    assert set(pd.read_csv(one["csv"])["metric_convention"]) == {"paper"}
    # the table's numbers are the same: the convention is a label of the inputs, not a transformation
    pd.testing.assert_frame_equal(pd.read_csv(one["csv"]).drop(columns="metric_convention"),
                                  pd.read_csv(plain["csv"]))
    mixed = write_table1([as_result("DeMo", flat["DeMo"], convention="av2"),
                          as_result("QCNet", flat["QCNet"], convention="paper")], tmp_path / "mixed")
    assert "differ between backbones (DeMo: `av2`, QCNet: `paper`)" in mixed["markdown"].read_text()
    csv = pd.read_csv(mixed["csv"])
    assert set(csv.loc[csv["backbone"] == "QCNet", "metric_convention"]) == {"paper"}


def test_a_run_folder_from_before_result_json_reads_as_the_report_reads_it(tmp_path: Path) -> None:
    from tracs_plugins.pipeline.results import ScenarioResults

    rng = np.random.default_rng(1)
    n = 20
    rows = ScenarioResults({"scenario_id": np.array([f"s{i}" for i in range(n)], dtype=object),
                            "track_id": np.array(["t"] * n, dtype=object),
                            "agent_class": np.array(["bus", "vehicle"] * (n // 2), dtype=object),
                            "base_bMinADE1": rng.uniform(1, 3, n), "tracs_bMinADE1": rng.uniform(1, 3, n)})
    rows.write_parquet(tmp_path / "old" / "results.parquet")  # no result.json: the rows are the source
    got = table1_frame(f"Old={tmp_path / 'old'}", metrics=("bMinADE1",))
    pd.testing.assert_frame_equal(got, table1_frame(RunResult.from_rows(rows, "Old"), metrics=("bMinADE1",)))
