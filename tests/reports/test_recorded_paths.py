"""A run records paths relative to its own folder (absolute outside it) and reads them from anywhere."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from tracs_plugins.files import recorded_path, resolve_recorded
from tracs_plugins.reports.run_data import load_run, locate_recorded


def test_inside_the_folder_relative_outside_absolute(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "runs" / "demo-1"
    (run / "data").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert recorded_path("runs/demo-1/data", run) == "data"  # given relative to the cwd: still inside
    assert recorded_path(run / "trust" / "gate.ckpt", run) == "trust/gate.ckpt"  # need not exist yet
    assert recorded_path(run, run) == "."
    assert recorded_path(tmp_path / "av2", run) == str(tmp_path / "av2")  # outside: absolute
    assert recorded_path("../x", run) == str(tmp_path.parent / "x")
    monkeypatch.chdir(run)
    for given in ("data", str(run / "data"), str(tmp_path / "av2")):
        assert resolve_recorded(recorded_path(given, run), run).resolve() == Path(given).resolve()


def test_recorded_paths_resolve_from_anywhere_and_after_a_move(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "work" / "runs" / "demo-1"
    (run / "data" / "test" / "s1").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert locate_recorded("data", run) == run / "data"  # as runs record it now: under the run folder
    moved = tmp_path / "archive" / "runs" / "demo-1"
    moved.parent.mkdir(parents=True)
    run.rename(moved)
    assert locate_recorded("data", moved) == moved / "data"
    assert locate_recorded(str(tmp_path / "abs"), moved) == tmp_path / "abs"  # absolute, elsewhere: unchanged
    recorded_abs = str(tmp_path / "work" / "runs" / "demo-1" / "data")  # absolute inside the old run folder
    assert locate_recorded(recorded_abs, moved) == moved / "data"  # follows the moved folder
    assert locate_recorded("nowhere/x", moved) == Path("nowhere/x")  # not found: as recorded


def test_runs_recorded_relative_to_where_they_started_still_resolve(tmp_path: Path, monkeypatch) -> None:
    """Runs written before paths were recorded relative to the run folder: ``runs/demo-1/data``."""
    run = tmp_path / "work" / "runs" / "demo-1"
    (run / "data").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert locate_recorded("runs/demo-1/data", run).exists()  # from where the run was started: as it is
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert locate_recorded("runs/demo-1/data", run) == run / "data"  # through the run folder's own name
    moved = tmp_path / "archive" / "runs" / "demo-1"
    moved.parent.mkdir(parents=True)
    run.rename(moved)
    assert locate_recorded("runs/demo-1/data", moved) == moved / "data"


def test_a_moved_callback_run_finds_its_data_root_and_gate(report_runs, tmp_path: Path, monkeypatch) -> None:
    """``run_info.json`` records the data root and the gate; a report needs neither passed again."""
    info = json.loads((report_runs.out_b / "run_info.json").read_text())
    assert info["data_root"] == str(Path(report_runs.data_root).resolve())  # outside the run: absolute
    assert Path(info["trust_checkpoint"]).is_absolute()
    moved = tmp_path / "archive" / "ToyB"
    shutil.copytree(report_runs.out_b, moved)  # a copy: the fixture's runs serve other tests
    monkeypatch.chdir(tmp_path)
    run = load_run(moved)
    assert run.data_root.resolve() == Path(report_runs.data_root).resolve()
