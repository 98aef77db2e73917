"""FCD Parquet -> dense arrays, including SUMO's null rows for steps without agents."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tracs_plugins.sim import SimError
from tracs_plugins.sim.simulate import read_fcd


def test_scatter_and_null_rows(tmp_path: Path) -> None:
    table = pa.table({
        "time": [0.0, 0.1, 0.1, 0.2, 0.3],
        "id": [None, "b", "a", "a", "a"],
        "x": [None, 5.0, 1.0, 2.0, 3.0],
        "y": [None, 0.0, 0.0, 0.0, 0.0],
        "angle": pa.array([None, 0.0, 90.0, 90.0, 180.0], pa.float32()),
        "speed": pa.array([None, 1.0, 10.0, 10.0, 10.0], pa.float32()),
        "lane": [None, None, "e_1", "e_1", ":j_0_0"],
        "edge": [None, "sidewalk_edge", None, None, None],
    })
    pq.write_table(table, tmp_path / "fcd.parquet")
    traj = read_fcd(tmp_path / "fcd.parquet", 0.1)
    assert traj.agent_ids.tolist() == ["a", "b"]
    assert traj.valid.tolist() == [[False, True, True, True], [False, True, False, False]]
    assert np.allclose(traj.x[0, 1:], [1, 2, 3]) and np.isnan(traj.x[0, 0])
    # SUMO angles: 0 = north, clockwise; AV2 headings: 0 = +x, counter-clockwise
    assert np.allclose(traj.heading[0, 1:], [0.0, 0.0, -np.pi / 2]) and np.isclose(traj.heading[1, 1], np.pi / 2)
    names = traj.locations[traj.location[traj.valid]].tolist()
    assert names == ["e_1", "e_1", ":j_0_0", "sidewalk_edge"]  # agent a, then agent b


def test_empty_and_foreign_files(tmp_path: Path) -> None:
    pq.write_table(pa.table({"time": [0.0], "id": pa.array([None], pa.string()), "x": [None], "y": [None],
                             "angle": [None], "speed": [None]}), tmp_path / "empty.parquet")
    with pytest.raises(SimError, match="no vehicle or person states"):
        read_fcd(tmp_path / "empty.parquet", 0.1)
    pq.write_table(pa.table({"timestep_time": [0.0], "vehicle_id": ["a"]}), tmp_path / "old.parquet")
    with pytest.raises(SimError, match="column-header plain"):
        read_fcd(tmp_path / "old.parquet", 0.1)
