"""Focal selection (balance, no overlap) and AV2 track categories on synthetic trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.sim.config import WindowConfig
from tracs_plugins.sim.simulate import Trajectories
from tracs_plugins.sim.windows import Window, candidate_windows, quotas, select_windows, track_categories
from tracs_plugins.vocabulary import AGENT_CLASSES


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 500), st.lists(st.floats(0, 10), min_size=5, max_size=5).filter(lambda w: sum(w) > 0))
def test_quotas_sum_and_proportion(total: int, weights: list[float]) -> None:
    mix = {c: w / sum(weights) for c, w in zip(AGENT_CLASSES, weights, strict=True)}
    q = quotas(total, mix)
    assert sum(q.values()) == total
    for c in AGENT_CLASSES:
        assert abs(q[c] - total * mix[c]) < 1.0 + 1e-9


def _traj(valid: np.ndarray, x: np.ndarray, y: np.ndarray) -> Trajectories:
    a, s = valid.shape
    return Trajectories(
        agent_ids=np.array([f"a{i}" for i in range(a)], dtype=object), x=np.where(valid, x, np.nan),
        y=np.where(valid, y, np.nan), heading=np.zeros((a, s), np.float32), speed=np.ones((a, s), np.float32),
        location=np.zeros((a, s), np.int32), locations=np.array(["l"], dtype=object), valid=valid, dt=0.1,
    )


def test_candidates_require_full_window_and_motion() -> None:
    cfg = WindowConfig(history_steps=5, future_steps=5, min_focal_path_m=1.0)
    s = 40
    valid = np.ones((3, s), dtype=bool)
    valid[1, 15] = False  # a gap
    x = np.tile(np.arange(s, dtype=float), (3, 1))
    x[2] = 0.0  # never moves
    cand = candidate_windows(_traj(valid, x, np.zeros((3, s))), np.array(["vehicle", "bus", "cyclist"]), cfg, 0)
    assert [st for _, st in cand["vehicle"]] == [0, 10, 20, 30]
    assert [st for _, st in cand["bus"]] == [0, 20, 30]  # windows touching step 15 are dropped
    assert cand["cyclist"] == []


def test_selection_balances_and_fills_shortfalls() -> None:
    cfg = WindowConfig(history_steps=5, future_steps=5, max_windows_per_agent=2)
    candidates = {c: [(10 * k + i, st) for i in range(10) for st in (0, 10, 20)] for k, c in enumerate(AGENT_CLASSES)}
    candidates["bus"] = [(999, 0), (999, 5), (999, 10)]  # one bus: windows 0 and 10 only (5 overlaps)
    chosen = select_windows(candidates, 25, cfg, np.random.default_rng(0))
    assert len(chosen) == 25
    counts = {c: sum(w.cls == c for w in chosen) for c in AGENT_CLASSES}
    assert counts["bus"] == 2 and all(counts[c] >= 5 for c in AGENT_CLASSES if c != "bus")
    per_agent: dict[int, list[int]] = {}
    for w in chosen:
        per_agent.setdefault(w.focal, []).append(w.start)
    for starts in per_agent.values():
        assert len(starts) <= 2
        assert all(abs(a - b) >= cfg.num_steps for i, a in enumerate(starts) for b in starts[i + 1 :])


@pytest.mark.parametrize("seed", [0, 1])
def test_track_categories_follow_av2_semantics(seed: int) -> None:
    cfg = WindowConfig(history_steps=5, future_steps=5, scored_radius_m=10, track_radius_m=50, fragment_max_steps=4)
    s = 10
    valid = np.ones((5, s), dtype=bool)
    x = np.zeros((5, s))
    x[1], x[2], x[3], x[4] = 5.0, 20.0, 3.0, 200.0  # near, far-ish, short-lived, out of range
    valid[3, 3:] = False
    kept, cat = track_categories(_traj(valid, x, np.zeros((5, s))), Window(0, 0, "vehicle"), cfg)
    got = dict(zip(kept.tolist(), cat.tolist(), strict=True))
    assert got == {0: 3, 1: 2, 2: 1, 3: 0}


def test_map_crop_around_focal_or_tracks() -> None:
    """``map_around: focal`` crops to the focal window + margin (AV2-like); ``tracks`` to every kept track."""
    from tracs_plugins.sim.config import SimConfigError
    from tracs_plugins.sim.episode import map_bbox

    steps = 12
    valid = np.ones((3, steps), dtype=bool)
    t = np.arange(steps, dtype=float)
    x = np.stack([t, t + 50.0, t - 70.0])  # focal 0..11, others 50 m east and 70 m west
    y = np.stack([np.zeros(steps), np.full(steps, 5.0), np.full(steps, -30.0)])
    traj = _traj(valid, x, y)
    window, kept, span = Window(focal=0, start=2, cls="vehicle"), np.array([0, 1, 2]), slice(2, 8)
    focal = map_bbox(traj, window, kept, span, WindowConfig(history_steps=3, future_steps=3, map_margin_m=10))
    assert focal == (2.0 - 10, -10.0, 7.0 + 10, 10.0)
    tracks = map_bbox(
        traj, window, kept, span, WindowConfig(history_steps=3, future_steps=3, map_margin_m=10, map_around="tracks")
    )
    assert tracks == (2.0 - 70 - 10, -30.0 - 10, 7.0 + 50 + 10, 5.0 + 10)
    with pytest.raises(SimConfigError, match="map_around"):
        WindowConfig(map_around="everything")
