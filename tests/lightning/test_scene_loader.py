"""The fast scene loader builds exactly the av2 objects ``load_scene`` builds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tracs_plugins.lightning.scene_loader import load_scene_fast
from tracs_plugins.scene import SceneError, load_scene


def _assert_same(a, b) -> None:  # noqa: ANN001
    sa, sb = a.scenario, b.scenario
    assert (sa.scenario_id, sa.focal_track_id, sa.city_name, sa.map_id, sa.slice_id) == (
        sb.scenario_id, sb.focal_track_id, sb.city_name, sb.map_id, sb.slice_id)
    np.testing.assert_array_equal(sa.timestamps_ns, sb.timestamps_ns)
    assert [t.track_id for t in sa.tracks] == [t.track_id for t in sb.tracks]
    for ta, tb in zip(sa.tracks, sb.tracks, strict=True):
        assert (ta.object_type, ta.category) == (tb.object_type, tb.category)
        assert ta.object_states == tb.object_states
    assert a.map_json == b.map_json and a.num_history_steps == b.num_history_steps
    np.testing.assert_array_equal(a.focal_positions, b.focal_positions)
    assert a.focal_class == b.focal_class


def test_equal_to_load_scene_on_the_real_scenario(real_scenario_dir: Path) -> None:
    _assert_same(load_scene(real_scenario_dir), load_scene_fast(real_scenario_dir))


def test_equal_to_load_scene_on_synthetic_scenarios(synthetic_root: Path) -> None:
    for d in sorted((synthetic_root / "test").iterdir())[:4]:
        _assert_same(load_scene(d), load_scene_fast(d))


def test_same_errors(tmp_path: Path, real_scenario_dir: Path) -> None:
    bad = tmp_path / "s"
    bad.mkdir()
    (bad / "scenario_x.parquet").write_bytes(b"junk")
    with pytest.raises(SceneError, match="map"):
        load_scene_fast(bad)  # no map file: named before the parquet is read
    (bad / "log_map_archive_x.json").write_text("{}")
    with pytest.raises(SceneError, match="not an AV2 scenario parquet"):
        load_scene_fast(bad)
