"""Vectorised geometry over all K*T*N sample points: distances, inside tests, segment hits.

"Sample the points, not the map": the n-th sampled map translates a feature type by
``d_n``, which is the same as querying ``x - d_n`` against the unmoved geometry. So every
kernel takes M query *centres* and N offsets and answers for the M*N points ``c - d_n``.

Exact pruning keeps the work near O(M/B*E + M*N*C) with C the few edges near each centre:
for ``|d_n| <= R``, the distance of a sampled point to any edge differs from its centre's by
at most R, so only edges within ``min + 2R`` of the centre can be the nearest one, and only
edges within R of a centre segment can be hit by its translated copies. Candidate edges are
found per block of B consecutive centres (a ball around them) before any per-centre work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

__all__ = [
    "point_segment_d2",
    "center_edge_distance",
    "near_pairs",
    "NearPairs",
    "nearest_distance",
    "nearest_tangent",
    "vertex_directions",
    "inside",
    "segment_hits",
    "segment_distance_within",
]

_CHUNK = 1 << 21  # elements of one [M, E] block, bounds temporary memory
BLOCK = 10  # consecutive centres pruned together (60 AV2 steps = 6 blocks per mode)
TIE_EPS = 1e-6  # metres: segments this close to the nearest one count as tied (a vertex)


def point_segment_d2(px: np.ndarray, py: np.ndarray, seg: np.ndarray | tuple) -> np.ndarray:
    """Squared distance of points ``(px, py)`` to segments ``seg = (ax, ay, bx, by)`` (broadcast)."""
    ax, ay, bx, by = seg
    ux, uy = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    den = ux * ux + uy * uy
    t = np.clip((wx * ux + wy * uy) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    dx, dy = wx - t * ux, wy - t * uy
    return dx * dx + dy * dy


def _split(edges: np.ndarray) -> tuple[np.ndarray, ...]:
    return edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3]


def center_edge_distance(centers: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``[M, E]`` distance of each centre to each edge (computed in memory-bounded blocks)."""
    m, e = len(centers), len(edges)
    out = np.empty((m, e))
    step = max(1, _CHUNK // max(e, 1))
    ax, ay, bx, by = (v[None, :] for v in _split(edges))
    for i in range(0, m, step):
        c = centers[i : i + step]
        out[i : i + step] = point_segment_d2(c[:, 0:1], c[:, 1:2], (ax, ay, bx, by))
    return np.sqrt(out, out=out)


def _radius(offsets: np.ndarray) -> float:
    return float(np.sqrt((offsets**2).sum(axis=1)).max()) if len(offsets) else 0.0


def _starts(rows: np.ndarray) -> np.ndarray:
    """Indices where a sorted ``rows`` array changes value (for ``ufunc.reduceat``)."""
    return np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]]) if len(rows) else np.zeros(0, dtype=np.intp)


def _blocks(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive points in blocks of ``BLOCK``: centroids ``[nb, 2]`` and enclosing radii ``[nb]``.

    ``points`` is ``[M, P, 2]`` (P points per item, e.g. a segment's two ends); consecutive
    states of a trajectory (or of a grid row) are close, so the blocks are small.
    """
    m = len(points)
    nb = -(-m // BLOCK)
    padded = np.concatenate([points, np.repeat(points[-1:], nb * BLOCK - m, axis=0)])
    blocks = padded.reshape(nb, BLOCK * points.shape[1], 2)
    g = blocks.mean(axis=1)
    rho = np.sqrt(((blocks - g[:, None]) ** 2).sum(-1)).max(axis=1)
    return g, rho


def _expand(mask: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(item, edge) pairs, sorted by item, of every block member with each of its block's edges."""
    b, e = np.nonzero(mask)
    items = (b[:, None] * BLOCK + np.arange(BLOCK)[None]).ravel()
    cols = np.repeat(e, BLOCK)
    keep = items < m
    items, cols = items[keep], cols[keep]
    order = np.argsort(items, kind="stable")
    return items[order], cols[order]


@dataclass
class NearPairs:
    """Every (centre, edge) pair with ``d(centre, edge) <= dmin(centre) + window``, exactly.

    Attributes:
        rows, cols: the pairs, sorted by centre.
        dmin: ``[M]`` distance of each centre to its nearest edge.
    """

    rows: np.ndarray
    cols: np.ndarray
    dmin: np.ndarray


def near_pairs(centers: np.ndarray, edges: np.ndarray, window: float) -> NearPairs:
    """Candidate edges per centre, found block by block (exact: no pair that matters is lost).

    For a block with centroid g and radius rho, any member c has ``d(c, e) >= d(g, e) - rho``
    and ``dmin(c) <= min_e d(g, e) + rho``; so only edges with ``d(g, e) - rho <= min + rho +
    window`` are measured from the members.
    """
    m = len(centers)
    g, rho = _blocks(centers[:, None, :])
    dg = center_edge_distance(g, edges)  # [nb, E]
    ub = dg.min(axis=1) + rho
    rows, cols = _expand(dg - rho[:, None] <= (ub + window)[:, None], m)
    d = np.sqrt(point_segment_d2(centers[rows, 0], centers[rows, 1], tuple(v[cols] for v in _split(edges))))
    dmin = np.minimum.reduceat(d, _starts(rows))  # every centre has >= 1 pair (its block's nearest edge)
    keep = d <= dmin[rows] + window
    return NearPairs(rows[keep], cols[keep], dmin)


def _pair_d2(
    centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    px = centers[rows, 0:1] - offsets[None, :, 0]  # [P, N]
    py = centers[rows, 1:2] - offsets[None, :, 1]
    seg = tuple(v[cols, None] for v in _split(edges))
    return point_segment_d2(px, py, seg)


def nearest_distance(
    centers: np.ndarray,
    offsets: np.ndarray,
    edges: np.ndarray,
    near: NearPairs | None = None,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """``[M, N]`` distance of ``centers[m] - offsets[n]`` to the nearest edge.

    Args:
        near: ``near_pairs(centers, edges, 2 R + slack)`` if already computed.
        rows: optional ``[M]`` bool; rows outside it are left at 0 (callers skip centres
            whose answer is known, e.g. deep inside an area).
    """
    near = near_pairs(centers, edges, 2 * _radius(offsets) + 1e-9) if near is None else near
    out = np.zeros((len(centers), len(offsets)))
    r, c = near.rows, near.cols
    if rows is not None:
        keep = rows[r]
        r, c = r[keep], c[keep]
    if len(r):
        starts = _starts(r)
        out[r[starts]] = np.sqrt(np.minimum.reduceat(_pair_d2(centers, offsets, edges, r, c), starts, axis=0))
    return out


def nearest_tangent(
    centers: np.ndarray, offsets: np.ndarray, segments: np.ndarray, units: np.ndarray | None = None
) -> np.ndarray:
    """``[M, N, 2]`` unit direction of the nearest directed segment (zero if undefined).

    Where several segments are nearest within ``TIE_EPS`` (the nearest point is a shared
    vertex, or overlapping copies), their unit directions are summed and renormalised, so
    the tangent at a polyline vertex is the bisector and opposite copies cancel to zero.
    ``units`` overrides the directions (``[S, 2]``), e.g. for zero-length "segments" that
    stand for vertices (:func:`vertex_directions`).
    """
    near = near_pairs(centers, segments, 2 * _radius(offsets) + 2 * TIE_EPS)
    rows, cols = near.rows, near.cols
    starts = _starts(rows)
    d2 = _pair_d2(centers, offsets, segments, rows, cols)
    dmin = np.sqrt(np.minimum.reduceat(d2, starts, axis=0))  # [M, N]
    tie = np.sqrt(d2) <= dmin[rows] + TIE_EPS  # [P, N]
    if units is None:
        vec = segments[:, 2:] - segments[:, :2]
        unit = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    else:
        unit = units
    summed = np.add.reduceat(tie[..., None] * unit[cols, None, :], starts, axis=0)  # [M, N, 2]
    norm = np.linalg.norm(summed, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, summed / np.where(norm > 1e-9, norm, 1.0), 0.0)


def vertex_directions(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ``next(v) - v`` per vertex: ``[V, 4]`` zero-length segments at every vertex and ``[V, 2]`` units.

    Each segment's start vertex points along the segment; the last vertex of a polyline (its
    segment's end is not the next segment's start) has ``next(v) = v``: direction zero.
    """
    vec = segments[:, 2:] - segments[:, :2]
    unit = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    ends = np.ones(len(segments), dtype=bool)
    ends[:-1] = np.any(segments[1:, :2] != segments[:-1, 2:], axis=1)
    starts = segments[:, :2]
    last = segments[ends, 2:]
    pts = np.concatenate([starts, last])
    dirs = np.concatenate([unit, np.zeros((len(last), 2))])
    return np.concatenate([pts, pts], axis=1), dirs


def inside(
    prepared: Any, centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, near: NearPairs | None = None
) -> np.ndarray:
    """``[M, N]`` bool: ``centers[m] - offsets[n]`` lies in the (prepared) polygonal geometry.

    Only centres closer than the largest offset to the boundary are tested per sample;
    all other samples share their centre's answer.
    """
    n = len(offsets)
    radius = _radius(offsets)
    inc = shapely.contains_xy(prepared, centers[:, 0], centers[:, 1])
    out = np.repeat(inc[:, None], n, axis=1)
    if radius > 0:
        near = near_pairs(centers, edges, 2 * radius + 1e-9) if near is None else near
        close = near.dmin <= radius
        if close.any():
            pts = centers[close][:, None, :] - offsets[None]
            out[close] = shapely.contains_xy(prepared, pts[..., 0].ravel(), pts[..., 1].ravel()).reshape(
                -1, n
            )
    return out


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
