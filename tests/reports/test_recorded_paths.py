"""A run's recorded (relative) paths are found from any working directory and after the run folder moved."""

from __future__ import annotations

from pathlib import Path

from tracs_plugins.reports.run_data import locate_recorded


def test_relative_paths_resolve_from_anywhere(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "work" / "runs" / "demo-1"
    (run / "data" / "test" / "s1").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert locate_recorded("runs/demo-1/data", run).exists()  # from where the run was started: as it is
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert locate_recorded("runs/demo-1/data", run) == run / "data"  # through the run folder's own name
    assert locate_recorded("data", run) == run / "data"  # relative to the run folder
    moved = tmp_path / "archive" / "runs" / "demo-1"
    moved.parent.mkdir(parents=True)
    run.rename(moved)
    assert locate_recorded("runs/demo-1/data", moved) == moved / "data"
    assert locate_recorded(str(tmp_path / "abs"), moved) == tmp_path / "abs"  # absolute, elsewhere: unchanged
    recorded_abs = str(tmp_path / "work" / "runs" / "demo-1" / "data")  # absolute inside the run folder
    assert locate_recorded(recorded_abs, moved) == moved / "data"  # follows the moved folder
    assert locate_recorded("nowhere/x", moved) == Path("nowhere/x")  # not found: as recorded
