"""The cold path's shortcuts give what the plain formulas give.

- ``kernels.nearest_distance`` on polygon rings (vertices shared by two edges), with skipped
  rows, against shapely; and on many centres along a path near many rings (the compiled
  kernel's block and per-centre pruning).
- ``MapFeature.nearest_edges`` (distances without selecting members or building a union)
  against the distance to the whole type's union, valid and invalid members alike.
- ``agent_states_from_scene`` (each class read on first use) against a per-track loop.
- ``AgentProbe`` distances (agents pruned per step, then per state) against all agents.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.starmap import StarMapConfig, kernels
from tracs_plugins.starmap.agent_probe import AgentProbe
from tracs_plugins.starmap.agents import AgentSet, agent_states_from_scene
from tracs_plugins.starmap.geometry import MapFeature
from tracs_plugins.starmap.members import Members
from tracs_plugins.starmap.probe_states import _States
from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS


def _rings(rng: np.random.Generator, count: int, snap: bool) -> list[np.ndarray]:
    out = []
    for _ in range(count):
        c = rng.uniform(-15, 15, 2)
        if rng.random() < 0.6:  # a lane-like strip: right boundary + reversed left boundary
            s = np.linspace(0, rng.uniform(2, 12), rng.integers(2, 6))
            strip = np.concatenate(
                [np.stack([s, 0 * s], 1), np.stack([s, 0 * s + rng.uniform(1, 4)], 1)[::-1]]
            )
            a = rng.uniform(0, np.pi)
            ring = c + strip @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        else:  # any polygon, often self-intersecting
            ring = c + rng.uniform(-4, 4, (rng.integers(3, 7), 2))
        out.append(np.round(ring) if snap else ring)
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 2.0), st.booleans())
def test_nearest_distance_on_rings_is_exact(seed: int, scale: float, skip: bool) -> None:
    rng = np.random.default_rng(seed)
    ring = _rings(rng, 1, snap=rng.random() < 0.3)[0]
    edges = np.concatenate([ring, np.roll(ring, -1, axis=0)], axis=1)
    centers = rng.uniform(ring.min(0) - 3, ring.max(0) + 3, (int(rng.integers(1, 40)), 2))
    offsets = rng.normal(0, scale, (int(rng.integers(1, 9)), 2))
    rows = rng.random(len(centers)) < 0.7 if skip else None
    got = kernels.nearest_distance(centers, offsets, edges, rows=rows)
    pts = shapely.points((centers[:, None, :] - offsets[None]).reshape(-1, 2))
    want = shapely.distance(shapely.LinearRing(ring), pts).reshape(len(centers), len(offsets))
    asked = slice(None) if rows is None else rows  # rows not asked for may hold anything
    np.testing.assert_allclose(got[asked], want[asked], atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.05, 1.5), st.booleans())
def test_nearest_distance_block_pruning_is_exact(seed: int, scale: float, snap: bool) -> None:
    """Many centres and edges (blocks of consecutive centres prune the edges, then each centre
    its own): shapely's distances, and what the unpruned minimum over every edge gives."""
    rng = np.random.default_rng(seed)
    rings = _rings(rng, int(rng.integers(3, 9)), snap)
    edges = np.concatenate([np.concatenate([r, np.roll(r, -1, axis=0)], axis=1) for r in rings])
    start = rng.uniform(-20, 20, 2)
    steps = rng.normal(0, 1.0, (int(rng.integers(300, 500)), 2))
    centers = start + np.cumsum(steps, axis=0) * 0.3  # a wandering path: consecutive centres are close
    offsets = rng.normal(0, scale, (int(rng.integers(2, 12)), 2))
    got = kernels.nearest_distance(centers, offsets, edges)
    pts = shapely.points((centers[:, None, :] - offsets[None]).reshape(-1, 2))
    boundary = shapely.union_all([shapely.LinearRing(r) for r in rings])
    want = shapely.distance(boundary, pts).reshape(len(centers), len(offsets))
    np.testing.assert_allclose(got, want, atol=1e-9)
    every = np.repeat(np.arange(len(centers)), len(edges)), np.tile(np.arange(len(edges)), len(centers))
    full = kernels._pair_d2(centers, offsets, edges, *every).reshape(len(centers), len(edges), -1)
    # end pairs take the clamped formula's own numbers, interior pairs the line distance (~1e-16 relative)
    np.testing.assert_allclose(got, np.sqrt(full.min(axis=1)), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", range(40))
def test_nearest_edges_give_the_union_distance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rings = _rings(rng, int(rng.integers(1, 8)), snap=seed % 3 == 0)
    members = Members.from_rings(np.concatenate(rings), np.array([len(r) for r in rings]))
    feature = MapFeature.area("bike_lane", members, [], 0.2)
    centers = rng.uniform(-20, 20, 2) + rng.normal(0, rng.uniform(0.1, 3), (30, 2))
    offsets = rng.normal(0, 0.3, (6, 2))
    g, rho = kernels.ball(centers)
    window = 2 * kernels._radius(offsets) + 1e-9
    near = feature.nearest_edges(g, rho, window)
    union = feature.geometry
    if near is None:  # an invalid member could be nearest: the caller takes MapFeature.local
        assert not members.usable(np.arange(members.count)).all()
        return
    pts = (centers[:, None, :] - offsets[None]).reshape(-1, 2)
    outside = ~shapely.contains_xy(union, pts[:, 0], pts[:, 1])
    got = kernels.nearest_distance(centers, offsets, near[0], ball_dg=(g, rho, near[1])).reshape(-1)
    want = shapely.distance(union, shapely.points(pts))
    np.testing.assert_allclose(got[outside], want[outside], atol=1e-9)


def _state(rng: np.random.Generator, t: int):  # noqa: ANN202
    from av2.datasets.motion_forecasting.data_schema import ObjectState

    pos = (float("nan"), 0.0) if rng.random() < 0.05 else tuple(rng.normal(0, 10, 2).tolist())
    return ObjectState(True, int(t), pos, 0.0, tuple(rng.normal(0, 3, 2).tolist()))


def _reference_agents(scene, config):  # noqa: ANN001, ANN202
    """The plain per-track loop (what the shapely baseline does)."""
    h_last = scene.num_history_steps - 1
    out = {c: [] for c in AGENT_CLASSES}
    for track in scene.scenario.tracks:
        cls = AV2_OBJECT_TYPE_TO_CLASS.get(track.object_type.value)
        if cls is None or track.track_id == scene.scenario.focal_track_id:
            continue
        observed = [s for s in track.object_states if int(s.timestep) <= h_last]
        if not observed:
            continue
        last = max(observed, key=lambda s: int(s.timestep))
        row = (*last.position[:2], *last.velocity[:2], h_last - int(last.timestep))
        if row[4] <= config.agent_max_staleness_steps and np.all(np.isfinite(row)):
            out[cls].append(row)
    return {c: np.asarray(r, dtype=np.float64).reshape(-1, 5) for c, r in out.items()}


@pytest.mark.parametrize("seed", range(30))
def test_lazy_agents_equal_a_per_track_loop(seed: int) -> None:
    from av2.datasets.motion_forecasting.data_schema import ObjectType, Track, TrackCategory

    rng = np.random.default_rng(seed)
    kinds = list(ObjectType)
    tracks = []
    for i in range(int(rng.integers(0, 14))):
        steps = rng.integers(0, 110, int(rng.integers(0, 9))).tolist()
        if rng.random() < 0.5:
            steps.sort()
        if steps and rng.random() < 0.2:
            steps.append(steps[0])  # a repeated step
        states = [_state(rng, t) for t in steps]
        tracks.append(Track(f"t{i}", states, kinds[rng.integers(len(kinds))], TrackCategory.TRACK_FRAGMENT))
    scene = SimpleNamespace(
        num_history_steps=int(rng.integers(1, 60)),
        scenario=SimpleNamespace(tracks=tracks, focal_track_id="t0"),
    )
    config = StarMapConfig(agent_max_staleness_steps=int(rng.integers(0, 20)))
    want = _reference_agents(scene, config)
    got = agent_states_from_scene(scene, config)
    for cls in AGENT_CLASSES[::-1]:  # any order of first use
        np.testing.assert_array_equal(got.last_position[cls], want[cls][:, 0:2])
        np.testing.assert_array_equal(got.last_velocity[cls], want[cls][:, 2:4])
        np.testing.assert_array_equal(got.lag_steps[cls], want[cls][:, 4])
        assert got.has(cls) == bool(len(want[cls]))


@pytest.mark.parametrize("seed", range(30))
def test_agent_pruning_keeps_the_nearest_agent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k, t, n, a = (
        int(rng.integers(1, 5)),
        int(rng.integers(1, 15)),
        int(rng.integers(1, 9)),
        int(rng.integers(1, 25)),
    )
    config = StarMapConfig(num_samples=n)
    x = rng.normal(0, rng.uniform(1, 20), (k * t, 2))
    states = _States(x, rng.normal(0, 5, (k * t, 2)), np.ones(k * t, dtype=bool), config)
    pos = rng.normal(0, 20, (a, t, 2))
    valid = rng.random((a, t)) > (0.3 if seed % 2 else -1.0)
    std = rng.uniform(0, 2, (a, t))
    z = rng.standard_normal((n, a, 2))
    r = float(rng.uniform(0, 1.5))
    probe = AgentProbe(AgentSet(pos, pos * 0, valid, std, r), states, (k, t), z, config)
    # every agent, by brute force; invalid ones never count
    cx = pos[:, :, None, 0] + std[..., None] * z.transpose(1, 0, 2)[:, None, :, 0]  # [A, T, N]
    cy = pos[:, :, None, 1] + std[..., None] * z.transpose(1, 0, 2)[:, None, :, 1]
    for p, got in ((x, probe.relation("distance")), (states.next, None)):
        q = p.reshape(k, t, 2)
        d2 = (q[None, ..., 0, None] - cx[:, None]) ** 2 + (q[None, ..., 1, None] - cy[:, None]) ** 2
        d2 = np.where(valid[:, None, :, None], d2, np.inf)
        d = np.maximum(np.sqrt(d2.min(axis=0)) - r, 0.0)
        d = np.where(np.isinf(d), config.absent_distance, d).reshape(k * t, n)
        if got is None:
            got = probe.dist_next.reshape(k * t, n)
        np.testing.assert_allclose(got, d, atol=1e-9)
