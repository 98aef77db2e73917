"""Vectorised geometry over all K*T*N sample points: the pruning, nearest distances and tangents.

"Sample the points, not the map": the n-th sampled map translates a feature type by
``d_n``, which is the same as querying ``x - d_n`` against the unmoved geometry. So every
kernel takes M query *centres* and N offsets and answers for the M*N points ``c - d_n``.

Exact pruning keeps the work near O(M/B*E + M*N*C) with C the few edges near each centre:
for ``|d_n| <= R``, the distance of a sampled point to any edge differs from its centre's by
at most R, so only edges within ``min + 2R`` of the centre can be the nearest one, and only
edges within R of a centre segment can be hit by its translated copies. Candidate edges are
found for a ball holding all centres, then (if many pairs remain) per block of B consecutive
centres, before any per-centre work. Nearest distances, the hottest of them, run as one
compiled loop (:mod:`compiled`); the rest are NumPy array calls.
The inside tests (:mod:`.inside_kernel`) and segment hits (:mod:`.segment_kernels`) use
the same pruning, from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import compiled, compiled_distance

__all__ = [
    "point_segment_d2",
    "center_edge_distance",
    "near_pairs",
    "NearPairs",
    "nearest_distance",
    "nearest_tangent",
    "vertex_directions",
]

_CHUNK = 1 << 21  # elements of one [M, E] block, bounds temporary memory
BLOCK = 10  # consecutive centres pruned together (60 AV2 steps = 6 blocks per mode)
TIE_EPS = 1e-6  # metres: segments this close to the nearest one count as tied (a vertex)

# The ufuncs' own reductions: what ndarray.min/max/sum/any/all call, without their Python
# wrappers (the cold path of a scene is a few hundred small array calls, so the wrappers
# were a noticeable share of it). Same numbers.
_MIN, _MAX, _SUM = np.minimum.reduce, np.maximum.reduce, np.add.reduce
_ANY, _ALL = np.logical_or.reduce, np.logical_and.reduce


def point_segment_d2(px: np.ndarray, py: np.ndarray, seg: np.ndarray | tuple) -> np.ndarray:
    """Squared distance of points ``(px, py)`` to segments ``seg = (ax, ay, bx, by)`` (broadcast)."""
    ax, ay, bx, by = seg
    ux, uy = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    den = ux * ux + uy * uy
    t = (wx * ux + wy * uy) / np.where(den > 0, den, 1.0)
    t = np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)  # np.clip(t, 0, 1)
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
    """The largest ``|d_n|`` (``hypot``: offsets of 1e-200 m square to 0, and a radius of 0 would
    let every sample share its state's answer, wrong for a state exactly on a boundary)."""
    if not len(offsets):
        return 0.0
    x, y = offsets[:, 0], offsets[:, 1]  # (per column: a reduction over a length-2 axis is slow)
    return float(_MAX(np.hypot(x, y)))


def _starts(rows: np.ndarray) -> np.ndarray:
    """Indices where a sorted ``rows`` array changes value (for ``ufunc.reduceat``)."""
    if not len(rows):
        return np.zeros(0, dtype=np.intp)
    change = np.empty(len(rows), dtype=bool)
    change[0] = True
    np.not_equal(rows[1:], rows[:-1], out=change[1:])
    return change.nonzero()[0]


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


_DIRECT = 8192  # centre x edge pairs measured directly, without blocks


def ball(centers: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid g and radius rho of a ball holding all ``centers``."""
    x, y = centers[:, 0], centers[:, 1]  # (per column: a reduction over a length-2 axis is slow)
    m = len(centers)
    g = np.array([_SUM(x) / m, _SUM(y) / m])
    dx, dy = x - g[0], y - g[1]
    dx *= dx
    dy *= dy
    dx += dy
    return g, float(np.sqrt(_MAX(dx)))


def _ball(
    centers: np.ndarray, edges: np.ndarray, around: tuple[np.ndarray, float] | None = None
) -> tuple[np.ndarray, float, np.ndarray]:
    """Centroid g and radius rho of all centres (``around`` if known), and ``[E]`` distances of g to the edges."""
    g, rho = ball(centers) if around is None else around
    return g, rho, compiled.point_edge_distances(float(g[0]), float(g[1]), np.ascontiguousarray(edges, dtype=np.float64))


def _candidates(
    centers: np.ndarray, edges: np.ndarray, keep_ball: np.ndarray, keep_block: Any
) -> tuple[np.ndarray, np.ndarray, bool]:
    """(centre, edge) pairs, sorted by centre: every centre with every edge of ``keep_ball``
    when that is few pairs (then ``direct``), else block-pruned by ``keep_block(dg, rho)``."""
    m = len(centers)
    cand = keep_ball.nonzero()[0]
    k = len(cand)
    if m * k <= _DIRECT:
        return np.arange(m).repeat(k), cand[None].repeat(m, axis=0).ravel(), True
    g, rho = _blocks(centers[:, None, :])
    rows, cols = _expand(keep_block(center_edge_distance(g, edges[cand]), rho), m)
    return rows, cand[cols], False


def near_pairs(
    centers: np.ndarray,
    edges: np.ndarray,
    window: float,
    ball_dg: tuple | None = None,
) -> NearPairs:
    """Candidate edges per centre (exact: no pair that matters is lost).

    For a ball (centroid g, radius rho) holding some centres, any of them, c, has
    ``d(c, e) >= d(g, e) - rho`` and ``dmin(c) <= min_e d(g, e) + rho``; so only edges with
    ``d(g, e) - rho <= min + rho + window`` are measured from its centres. The ball of all
    centres prunes first (a mode's 60 steps are usually a few metres across); when that
    leaves many pairs, balls of ``BLOCK`` consecutive centres prune further. ``ball_dg``:
    :func:`_ball` of the centres and edges, if known.
    """
    m = len(centers)
    _, rho0, dg0 = _ball(centers, edges) if ball_dg is None else ball_dg

    def keep_block(dg: np.ndarray, rho: np.ndarray) -> np.ndarray:
        return dg - rho[:, None] <= (_MIN(dg, axis=1) + rho + window)[:, None]

    keep_ball = dg0 - rho0 <= _MIN(dg0) + rho0 + window
    cand = keep_ball.nonzero()[0]
    k = len(cand)
    if m * k <= _DIRECT:  # every centre against every candidate: an [M, k] table, no gathers
        seg = tuple(v[None] for v in _split(edges[cand]))
        d = np.sqrt(point_segment_d2(centers[:, 0:1], centers[:, 1:2], seg))
        dmin = _MIN(d, axis=1)
        keep = d <= (dmin + window)[:, None]
        rows, local = keep.nonzero()
        cols = cand[local]
    else:
        rows, cols, _ = _candidates(centers, edges, keep_ball, keep_block)
        seg = tuple(v[cols] for v in _split(edges))
        d = np.sqrt(point_segment_d2(centers[rows, 0], centers[rows, 1], seg))
        dmin = np.minimum.reduceat(d, _starts(rows))  # every centre has >= 1 pair (its block's nearest edge)
        keep = d <= dmin[rows] + window
        rows, cols = rows[keep], cols[keep]
    return NearPairs(rows, cols, dmin)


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
    rows: np.ndarray | None = None,
    around: tuple[np.ndarray, float] | None = None,
    radius: float | None = None,
    ball_dg: tuple[np.ndarray, float, np.ndarray] | None = None,
) -> np.ndarray:
    """``[M, N]`` distance of ``centers[m] - offsets[n]`` to the nearest edge.

    The edges that can be nearest to some sample are those within ``min + rho + 2R`` of the
    centres' ball (centroid g, radius rho; any centre's nearest edge is within ``d(g) + rho``
    and a sample moves at most R); :func:`compiled_distance.nearest_distance_blocks` prunes them further
    per block of ``BLOCK`` consecutive centres and per centre, and measures the rest sample by
    sample with the clamped point-segment formula. (It replaced a NumPy pair path that found,
    classified and gathered the pairs in a few hundred array calls per type: 5x slower on
    real scenes, the arithmetic being a small part of it.)

    Args:
        rows: optional ``[M]`` bool; rows outside it are 0 (callers skip centres whose
            answer is known, e.g. deep inside an area).
        around: :func:`ball` of ``centers`` if known.
        radius: the largest ``|offsets[n]|`` if known.
        ball_dg: :func:`_ball` of ``centers`` and ``edges`` if known (centroid, radius, ``[E]``
            distances of the centroid to the edges).
    """
    m, n = len(centers), len(offsets)
    if not (m and n and len(edges)):
        return np.zeros((m, n))
    radius = _radius(offsets) if radius is None else radius
    window = 2 * radius + 1e-9
    if ball_dg is None:
        ball_dg = _ball(centers, edges, around)
    _, rho, dg = ball_dg
    keep = dg - rho <= _MIN(dg) + rho + window
    near = edges if _ALL(keep) else edges[keep]
    ask = np.ones(m, dtype=bool) if rows is None else np.ascontiguousarray(rows, dtype=bool)
    return compiled_distance.nearest_distance_blocks(
        np.ascontiguousarray(centers, dtype=np.float64),
        np.ascontiguousarray(offsets, dtype=np.float64),
        np.ascontiguousarray(near, dtype=np.float64),
        ask,
        float(radius),
        BLOCK,
    )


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


