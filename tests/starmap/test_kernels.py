"""Property tests: the pruned array kernels equal brute-force shapely on random geometry."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.starmap import inside_kernel, kernels, segment_kernels
from tracs_plugins.starmap.edge_arrays import boundary_edges, segments_of_lines


def _random_case(seed: int, n_edges: int, n_centers: int, n_offsets: int, scale: float):
    rng = np.random.default_rng(seed)
    line = np.cumsum(rng.normal(0, 3, (n_edges + 1, 2)), axis=0)
    edges = segments_of_lines([line])
    centers = rng.uniform(line.min(0) - 5, line.max(0) + 5, (n_centers, 2))
    offsets = rng.normal(0, scale, (n_offsets, 2))
    return line, edges, centers, offsets


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 30), st.floats(0.0, 3.0))
def test_nearest_distance_is_exact(seed: int, n_edges: int, scale: float) -> None:
    line, edges, centers, offsets = _random_case(seed, n_edges, 12, 7, scale)
    got = kernels.nearest_distance(centers, offsets, edges)
    geom = shapely.LineString(line)
    pts = shapely.points((centers[:, None, :] - offsets[None]).reshape(-1, 2))
    want = shapely.distance(geom, pts).reshape(len(centers), len(offsets))
    np.testing.assert_allclose(got, want, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 3.0))
def test_inside_is_exact(seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    poly = shapely.make_valid(shapely.Polygon(rng.uniform(-10, 10, (8, 2)))).buffer(0.5)
    centers = rng.uniform(-12, 12, (40, 2))
    offsets = rng.normal(0, scale, (5, 2))
    shapely.prepare(poly)
    got = inside_kernel.inside(poly, centers, offsets, boundary_edges(poly))
    pts = (centers[:, None, :] - offsets[None]).reshape(-1, 2)
    want = shapely.contains_xy(poly, pts[:, 0], pts[:, 1]).reshape(40, 5)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.5, 1.0, 2.0]), st.booleans())
def test_inside_is_exact_on_the_boundary(seed: int, step: float, holes: bool) -> None:
    """Snapped geometry: samples land on edges, on vertices and on the lines through them (the
    crossing count's degenerate cases, which must fall back to shapely's exact test)."""
    rng = np.random.default_rng(seed)
    parts = [shapely.Polygon(np.round(rng.uniform(-6, 6, (int(rng.integers(3, 7)), 2)))) for _ in range(3)]
    area = shapely.union_all([shapely.make_valid(p) for p in parts])
    if holes:
        area = area.difference(shapely.box(*np.round(rng.uniform(-3, 0, 2)), *np.round(rng.uniform(0, 3, 2))))
    area = shapely.multipolygons([g for g in shapely.get_parts(area) if g.geom_type == "Polygon"])
    if area.is_empty:
        return
    shapely.prepare(area)
    centers = np.round(rng.uniform(-7, 7, (60, 2)) / step) * step
    offsets = np.round(rng.normal(0, 1.0, (9, 2)) / step) * step
    offsets[0] = 0.0
    got = inside_kernel.inside(area, centers, offsets, boundary_edges(area))
    pts = (centers[:, None, :] - offsets[None]).reshape(-1, 2)
    want = shapely.contains_xy(area, pts[:, 0], pts[:, 1]).reshape(got.shape)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.25, 0.5, 1.0]), st.floats(0.0, 1.0))
def test_inside_of_a_path_is_exact(seed: int, step: float, scale: float) -> None:
    """Consecutive centres (a wandering path, snapped: links through vertices, along edges and
    ending on the boundary), tested as a chain from few exact anchors: shapely's answers."""
    rng = np.random.default_rng(seed)
    parts = [shapely.Polygon(np.round(rng.uniform(-6, 6, (int(rng.integers(3, 8)), 2)))) for _ in range(4)]
    area = shapely.union_all([shapely.make_valid(p) for p in parts])
    area = shapely.multipolygons([g for g in shapely.get_parts(area) if g.geom_type == "Polygon"])
    if area.is_empty:
        return
    shapely.prepare(area)
    moves = np.round(rng.normal(0, 1.5, (int(rng.integers(30, 200)), 2)) / step) * step
    centers = np.clip(np.cumsum(moves, axis=0), -8, 8)
    offsets = rng.normal(0, scale, (int(rng.integers(1, 6)), 2))
    got = inside_kernel.inside(area, centers, offsets, boundary_edges(area))
    pts = (centers[:, None, :] - offsets[None]).reshape(-1, 2)
    want = shapely.contains_xy(area, pts[:, 0], pts[:, 1]).reshape(got.shape)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 2.0))
def test_segment_hits_match_shapely(seed: int, scale: float) -> None:
    line, edges, centers, offsets = _random_case(seed, 10, 15, 4, scale)
    rng = np.random.default_rng(seed + 1)
    ends = centers + rng.normal(0, 4, centers.shape)
    touch, proper = segment_kernels.segment_hits(centers, ends, offsets, edges)
    within = segment_kernels.segment_distance_within(centers, ends, offsets, edges, 0.3)
    geom = shapely.LineString(line)
    for m in range(len(centers)):
        for n in range(len(offsets)):
            seg = shapely.LineString([centers[m] - offsets[n], ends[m] - offsets[n]])
            assert touch[m, n] == seg.intersects(geom)
            # a proper crossing of some edge is shapely's crosses of the segment with that edge
            crosses_any = any(seg.crosses(shapely.LineString([e[:2], e[2:]])) for e in edges)
            assert proper[m, n] == crosses_any
            assert within[m, n] == (seg.distance(geom) <= 0.3)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 2.0))
def test_nearest_tangent_matches_brute_force(seed: int, scale: float) -> None:
    line, edges, centers, offsets = _random_case(seed, 12, 10, 5, scale)
    got = kernels.nearest_tangent(centers, offsets, edges)
    unit = (edges[:, 2:] - edges[:, :2]) / np.linalg.norm(edges[:, 2:] - edges[:, :2], axis=1, keepdims=True)
    segs = shapely.linestrings(edges.reshape(-1, 2, 2))
    for m in range(len(centers)):
        for n in range(len(offsets)):
            d = shapely.distance(segs, shapely.Point(centers[m] - offsets[n]))
            t = unit[d <= d.min() + kernels.TIE_EPS].sum(0)
            want = t / np.linalg.norm(t) if np.linalg.norm(t) > 1e-9 else np.zeros(2)
            np.testing.assert_allclose(got[m, n], want, atol=1e-9)


def test_tangent_at_a_vertex_is_the_bisector() -> None:
    edges = segments_of_lines([np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])])
    got = kernels.nearest_tangent(
        np.array([[12.0, -2.0]]), np.zeros((1, 2)), edges
    )  # nearest point: the corner
    np.testing.assert_allclose(got[0, 0], [np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


def test_opposite_overlapping_copies_cancel() -> None:
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    edges = segments_of_lines([a, a[::-1]])
    got = kernels.nearest_tangent(np.array([[5.0, 1.0]]), np.zeros((1, 2)), edges)
    np.testing.assert_allclose(got, 0.0)
