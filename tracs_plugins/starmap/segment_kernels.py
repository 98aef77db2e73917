"""Step segments against edges: does the translated segment ``(a - d_n, b - d_n)`` meet or cross one.

The ``intersects``, ``crosses`` and ``faces`` relations ask this of a state's step or
look-ahead segment; only the (segment, edge) pairs that the translated copies can bring
close (block-pruned as in :mod:`.kernels`) are tested, by orientation signs.
"""

from __future__ import annotations

import numpy as np

from .kernels import _blocks, _expand, _radius, _split, center_edge_distance, point_segment_d2

__all__ = ["segment_hits", "segment_distance_within"]


def _orient_hits(ax, ay, bx, by, cx, cy, dx, dy) -> tuple[np.ndarray, np.ndarray]:
    """(touch, proper) intersection of segments ab and cd by orientation signs."""
    o1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    o2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    o3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    o4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0)
    if np.any(collinear):  # collinear: overlap iff the projections overlap
        overlap = (np.minimum(ax, bx) <= np.maximum(cx, dx)) & (np.minimum(cx, dx) <= np.maximum(ax, bx))
        overlap &= (np.minimum(ay, by) <= np.maximum(cy, dy)) & (np.minimum(cy, dy) <= np.maximum(ay, by))
        touch = np.where(collinear, overlap, touch)
    return touch, proper


def _segment_pairs(
    a: np.ndarray, b: np.ndarray, offsets: np.ndarray, edges: np.ndarray, reach: float
) -> tuple:
    """(segment, edge) pairs that translated copies of segment a->b can bring within ``reach``."""
    limit = _radius(offsets) + reach + 1e-9
    g, rho = _blocks(np.stack([a, b], axis=1))  # a block's ball holds all its segments
    dg = center_edge_distance(g, edges)
    rows, cols = _expand(dg - rho[:, None] <= limit, len(a))
    if not len(rows):
        return rows, cols
    sa, sb = a[rows], b[rows]
    cx, cy, dx, dy = (v[cols] for v in _split(edges))
    d2 = np.minimum.reduce(
        [
            point_segment_d2(sa[:, 0], sa[:, 1], (cx, cy, dx, dy)),
            point_segment_d2(sb[:, 0], sb[:, 1], (cx, cy, dx, dy)),
            point_segment_d2(cx, cy, (sa[:, 0], sa[:, 1], sb[:, 0], sb[:, 1])),
            point_segment_d2(dx, dy, (sa[:, 0], sa[:, 1], sb[:, 0], sb[:, 1])),
        ]
    )
    touch, _ = _orient_hits(sa[:, 0], sa[:, 1], sb[:, 0], sb[:, 1], cx, cy, dx, dy)
    keep = touch | (d2 <= limit * limit)
    return rows[keep], cols[keep]


def segment_hits(
    a: np.ndarray, b: np.ndarray, offsets: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``[M, N]`` (touch, proper): translated segment ``(a-d_n, b-d_n)`` meets / properly crosses some edge."""
    m, n = len(a), len(offsets)
    touch = np.zeros((m, n), dtype=bool)
    proper = np.zeros((m, n), dtype=bool)
    if m == 0 or len(edges) == 0:
        return touch, proper
    rows, cols = _segment_pairs(a, b, offsets, edges, 0.0)
    if not len(rows):
        return touch, proper
    ax = a[rows, 0:1] - offsets[None, :, 0]
    ay = a[rows, 1:2] - offsets[None, :, 1]
    bx = b[rows, 0:1] - offsets[None, :, 0]
    by = b[rows, 1:2] - offsets[None, :, 1]
    cx, cy, dx, dy = (v[cols, None] for v in _split(edges))
    t, p = _orient_hits(ax, ay, bx, by, cx, cy, dx, dy)
    _any_into(touch, rows, t)
    _any_into(proper, rows, p)
    return touch, proper


def segment_distance_within(
    a: np.ndarray, b: np.ndarray, offsets: np.ndarray, edges: np.ndarray, tol: float
) -> np.ndarray:
    """``[M, N]`` bool: translated segment ``(a-d_n, b-d_n)`` comes within ``tol`` of some edge."""
    m, n = len(a), len(offsets)
    out = np.zeros((m, n), dtype=bool)
    if m == 0 or len(edges) == 0:
        return out
    rows, cols = _segment_pairs(a, b, offsets, edges, tol)
    if not len(rows):
        return out
    ax = a[rows, 0:1] - offsets[None, :, 0]
    ay = a[rows, 1:2] - offsets[None, :, 1]
    bx = b[rows, 0:1] - offsets[None, :, 0]
    by = b[rows, 1:2] - offsets[None, :, 1]
    cx, cy, dx, dy = (v[cols, None] for v in _split(edges))
    d2 = np.minimum.reduce(
        [
            point_segment_d2(ax, ay, (cx, cy, dx, dy)),
            point_segment_d2(bx, by, (cx, cy, dx, dy)),
            point_segment_d2(cx, cy, (ax, ay, bx, by)),
            point_segment_d2(dx, dy, (ax, ay, bx, by)),
        ]
    )
    t, _ = _orient_hits(ax, ay, bx, by, cx, cy, dx, dy)
    _any_into(out, rows, t | (d2 <= tol * tol))
    return out


def _any_into(out: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """``out[r] |= any(values[rows == r])`` for row-sorted ``rows`` (one reduceat, no Python loop)."""
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    out[rows[starts]] |= np.logical_or.reduceat(values, starts, axis=0)
