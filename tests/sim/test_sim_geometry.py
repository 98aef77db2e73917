"""Polyline offsets and hulls against brute-force references."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.sim.geometry import convex_hull, dedupe, offset_polyline


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p[:, None, :] - closest, axis=-1).min(axis=1)


coords = st.floats(-100, 100, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=2, max_size=8), st.floats(-3, 3).filter(lambda d: abs(d) > 0.05))
def test_offset_keeps_distance_on_gentle_polylines(pts: list[tuple[float, float]], d: float) -> None:
    line = dedupe(np.array(pts), tol=1.0)
    if len(line) < 2:
        return
    seg = np.diff(line, axis=0)
    ang = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(ang))))
    if np.any(turn > np.deg2rad(60)):  # mitre geometry is exact only for moderate turns
        return
    off = offset_polyline(line, d)
    # endpoints sit exactly |d| from the line, on the requested side
    for i, j in ((0, 1), (-1, -2)):
        a, b = (line[i], line[j]) if i == 0 else (line[j], line[i])
        assert abs(np.linalg.norm(off[i] - line[i]) - abs(d)) < 1e-6
        cross = (b - a)[0] * (off[i] - a)[1] - (b - a)[1] * (off[i] - a)[0]
        assert np.sign(cross) == np.sign(d)
    # no offset vertex is closer to the original than |d| (brute force over all segments)
    dist = _point_segment_distance(off, line[:-1], line[1:])
    assert np.all(dist >= abs(d) - 1e-6)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=3, max_size=30))
def test_hull_contains_all_points(pts: list[tuple[float, float]]) -> None:
    p = np.round(np.array(pts), 3)
    hull = convex_hull(p)
    if len(hull) < 3:
        return
    # counter-clockwise and every point on the inner side of every edge (brute force)
    a, b = hull, np.roll(hull, -1, axis=0)
    cross = (b[:, 0] - a[:, 0])[None] * (p[:, 1:2] - a[None, :, 1]) - (b[:, 1] - a[:, 1])[None] * (p[:, 0:1] - a[None, :, 0])
    assert np.all(cross >= -1e-6 * (1 + np.abs(p).max()) ** 2)
    assert {tuple(v) for v in hull.tolist()} <= {tuple(v) for v in p.tolist()}


def test_dedupe_drops_zero_length_segments() -> None:
    line = np.array([[0, 0], [0, 0], [1, 0], [1, 0.0000001], [2, 0]], dtype=float)
    assert dedupe(line).tolist() == [[0, 0], [1, 0], [2, 0]]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=6), st.integers(0, 30), st.data())
def test_signal_replay_matches_step_by_step_reference(durations: list[int], offset: int, data) -> None:
    from tracs_plugins.sim.netmodel import TlsProgram

    states = [data.draw(st.text(alphabet="rGy", min_size=3, max_size=3)) for _ in durations]
    program = TlsProgram(float(offset), np.array(durations, dtype=float), states)
    times = np.arange(0, 3 * sum(durations), 0.5)
    for link in range(3):
        expected = []
        for t in times:  # brute force: walk the phases from the start of the cycle
            pos, p = (t - offset) % sum(durations), 0
            while pos >= durations[p]:
                pos -= durations[p]
                p += 1
            expected.append(states[p][link] == "r")
        assert program.red(link, times).tolist() == expected
