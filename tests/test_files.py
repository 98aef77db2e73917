"""Files the project writes: atomic, and with the mode the user's umask allows (not mkstemp's 0600)."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from tracs_plugins.cache import chunk_from_forecast, write_chunk, write_manifest
from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.files import atomic_replace_from, atomic_write_bytes, atomic_write_text
from tracs_plugins.jobs.run_outputs import write_run_outputs
from tracs_plugins.pipeline.results import ScenarioResults
from tracs_plugins.pipeline.run_result import RunResult


@pytest.fixture
def umask() -> Iterator[callable]:
    old = os.umask(0o022)
    try:
        yield os.umask
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_atomic_writes_follow_the_umask(tmp_path: Path, umask) -> None:  # noqa: ANN001
    atomic_write_bytes(tmp_path / "a.bin", b"x")
    atomic_write_text(tmp_path / "sub" / "b.txt", "y")
    atomic_replace_from(tmp_path / "c.txt", lambda tmp: Path(tmp).write_text("z"))
    assert [_mode(tmp_path / n) for n in ("a.bin", "sub/b.txt", "c.txt")] == [0o644] * 3
    umask(0o077)
    atomic_write_bytes(tmp_path / "private.bin", b"x")
    assert _mode(tmp_path / "private.bin") == 0o600
    assert not list(tmp_path.rglob("*.tmp"))  # no temporaries left behind


def test_replacing_keeps_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    target = tmp_path / "kept.txt"
    atomic_write_text(target, "old")

    def broken(tmp: Path) -> None:
        Path(tmp).write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_replace_from(target, broken)
    assert target.read_text() == "old" and not list(tmp_path.glob("*.tmp"))


def test_run_outputs_and_cache_chunks_are_0644_under_umask_022(tmp_path: Path, umask) -> None:  # noqa: ANN001
    rng = np.random.default_rng(0)
    n, k = 6, 6
    p = rng.dirichlet(np.ones(k), size=n)
    rows = ScenarioResults({
        "scenario_id": np.array([f"s{i}" for i in range(n)], dtype=object),
        "track_id": np.array([f"t{i}" for i in range(n)], dtype=object),
        "agent_class": np.array(["vehicle", "bus", "cyclist", "motorcyclist", "pedestrian", "bus"], dtype=object),
        "p_base": p, "p_symbolic": p, "p_fused": p, "min_point_probability": p,
        "trust": np.full(n, 0.5), "gate": np.ones(n),
        **{f"{arm}_{m}": rng.random(n) for arm in ("base", "tracs") for m in ("bMinADE6", "bMinADE1", "bMinFDE1")},
    })
    traj = rng.normal(size=(n, k, 60, 2))
    written = write_run_outputs(tmp_path / "run", rows, RunResult.from_rows(rows, "toy"), {"split": "test"},
                                predictions=(list(rows["scenario_id"]), list(rows["track_id"]), traj, p))
    files = [f for group in written.values() for f in group]
    assert {f.suffix for f in files} >= {".parquet", ".json", ".csv", ".md", ".tex", ".png"}
    forecast = Forecast(["s0"], ["t0"], torch.tensor([0]), torch.zeros(1, k, 60, 2), torch.full((1, k), 1 / k),
                        torch.zeros(1, 4), torch.zeros(1, 4))
    files.append(write_chunk(tmp_path / "cache", 0, chunk_from_forecast(
        forecast, GroundTruth(torch.zeros(1, 60, 2), torch.ones(1, 60, dtype=torch.bool)))))
    write_manifest(tmp_path / "cache", {"complete": True})
    files.append(tmp_path / "cache" / "manifest.json")
    assert {str(f.relative_to(tmp_path)): oct(_mode(f)) for f in files} == {
        str(f.relative_to(tmp_path)): oct(0o644) for f in files
    }
