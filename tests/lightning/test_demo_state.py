"""The demo's stage record: paths relative to the run folder, given back under the folder as it is now."""

from __future__ import annotations

import json
from pathlib import Path

from tracs_plugins.lightning.demo_state import DemoState


def test_paths_are_recorded_relative_to_the_run_and_follow_a_move(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    run = Path("runs") / "demo-1"
    (run / "data").mkdir(parents=True)
    (run / "fit").mkdir()
    (run / "fit" / "best.ckpt").write_bytes(b"x")
    outside = tmp_path / "elsewhere.ckpt"
    outside.write_bytes(b"y")
    state = DemoState(run)
    state.finish("data", {"root": str(run / "data"), "counts": {"test": 3}}, 1.0)
    state.finish("fit", {"checkpoint": (tmp_path / run / "fit" / "best.ckpt"), "teacher": str(outside),
                         "backbone": "tracs_plugins.models.ReferenceForecaster", "theta": 0.5}, 2.0)
    stages = json.loads((run / "demo_state.json").read_text())["stages"]
    assert stages["data"]["root"] == "data" and stages["data"]["paths"] == ["root"]
    assert stages["fit"]["checkpoint"] == "fit/best.ckpt" and stages["fit"]["teacher"] == str(outside)
    assert stages["fit"]["backbone"] == "tracs_plugins.models.ReferenceForecaster"  # not a path: as given
    moved = tmp_path / "archive" / "demo-1"
    moved.parent.mkdir()
    (tmp_path / run).rename(moved)
    (tmp_path / "other").mkdir()
    monkeypatch.chdir(tmp_path / "other")
    again = DemoState(moved)
    assert Path(again.done("data")["root"]) == moved / "data"
    assert Path(again.done("fit")["checkpoint"]).read_bytes() == b"x"
    assert again.done("fit")["teacher"] == str(outside) and again.done("data")["counts"] == {"test": 3}
    assert "paths" not in again.done("fit") and again.done("trust") is None


def test_a_record_without_paths_is_given_back_as_recorded(tmp_path: Path) -> None:
    (tmp_path / "demo_state.json").write_text(json.dumps({"stages": {"data": {"root": "runs/demo-0/data"}}}))
    assert DemoState(tmp_path).done("data") == {"root": "runs/demo-0/data"}
