"""SUMO's front positions moved to the body centre AV2 tracks use."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point

from tracs_plugins.sim.demand import LENGTH_M
from tracs_plugins.sim.simulate import Trajectories, fronts_to_centres


def _traj(x: np.ndarray, y: np.ndarray, heading: np.ndarray, valid: np.ndarray) -> Trajectories:
    a, s = x.shape
    return Trajectories(np.array([f"a{i}" for i in range(a)], dtype=object), x, y, heading.astype(np.float32),
                        np.ones((a, s), np.float32), np.zeros((a, s), np.int32), np.array(["l"], dtype=object),
                        valid, 0.1)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(1, 8), st.integers(0, 2**31 - 1))
def test_centre_is_half_a_length_behind_the_front_along_the_body(a: int, s: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-500, 500, (2, a, s))
    heading = rng.uniform(-np.pi, np.pi, (a, s))
    valid = rng.random((a, s)) < 0.8
    half = rng.uniform(0, 8, a)
    out = fronts_to_centres(_traj(np.where(valid, x, np.nan), np.where(valid, y, np.nan), heading, valid), half)
    dx, dy = x - out.x, y - out.y
    h = heading.astype(np.float32).astype(np.float64)
    assert np.allclose(np.hypot(dx, dy)[valid], np.broadcast_to(half[:, None], (a, s))[valid])
    # the offset points forward: front - centre is the heading's direction
    along = dx * np.cos(h) + dy * np.sin(h)
    assert np.allclose(along[valid], np.broadcast_to(half[:, None], (a, s))[valid])
    assert np.isnan(out.x[~valid]).all() and (out.valid == valid).all()
    assert np.array_equal(out.heading, heading.astype(np.float32))


def test_centre_is_the_midpoint_of_sumos_front_and_back_on_straight_lanes(episode) -> None:
    """Differential against SUMO's own geometry: on a straight normal lane the back of a vehicle is its
    length behind the front along the lane (SUMO keeps both on the lane), so the centre is the lane point
    half a length behind the front's projection."""
    traj, net = episode.traj, episode.net
    half = np.array([0.5 * LENGTH_M[c] for c in episode.agent_class])
    centres = fronts_to_centres(traj, half)
    checked = 0
    for agent in np.flatnonzero(np.isin(episode.agent_class, ["bus", "vehicle"]))[:40]:
        for step in np.flatnonzero(traj.valid[agent])[::25]:
            name = str(traj.locations[traj.location[agent, step]])
            lane = net.lanes.get(name)
            if lane is None or lane.function != "normal" or len(lane.shape) != 2:
                continue
            line = LineString(lane.shape)
            front = Point(traj.x[agent, step], traj.y[agent, step])
            pos = line.project(front)
            if line.distance(front) > 0.05 or pos < 2 * half[agent] + 0.1:  # lane-changing, or not all on it
                continue
            want = line.interpolate(pos - half[agent])
            assert np.hypot(centres.x[agent, step] - want.x, centres.y[agent, step] - want.y) < 0.02
            checked += 1
    assert checked >= 20
