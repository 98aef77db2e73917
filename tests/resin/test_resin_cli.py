"""`tracs rules check` and `tracs rules eval` through the project's dispatcher."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tracs_plugins.cli import main as tracs

RULES = Path(__file__).resolve().parents[2] / "tracs_plugins" / "resources" / "rules"
GOLDEN = Path(__file__).parent / "golden"


def test_check_shipped_rules_ok(capsys: pytest.CaptureFixture[str]) -> None:
    files = sorted(RULES.glob("*.resin"))
    assert len(files) == 10  # the paper's 7 listings, their conjunction `all`, `vehicles_guarded`, `all_weighted`
    assert tracs(["rules", "check", *map(str, files)]) == 0
    out = capsys.readouterr().out
    assert out.count(": ok: targets landscape") == len(files)


def test_check_reports_every_error_and_fails(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.resin"
    bad.write_text("ok if over(bike_lanes).\nok if speed.\nok -> target(\"/ok\").\n")
    assert tracs(["rules", "check", str(RULES / "lanes.resin"), str(bad)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith(f"{bad}:1:7: error: undefined atom 'over(bike_lanes)' (hint: did you mean")
    assert lines[2].startswith(f"{bad}:2:7: error: numeric atom 'speed' used as a boolean")
    assert lines[3] == f"{bad}: 2 error(s), 0 warning(s)"


def test_check_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert tracs(["rules", "check", "--format", "json", str(GOLDEN / "err_syntax.resin")]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report[0]["ok"] is False
    assert [(d["line"], d["column"]) for d in report[0]["diagnostics"]] == [(4, 11), (5, 18)]


def test_check_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert tracs(["rules", "check", str(tmp_path / "nope.resin")]) == 1
    assert "cannot read file" in capsys.readouterr().out


def test_eval_prints_probability(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["rules", "eval", str(RULES / "pedestrians.resin"), "--set", "over(drivable_area)=0.7",
            "--set", "distance(crossing)=N(6,2)", "--set", "speed=3", "--set", "is_pedestrian=1"]
    assert tracs(argv) == 0
    assert capsys.readouterr().out.strip() == "P(landscape) = 0.515976"


def test_eval_several_files_is_their_conjunction(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["rules", "eval", str(RULES / "pedestrians.resin"), str(RULES / "motorcyclists.resin"),
            "--set", "over(drivable_area)=0.7", "--set", "distance(crossing)=N(6,2)", "--set", "speed=3",
            "--set", "is_pedestrian=1", "--set", "is_motorcyclist=false"]
    assert tracs(argv) == 0
    assert capsys.readouterr().out.strip() == "P(landscape) = 0.515976"


def test_eval_missing_atoms_are_listed(capsys: pytest.CaptureFixture[str]) -> None:
    assert tracs(["rules", "eval", str(RULES / "pedestrians.resin"), "--set", "speed=3"]) == 1
    err = capsys.readouterr().err
    assert "missing values for 3 required atom(s)" in err and "'distance(crossing)' (Density" in err


def test_eval_bad_value(capsys: pytest.CaptureFixture[str]) -> None:
    assert tracs(["rules", "eval", str(RULES / "pedestrians.resin"), "--set", "speed=fast"]) == 2
    assert "cannot read the value of 'speed'" in capsys.readouterr().err
