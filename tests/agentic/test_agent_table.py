"""`tracs agent table` on hand-written traces reproduces Table 2 figures computed by hand."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tracs_plugins.agentic.trace import TRACE_FORMAT, annotations_path
from tracs_plugins.cli import main as tracs


def _it(n: int, compiled: bool, judge: bool | None, accepted: bool = False) -> dict:
    """One iteration; ``judge=None``: the judge was skipped (a truncated coder answer)."""
    return {
        "iteration": n,
        "program": "p",
        "accepted": accepted,
        "verifier": {"compiled": compiled},
        "judge": {"verdict": bool(judge), "skipped": judge is None},
    }


def _trace(
    folder: Path,
    name: str,
    model: str,
    seed: int,
    reg: str,
    max_it: int,
    its: list[dict],
    tokens: int,
    seconds: float,
    status: str = "finished",
    notes: dict[int, bool | None] | None = None,
) -> None:
    accepted = next((it["iteration"] for it in its if it["accepted"]), None)
    trace = {
        "format": TRACE_FORMAT,
        "status": status,
        "regulation": {"name": reg, "digest": reg},
        "settings": {"coder": {"model": model}, "max_iterations": max_it, "seed": seed},
        "iterations": its,
        "accepted": accepted is not None,
        "accepted_iteration": accepted,
        "totals": {"tokens": tokens, "seconds": seconds},
    }
    path = folder / f"{name}.trace.json"
    path.write_text(json.dumps(trace))
    if notes is not None:
        annotations_path(path).write_text(json.dumps({"iterations": {str(k): v for k, v in notes.items()}}))


def test_table_reproduces_hand_computed_figures(tmp_path: Path, capsys) -> None:
    d = tmp_path / "traces"
    (d / "A").mkdir(parents=True)
    (d / "B").mkdir()
    # model A, run 1: accepted at once (seed 1, r1); the human agrees with the judge
    _trace(d / "A", "r1.seed1", "A", 1, "r1", 10, [_it(1, True, True, True)], 100, 10.0, notes={1: True})
    # run 2: syntax error + judge FAIL, then compiled + judge FAIL, then accepted at 3 (seed 2, r1)
    _trace(
        d / "A",
        "r1.seed2",
        "A",
        2,
        "r1",
        10,
        [_it(1, False, False), _it(2, True, False), _it(3, True, True, True)],
        200,
        20.0,
        notes={1: False, 2: True, 3: False},
    )
    # run 3: compiled + judge PASS but not accepted (the probe), then a truncated answer: budget of 2 spent
    _trace(
        d / "A",
        "r2.seed1",
        "A",
        1,
        "r2",
        2,
        [_it(1, True, True), _it(2, False, None)],
        600,
        60.0,
        notes={1: False, 2: True},
    )
    # a killed run of A: not in the rates, counted as unfinished
    _trace(d / "A", "r2.seed2", "A", 2, "r2", 10, [_it(1, False, False)], 5, 1.0, status="running")
    # model B: one run, accepted at once with a budget of 1, no annotations
    _trace(d / "B", "r1.seed1", "B", 1, "r1", 1, [_it(1, True, True, True)], 50, 5.0)

    assert tracs(["agent", "table", str(d), "-o", str(tmp_path / "out")]) == 0
    rows = {r["model"]: r for r in csv.DictReader((tmp_path / "out" / "table2.csv").open())}
    a, b = rows["A"], rows["B"]
    assert (a["runs"], a["seeds"], a["regulations"], a["iterations"], a["unfinished"]) == (
        "3",
        "2",
        "2",
        "6",
        "1",
    )
    expected_a = {
        "final": 2 / 3,  # runs 1 and 2 accepted, of 3
        "first_attempt": 1 / 3,  # only run 1 at iteration 1
        "syntax": 4 / 6,  # compiled: r1 it1, r2 it2+it3, r3 it1 of 6 iterations
        "semantic": 3 / 5,  # judge PASS: r1 it1, r2 it3, r3 it1 of 5 judged (r3 it2 skipped)
        "recovery": 1 / 2,  # first attempt failed: runs 2 (accepted) and 3 (not)
        "budget_left": (9 / 9 + 7 / 9 + 0) / 3,  # (10-1)/(10-1), (10-3)/(10-1), 0 for the failed run
        "judge_human": 2
        / 5,  # agree: r1 it1 (T,T), r2 it1 (F,F); disagree r2 it2, r2 it3, r3 it1; r3 it2 unjudged
        "final_correct": 1 / 2,  # accepted programs marked correct: r1 yes, r2 (it 3) no
    }
    for key, value in expected_a.items():
        assert float(a[key]) == pytest.approx(value, abs=1e-6), key
    assert (a["recovery_num"], a["recovery_den"]) == ("1", "2")
    # tokens [100, 200, 600]: mean 300, p50 200, p95 = 200 + 0.9 * (600 - 200) = 560 (linear interpolation)
    assert [float(a[k]) for k in ("tokens_mean", "tokens_p50", "tokens_p95")] == pytest.approx(
        [300, 200, 560]
    )
    # seconds [10, 20, 60]: mean 30, p50 20, p95 = 20 + 0.9 * 40 = 56
    assert [float(a[k]) for k in ("seconds_mean", "seconds_p50", "seconds_p95")] == pytest.approx(
        [30, 20, 56]
    )

    assert (b["runs"], b["seeds"], float(b["final"]), float(b["budget_left"])) == ("1", "1", 1.0, 1.0)
    assert b["recovery"] == "" and b["judge_human"] == "" and b["final_correct"] == ""  # nothing to average

    md = (tmp_path / "out" / "table2.md").read_text()
    assert "| A | 3 (+1 unfinished) | 2 | 0.667 (2/3) | 0.333 (1/3) | 0.667 (4/6) | 0.600 (3/5) |" in md
    assert "| B | 1 | 1 | 1.000 (1/1) |" in md and "| --" in md
    tex = (tmp_path / "out" / "table2.tex").read_text()
    assert (
        "A & 3 & 2 & 0.667 & 0.333 & 0.667 & 0.600 & 0.500 & 0.593 & 0.400 & 0.500 & 200.0 & 20.0 \\\\" in tex
    )
    assert "B & 1 & 1 & 1.000 & 1.000 & 1.000 & 1.000 & -- & 1.000 & -- & -- &" in tex
    assert "0.667 (2/3)" in capsys.readouterr().out


def test_table_names_a_bad_folder(tmp_path: Path, capsys) -> None:
    assert tracs(["agent", "table", str(tmp_path / "nope")]) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "x.trace.json").write_text("{}")
    assert tracs(["agent", "table", str(tmp_path)]) == 2
    assert "field 'format'" in capsys.readouterr().err
