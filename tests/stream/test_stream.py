"""ComplianceStream: equal to a from-scratch TraCSScorer on every frame, incremental, and its CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tracs_plugins.cli import main as tracs
from tracs_plugins.scene import load_scene
from tracs_plugins.scorer import TraCSScorer
from tracs_plugins.stream import (
    ComplianceStream,
    Frame,
    StreamError,
    fan_candidates,
    frames_from_scene,
    score_from_scratch,
    window_frames,
    window_scene,
)

TOL = 1e-9


def _assert_equal_to_scratch(stream: ComplianceStream, rules, frames: list[Frame], scene, w=1.0) -> None:
    """Feed ``frames`` and compare every frame with TraCSScorer on the window's scene."""
    for i, frame in enumerate(frames):
        got = stream.update(frame, w=w)
        ref = score_from_scratch(rules, frames[: i + 1], scene, stream.focal_track_id, stream.history_steps, w=w)
        assert got.timestep == frame.timestep
        torch.testing.assert_close(got.point_probability, ref.point_probability[0], atol=TOL, rtol=0)
        torch.testing.assert_close(got.symbolic, ref.symbolic[0], atol=TOL, rtol=0)
        if w is None:
            assert got.fused is None and ref.fused is None
        else:
            torch.testing.assert_close(got.fused, ref.fused[0], atol=TOL, rtol=0)


@pytest.fixture(scope="module")
def synthetic_scene(synthetic_root: Path):
    return load_scene(sorted((synthetic_root / "test").iterdir())[0])


@pytest.fixture(scope="module")
def all_program():
    from tracs_plugins.resin import load_rules

    return load_rules("all")


def test_real_scenario_every_frame_equals_scorer(real_scene, all_program) -> None:
    frames = list(frames_from_scene(real_scene))
    assert len(frames) == real_scene.num_steps
    stream = ComplianceStream(all_program, real_scene, history_steps=50)
    _assert_equal_to_scratch(stream, all_program, frames, real_scene)


def test_real_window_scene_is_the_recorded_history(real_scene) -> None:
    """The window scene of the first 50 frames holds the recorded history: same focal path, same agents."""
    frames = list(frames_from_scene(real_scene, steps=range(50)))
    scene = window_scene(frames, real_scene, real_scene.scenario.focal_track_id, 50)
    np.testing.assert_array_equal(scene.focal_history, real_scene.focal_history)
    assert scene.focal_class == real_scene.focal_class
    scorer = TraCSScorer("all")
    a = scorer.scene_features(scene).agents
    b = scorer.scene_features(real_scene).agents
    for cls in ("vehicle", "bus", "cyclist", "motorcyclist", "pedestrian"):
        rows_a = np.column_stack([a.last_position[cls], a.last_velocity[cls], a.lag_steps[cls]])
        rows_b = np.column_stack([b.last_position[cls], b.last_velocity[cls], b.lag_steps[cls]])
        np.testing.assert_array_equal(np.sort(rows_a, axis=0), np.sort(rows_b, axis=0))


def test_synthetic_scenarios_every_frame(synthetic_root: Path, all_program) -> None:
    for d in sorted((synthetic_root / "val").iterdir())[:3]:
        scene = load_scene(d)
        frames = list(frames_from_scene(scene))
        stream = ComplianceStream(all_program, scene, history_steps=20)
        _assert_equal_to_scratch(stream, all_program, frames, scene, w=0.5)


def _shuffled(frame: Frame, rng: np.random.Generator, drop: float, focal: str) -> Frame:
    keep = [i for i, t in enumerate(frame.track_ids) if t == focal or rng.random() >= drop]
    order = rng.permutation(keep)
    return Frame(frame.timestep, tuple(frame.track_ids[i] for i in order),
                 tuple(frame.object_types[i] for i in order), frame.positions[order], frame.velocities[order],
                 frame.trajectories, frame.probabilities, frame.headings[order])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), history=st.integers(1, 60), modes=st.integers(1, 6),
       keep=st.floats(0.2, 1.0), drop=st.floats(0.0, 0.6), repeat=st.booleans(),
       w=st.sampled_from([None, 0.0, 1.0, 2.5]))
def test_random_frame_orders_equal_scratch(synthetic_scene, all_program, seed: int, history: int, modes: int,
                                           keep: float, drop: float, repeat: bool, w) -> None:
    """Random subsequences of frames (gaps), agents listed in random order, some dropped, repeated
    candidates (cache hits): every frame still equals a from-scratch scorer."""
    rng = np.random.default_rng(seed)
    scene = synthetic_scene
    focal = str(scene.scenario.focal_track_id)

    def make(t: int, hist: np.ndarray):
        return fan_candidates(hist, modes, 30)

    frames = list(frames_from_scene(scene, make, history))
    chosen = [f for f in frames if rng.random() < keep][:25] or frames[:1]
    out = []
    for f in chosen:
        f = _shuffled(f, rng, drop, focal)
        if repeat and out:  # the backbone did not run this frame: same candidates as the last
            f = f.with_candidates(out[-1].trajectories, out[-1].probabilities)
        out.append(f)
    stream = ComplianceStream(all_program, scene, history_steps=history)
    _assert_equal_to_scratch(stream, all_program, out, scene, w=w)


def test_only_changed_atom_groups_are_recomputed(synthetic_scene, all_program) -> None:
    scene = synthetic_scene
    focal = str(scene.scenario.focal_track_id)
    frames = list(frames_from_scene(scene, steps=range(10)))
    stream = ComplianceStream(all_program, scene, history_steps=5)
    first = stream.update(frames[0])
    assert "context" in first.recomputed and "kinematics" in first.recomputed
    # the same observations one step later, every agent seen again, the same candidates: nothing changed
    # except that the focal history now holds the same position twice (its last two points changed)
    same = Frame(frames[0].timestep + 1, frames[0].track_ids, frames[0].object_types, frames[0].positions,
                 frames[0].velocities, frames[0].trajectories, frames[0].probabilities)
    again = stream.update(same)
    assert "context" not in again.recomputed
    steady = Frame(same.timestep + 1, same.track_ids, same.object_types, same.positions, same.velocities,
                   same.trajectories, same.probabilities)
    assert stream.update(steady).recomputed == ()  # inputs identical to the previous frame: all reused
    # one neighbour vehicle moves: only the vehicle agents' atoms are recomputed
    i = next(j for j, t in enumerate(steady.track_ids) if t != focal and steady.object_types[j] == "vehicle")
    moved = steady.positions.copy()
    moved[i] += 0.7
    nxt = Frame(steady.timestep + 1, steady.track_ids, steady.object_types, moved, steady.velocities,
                steady.trajectories, steady.probabilities)
    assert stream.update(nxt).recomputed == ("agents:vehicle",)
    stream.reset()
    _assert_equal_to_scratch(stream, all_program, [frames[0], same, steady, nxt], scene)


def test_a_long_stream_keeps_only_the_windows_tracks(synthetic_scene, all_program) -> None:
    """Hundreds of transient neighbours pass by: the agent table stays about the window's size,
    and the scores still equal a from-scratch scorer (on the last frames, where old tracks were dropped)."""
    scene = synthetic_scene
    base = next(iter(frames_from_scene(scene, steps=[0])))
    focal = str(scene.scenario.focal_track_id)
    i = base.track_ids.index(focal)
    stream = ComplianceStream(all_program, scene, history_steps=5)
    frames = []
    for t in range(400):  # the focal agent, and one new vehicle per frame that is seen 3 frames long
        ids = [focal] + [f"pass{j}" for j in range(max(0, t - 2), t + 1)]
        pos = np.array([base.positions[i]] + [base.positions[i] + [4.0 + (t - j), 3.0] for j in range(max(0, t - 2), t + 1)])
        frame = Frame(t, tuple(ids), ("vehicle",) * len(ids), pos, np.zeros_like(pos), base.trajectories,
                      base.probabilities)
        frames.append(frame)
        got = stream.update(frame, w=1.0)
        assert len(stream._table.ids) <= 64 + 5, t
        if t >= 390:  # long after the first prunes: still the from-scratch scores
            ref = score_from_scratch(all_program, frames, scene, focal, 5, w=1.0)
            torch.testing.assert_close(got.point_probability, ref.point_probability[0], atol=TOL, rtol=0)
            torch.testing.assert_close(got.fused, ref.fused[0], atol=TOL, rtol=0)


def test_focal_lane_program_follows_the_window(synthetic_scene, tmp_path: Path) -> None:
    """A program reading the focal lane (which depends on the focal history) still equals from scratch."""
    rules = tmp_path / "lane.resin"
    rules.write_text('distance(focal_lane) <- source("/star_map/distance/focal_lane", Density).\n'
                     'on_lane if distance(focal_lane) < 1.\n'
                     'on_lane -> target("/landscape").\n')
    frames = list(frames_from_scene(synthetic_scene, steps=range(0, 60, 7)))
    stream = ComplianceStream(str(rules), synthetic_scene, history_steps=10)
    assert stream._needs_focal_lane
    _assert_equal_to_scratch(stream, str(rules), frames, synthetic_scene)


def test_errors(synthetic_scene) -> None:
    frames = list(frames_from_scene(synthetic_scene, steps=range(3)))
    stream = ComplianceStream("all", synthetic_scene, history_steps=5)
    stream.update(frames[1])
    with pytest.raises(StreamError, match="time order"):
        stream.update(frames[0])
    f = frames[2]
    focal = stream.focal_track_id
    keep = [i for i, t in enumerate(f.track_ids) if t != focal]
    no_focal = Frame(f.timestep, tuple(f.track_ids[i] for i in keep), tuple(f.object_types[i] for i in keep),
                     f.positions[keep], f.velocities[keep], f.trajectories, f.probabilities)
    with pytest.raises(StreamError, match="focal track"):
        stream.update(no_focal)
    with pytest.raises(StreamError, match="positions"):
        Frame(0, ("a",), ("vehicle",), np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((6, 5, 2)), np.ones(6) / 6)
    with pytest.raises(StreamError, match="unique"):
        Frame(0, ("a", "a"), ("vehicle",) * 2, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((6, 5, 2)),
              np.ones(6) / 6)
    with pytest.raises(ValueError, match="history_steps"):
        ComplianceStream("all", synthetic_scene, history_steps=0)
    assert [x.timestep for x in window_frames(frames, 2)] == [1, 2]


def test_cli_replay_checks_every_frame(synthetic_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = sorted((synthetic_root / "test").iterdir())[1]
    assert tracs(["stream", "replay", str(d), "--check", "--format", "json", "--history-steps", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 110 and out["max_abs_diff_vs_scorer"] <= TOL
    assert out["p50_ms"] <= out["p99_ms"] <= out["max_ms"]
    assert tracs(["stream", "replay", str(d), "--candidates", "fan", "--num-modes", "3"]) == 0
    text = capsys.readouterr().out
    assert "per-frame latency: p50" in text and "K=3" in text


def test_a_map_file_alone_is_enough(synthetic_scene, all_program) -> None:
    """Stream on the map JSON only (no recorded scenario): the same scores as on the loaded scene."""
    map_json = next(synthetic_scene.directory.glob("log_map_archive_*.json"))
    focal = str(synthetic_scene.scenario.focal_track_id)
    frames = list(frames_from_scene(synthetic_scene, steps=range(0, 40, 3)))
    from_map = ComplianceStream(all_program, map_json, history_steps=10, focal_track_id=focal)
    from_scene = ComplianceStream(all_program, synthetic_scene, history_steps=10)
    for f in frames:
        a, b = from_map.update(f, w=1.0), from_scene.update(f, w=1.0)
        torch.testing.assert_close(a.point_probability, b.point_probability, atol=TOL, rtol=0)
        torch.testing.assert_close(a.fused, b.fused, atol=TOL, rtol=0)
    with pytest.raises(ValueError, match="focal_track_id"):
        ComplianceStream(all_program, map_json)
