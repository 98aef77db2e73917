"""Vectorised geometry over all K*T*N sample points: distances, inside tests, segment hits.

"Sample the points, not the map": the n-th sampled map translates a feature type by
``d_n``, which is the same as querying ``x - d_n`` against the unmoved geometry. So every
kernel takes M query *centres* and N offsets and answers for the M*N points ``c - d_n``.

Exact pruning keeps the work near O(M/B*E + M*N*C) with C the few edges near each centre:
for ``|d_n| <= R``, the distance of a sampled point to any edge differs from its centre's by
at most R, so only edges within ``min + 2R`` of the centre can be the nearest one, and only
edges within R of a centre segment can be hit by its translated copies. Candidate edges are
found for a ball holding all centres, then (if many pairs remain) per block of B consecutive
centres, before any per-centre work; per-sample distances take the cheapest exact formula of
each pair (distance to the line, to an end vertex, or the clamped one).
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
    "within",
    "inside",
    "segment_hits",
    "segment_distance_within",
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
    if not len(offsets):
        return 0.0
    x, y = offsets[:, 0], offsets[:, 1]  # (per column: a reduction over a length-2 axis is slow)
    return float(np.sqrt(_MAX(x * x + y * y)))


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
    return g, rho, np.sqrt(point_segment_d2(g[0], g[1], _split(edges)))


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
    radius: float | None = None,
) -> NearPairs:
    """Candidate edges per centre (exact: no pair that matters is lost).

    For a ball (centroid g, radius rho) holding some centres, any of them, c, has
    ``d(c, e) >= d(g, e) - rho`` and ``dmin(c) <= min_e d(g, e) + rho``; so only edges with
    ``d(g, e) - rho <= min + rho + window`` are measured from its centres. The ball of all
    centres prunes first (a mode's 60 steps are usually a few metres across); when that
    leaves many pairs, balls of ``BLOCK`` consecutive centres prune further. ``ball_dg``:
    :func:`_ball` of the centres and edges, if known.

    With ``radius`` (R, the largest sample offset) the end pairs that cannot change a
    sample's minimum are dropped (:func:`_drop_redundant_ends`): ring vertices are shared by
    two edges, so near a polygon this removes about 40% of the pairs. ``dmin`` is unchanged.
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
    if radius is not None and len(rows) > m:  # some centre has several pairs
        rows, cols = _drop_redundant_ends(centers, edges, rows, cols, radius)
    return NearPairs(rows, cols, dmin)


def _end_classes(px, py, seg, radius) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """(at_a, at_b): every sample ``p - d`` (``|d| <= radius``) projects onto the start / end of the segment."""
    ax, ay, bx, by = seg
    ux, uy = bx - ax, by - ay
    den = ux * ux + uy * uy
    ok = den > 0
    t0 = ((px - ax) * ux + (py - ay) * uy) / np.where(ok, den, 1.0)
    slack = radius / np.sqrt(np.where(ok, den, 1.0))
    return ~ok | (t0 + slack <= 0.0), ok & (t0 - slack >= 1.0)


def _pair_d2(
    centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    px = centers[rows, 0:1] - offsets[None, :, 0]  # [P, N]
    py = centers[rows, 1:2] - offsets[None, :, 1]
    seg = tuple(v[cols, None] for v in _split(edges))
    return point_segment_d2(px, py, seg)


def _row_min(values: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Element-wise minimum of ``values [P, ...]`` over each run of equal, sorted ``rows``: (row ids, minima).

    The same numbers as ``np.minimum.reduceat(values, starts, axis=0)`` (a minimum is exact
    in any order), without its slow strided loop: runs of one pair are copied, and longer
    runs are folded in rank by rank.
    """
    starts = _starts(rows)
    counts = np.empty(len(starts), dtype=np.intp)
    np.subtract(starts[1:], starts[:-1], out=counts[:-1])
    counts[-1] = len(rows) - starts[-1]
    kmax = int(_MAX(counts))
    if kmax == 1:
        return rows, values
    if int(_MIN(counts)) == kmax:  # every row has as many pairs
        return rows[starts], np.minimum.reduce(values.reshape(len(starts), kmax, *values.shape[1:]), axis=1)
    out = values[starts]
    for j in range(1, kmax):
        has = (counts > j).nonzero()[0]
        out[has] = np.minimum(out[has], values[starts[has] + j])
    return rows[starts], out


def _drop_redundant_ends(
    centers: np.ndarray, edges: np.ndarray, rows: np.ndarray, cols: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """The (centre, edge) pairs, sorted by centre, without those that cannot change a sample's minimum.

    A pair whose every sample's nearest point is the same end vertex v of the edge (see
    :func:`_end_classes`) measures ``|p - v|``: the same as another such pair of the centre at
    v (polygon vertices are shared by two edges, so far from a polygon most pairs come twice),
    and never less than a pair of the centre whose edge holds v and is not at an end (that
    edge is at least as near to every sample). Both are dropped; the minima over the
    remaining pairs are the same, and every centre keeps at least one pair.
    """
    seg = tuple(v[cols] for v in _split(edges))
    at_a, at_b = _end_classes(centers[rows, 0], centers[rows, 1], seg, radius)
    end = at_a | at_b
    if np.count_nonzero(end) < 2:
        return rows, cols
    ax, ay, bx, by = seg
    vx, vy = np.where(at_a, ax, bx), np.where(at_a, ay, by)  # the vertex of each end pair
    solid = ~end
    # keys (centre, x, y) of the end pairs' vertices and of the solid pairs' two ends
    kr = np.concatenate([rows[end], rows[solid], rows[solid]])
    kx = np.concatenate([vx[end], ax[solid], bx[solid]])
    ky = np.concatenate([vy[end], ay[solid], by[solid]])
    order = np.lexsort((ky, kx, kr))
    same = (kr[order][1:] == kr[order][:-1]) & (kx[order][1:] == kx[order][:-1]) & (ky[order][1:] == ky[order][:-1])
    group = np.empty(len(order), dtype=np.intp)
    group[order] = np.concatenate([[0], np.cumsum(~same)])
    n_end = int(np.count_nonzero(end))
    end_group = group[:n_end]
    held = np.zeros(int(group.max()) + 1, dtype=bool)
    held[group[n_end:]] = True  # a solid pair of the centre holds this vertex
    first = np.zeros(len(end_group), dtype=bool)
    _, first_idx = np.unique(end_group, return_index=True)
    first[first_idx] = True  # one end pair per (centre, vertex)
    keep = np.ones(len(rows), dtype=bool)
    keep[end.nonzero()[0]] = first & ~held[end_group]
    return rows[keep], cols[keep]


def _pair_d2_classified(
    centers: np.ndarray,
    offsets: np.ndarray,
    edges: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    radius: float | None = None,
) -> np.ndarray:
    """``[P, N]`` squared distance of ``centers[rows] - offsets`` to ``edges[cols]`` (what ``_pair_d2`` gives).

    For ``|d_n| <= R`` the projection parameter of a sample moves at most ``R / |u|`` from
    its centre's ``t0``, so a pair whose ``t0`` is that far inside ``[0, 1]`` has every
    sample's nearest point in the segment's interior: its distance is the distance to the
    line, ``|n . w|`` with the unit normal n (4 array operations per sample after ``w``
    instead of ~10); a pair with ``t0 <= -R/|u|`` (or ``>= 1 + R/|u|``) has it at an end: a
    point distance. Only the remaining pairs take the general clamped formula. ``w`` is
    formed as there, ``(c - d_n) - a``, so the numbers equal the general formula's up to
    rounding (~1e-16 relative), and exactly where the edge is axis-aligned.
    """
    ax, ay, bx, by = (v[cols] for v in _split(edges))
    ux, uy = bx - ax, by - ay
    den = ux * ux + uy * uy
    cx, cy = centers[rows, 0], centers[rows, 1]
    length = np.sqrt(den)
    t0 = ((cx - ax) * ux + (cy - ay) * uy) / np.where(den > 0, den, 1.0)
    slack = (_radius(offsets) if radius is None else radius) / np.where(den > 0, length, 1.0)
    line = (den > 0) & (t0 - slack >= 0.0) & (t0 + slack <= 1.0)
    at_a = (den == 0) | (t0 + slack <= 0.0)
    at_b = (den > 0) & (t0 - slack >= 1.0)
    general = ~(line | at_a | at_b)
    if _ALL(general):
        return _pair_d2(centers, offsets, edges, rows, cols)
    wx = cx[:, None] - offsets[None, :, 0]  # [P, N]: (c - d_n) - a, as _pair_d2 forms it
    wx -= ax[:, None]
    wy = cy[:, None] - offsets[None, :, 1]
    wy -= ay[:, None]
    if _ALL(line):  # the common case: no scatter, every step in place
        wy *= (ux / length)[:, None]
        wx *= (uy / length)[:, None]
        wy -= wx  # n x w
        return np.multiply(wy, wy, out=wy)
    out = np.empty((len(rows), len(offsets)))
    for kind, sel in enumerate((line, at_a, at_b, general)):
        i = sel.nonzero()[0]
        if not len(i):
            continue
        if kind == 0:
            nx, ny = (ux[i] / length[i])[:, None], (uy[i] / length[i])[:, None]
            q = nx * wy[i] - ny * wx[i]
            out[i] = q * q
        elif kind == 1:
            out[i] = wx[i] * wx[i] + wy[i] * wy[i]
        elif kind == 2:
            px, py = wx[i] - ux[i, None], wy[i] - uy[i, None]
            out[i] = px * px + py * py
        else:
            out[i] = _pair_d2(centers, offsets, edges, rows[i], cols[i])
    return out


def nearest_distance(
    centers: np.ndarray,
    offsets: np.ndarray,
    edges: np.ndarray,
    near: NearPairs | None = None,
    rows: np.ndarray | None = None,
    around: tuple[np.ndarray, float] | None = None,
    radius: float | None = None,
    ball_dg: tuple[np.ndarray, float, np.ndarray] | None = None,
) -> np.ndarray:
    """``[M, N]`` distance of ``centers[m] - offsets[n]`` to the nearest edge.

    The edges that can be nearest to some sample are those within ``min + rho + 2R`` of the
    centres' ball (centroid g, radius rho; any centre's nearest edge is within ``d(g) + rho``
    and a sample moves at most R). When there are few centre x edge pairs,
    :func:`_table_distance` classifies them in one table (also for one or two edges: measured on
    real scenes its interior-pair shortcut is 1.5-3x faster than broadcasting the clamped
    formula over ``[M, E, N]``, which this function did before); else candidate pairs are found
    per centre (:func:`near_pairs`, in blocks) and measured pair by pair.

    Args:
        near: ``near_pairs(centers, edges, 2 R + slack)`` if already computed.
        rows: optional ``[M]`` bool; rows outside it are 0 (callers skip centres whose
            answer is known, e.g. deep inside an area) or, on the broadcast path, not
            asked for (the caller overwrites them).
        around: :func:`ball` of ``centers`` if known.
        radius: the largest ``|offsets[n]|`` if known.
        ball_dg: :func:`_ball` of ``centers`` and ``edges`` if known (centroid, radius, ``[E]``
            distances of the centroid to the edges).
    """
    m, n = len(centers), len(offsets)
    radius = _radius(offsets) if radius is None else radius
    window = 2 * radius + 1e-9
    if near is None and m and len(edges):
        if ball_dg is None:
            ball_dg = _ball(centers, edges, around)
        _, rho, dg = ball_dg
        keep = dg - rho <= _MIN(dg) + rho + window
        k = int(np.count_nonzero(keep))
        if m * k <= _DIRECT:
            return _table_distance(centers, offsets, edges[keep], window, radius, rows)
        near = near_pairs(centers, edges, window, ball_dg, radius=radius)
    near = near_pairs(centers, edges, window) if near is None else near
    out = np.zeros((m, n))
    r, c = near.rows, near.cols
    single = len(r) == m  # every centre has a pair: here exactly one, no minimum to take
    if rows is not None and not _ALL(rows):
        keep = rows[r]
        r, c = r[keep], c[keep]
    if single and len(r) == m:
        np.sqrt(_pair_d2_classified(centers, offsets, edges, r, c, radius), out=out)
    elif single and len(r):
        out[r] = np.sqrt(_pair_d2_classified(centers, offsets, edges, r, c, radius))
    elif len(r):
        ids, d2 = _row_min(_pair_d2_classified(centers, offsets, edges, r, c, radius), r)
        if len(ids) == len(out):
            np.sqrt(d2, out=out)
        else:
            out[ids] = np.sqrt(d2)
    return out


def _table_distance(
    centers: np.ndarray,
    offsets: np.ndarray,
    cand: np.ndarray,
    window: float,
    radius: float,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`nearest_distance` when every centre can be measured against each of the k candidate
    edges ``cand`` (a ``[k, M]`` table, M k small; laid out edge-major so that the reductions
    over the edges run along contiguous rows): the pairs, their classes and the per-sample
    distances in few array calls.

    The pairs are those within ``dmin + window`` of their centre (as :func:`near_pairs`), each
    classified as in :func:`_pair_d2_classified`: ``t0``, the centre's projection parameter,
    more than ``slack = R/|u|`` inside ``[0, 1]`` (every sample's nearest point is in the
    segment's interior: the distance is ``|n x w|`` with the unit direction n), beyond an end
    (a point distance) or neither (the clamped formula). A pair at an end v is dropped when
    another candidate edge of the centre has v as an end and is at no end itself (it is at
    least as near to every sample, see :func:`near_pairs`). For the interior pairs ``n x w =
    n x (c - a) - n x d_n``: one ``[k, N]`` table of ``n x d_n`` serves every centre, so a
    pair costs a gather, a subtraction and an absolute value per sample. Same numbers as the
    pair-by-pair path up to rounding (~1e-16 relative).
    """
    m, n = len(centers), len(offsets)
    k = len(cand)
    ax, ay, bx, by = cand[:, 0], cand[:, 1], cand[:, 2], cand[:, 3]
    ux, uy = bx - ax, by - ay
    den = ux * ux
    den += uy * uy
    pos = den > 0
    safe = np.where(pos, den, 1.0)
    # the tables are [k, M] (edge, centre): reductions over the edges run along rows
    uxk, uyk = ux[:, None], uy[:, None]
    wx = centers[:, 0] - ax[:, None]  # [k, M]
    wy = centers[:, 1] - ay[:, None]
    t0 = wx * uxk
    t0 += wy * uyk
    t0 /= safe[:, None]
    t = np.maximum(t0, 0.0)
    np.minimum(t, 1.0, out=t)  # np.clip(t0, 0, 1), as point_segment_d2
    dx = t * uxk
    np.subtract(wx, dx, out=dx)
    t *= uyk
    np.subtract(wy, t, out=t)
    dx *= dx
    t *= t
    dx += t
    d = dx  # squared distances: keep d <= dmin + window, in squares (the window's 1e-9 covers rounding)
    thr = np.sqrt(_MIN(d, axis=0))
    thr += window
    thr *= thr
    keep = d <= thr  # every centre keeps >= 1 pair (its nearest edge)
    if rows is not None and not _ALL(rows):
        keep &= rows
    else:
        rows = None
    length = np.sqrt(safe)
    slack = radius / length  # [k]
    if rows is None and np.count_nonzero(keep) == m:  # one pair per centre: its nearest edge
        r, c = np.arange(m), np.argmin(d, axis=0)
    else:
        r, c = keep.T.nonzero()  # the pairs (centre, edge), sorted by centre
    tp, sp = t0[c, r], slack[c]
    lo, hi = tp - sp, tp + sp
    pc = pos[c]
    line = (lo >= 0.0) & (hi <= 1.0)  # every sample projects into the segment's interior ...
    line &= hi > 0.0
    line &= lo < 1.0
    line &= pc  # ... and it is at no end (as below)
    interior = _ALL(line)
    if not interior:
        at_a = (hi <= 0.0) | ~pc
        at_b = (lo >= 1.0) & pc
        end = at_a | at_b
        general = ~(line | end)
    if not interior and _ANY(end):
        if k > 1:  # drop end pairs that another candidate edge through that end covers
            e = end.nonzero()[0]
            ex, ey = cand[:, 0::2], cand[:, 1::2]  # [edge, end]: x and y of its two ends
            same = ex[:, :, None, None] == ex[None, None]  # [i, s, j, t]: end s of i is end t of j
            same &= ey[:, :, None, None] == ey[None, None]
            # [i, s, j]: edge j has end s of edge i as an end (j = i too: harmless, as the centre is at
            # an end of edge i in every pair asked about, so edge i is not counted below)
            holds = same[..., 0] | same[..., 1]
            solid = (t0 + slack[:, None] > 0.0) & (t0 - slack[:, None] < 1.0)  # [k, M]: at no end of the edge
            solid &= pos[:, None]
            # [2k, M]: how many candidate edges through end s of edge i the centre is at no end of
            held = holds.reshape(2 * k, k).astype(np.float64) @ solid.astype(np.float64)
            ce = c[e]
            ce += ce
            ce += at_b[e]
            drop = held[ce, r[e]] > 0
            end[e[drop]] = False
            at_a &= end
            at_b &= end
        if not _ANY(end | general):  # only interior pairs are left
            r, c = r[line], c[line]
            interior = True
    nx, ny = ux / length, uy / length
    if interior:  # the common case: every pair measures to a segment's interior
        cross = wy[c, r]
        cross *= nx[c]
        cross -= wx[c, r] * ny[c]  # n x (c - a)
        table = offsets[:, 1] * nx[:, None]
        table -= offsets[:, 0] * ny[:, None]  # [k, N]: n x d_n
        vals = table[c]
        np.subtract(cross[:, None], vals, out=vals)
        np.abs(vals, out=vals)
        if len(r) == m and rows is None:  # one pair per centre
            return vals
        out = np.zeros((m, n))
        if len(r):
            ids, best = _row_min(vals, r)
            out[ids] = best
        return out
    out = np.full((m, n), np.inf)
    dxn, dyn = offsets[None, :, 0], offsets[None, :, 1]
    for kind, sel in enumerate((line, at_a, at_b, general)):
        i = sel.nonzero()[0]
        if not len(i):
            continue
        ri, ci = r[i], c[i]
        qx = wx[ci, ri][:, None] - dxn  # [P, N]: (c - a) - d_n
        qy = wy[ci, ri][:, None] - dyn
        if kind == 0:
            vals = qy * nx[ci, None]
            vals -= qx * ny[ci, None]
            np.abs(vals, out=vals)
        else:
            if kind == 2:
                qx -= ux[ci, None]
                qy -= uy[ci, None]
            elif kind == 3:
                uxc, uyc = ux[ci, None], uy[ci, None]
                tt = qx * uxc
                tt += qy * uyc
                tt /= safe[ci, None]
                np.minimum(np.maximum(tt, 0.0, out=tt), 1.0, out=tt)
                qx -= tt * uxc
                qy -= tt * uyc
            qx *= qx
            qy *= qy
            qx += qy
            vals = np.sqrt(qx, out=qx)
        ids, best = _row_min(vals, ri)
        out[ids] = np.minimum(out[ids], best)
    out[np.isinf(out)] = 0.0  # centres the caller did not ask for (``rows``)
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


def within(centers: np.ndarray, edges: np.ndarray, radius: float, ball: tuple | None = None) -> np.ndarray:
    """``[M]`` bool: the centre is within ``radius`` of some edge (``dmin <= radius``), exactly.

    Pruned like :func:`near_pairs`, but only edges that can come within ``radius`` of a
    ball of centres are measured from its members, so states far from every edge (the
    common case) cost one distance per edge. ``ball``: :func:`_ball` of the centres.
    """
    m = len(centers)
    out = np.zeros(m, dtype=bool)
    if m == 0 or len(edges) == 0:
        return out
    _, rho0, dg0 = _ball(centers, edges) if ball is None else ball
    near = dg0 - rho0 <= radius + 1e-9  # d(c, e) >= d(g, e) - rho
    if not _ANY(near):
        return out
    cand = near.nonzero()[0]
    if m * len(cand) <= _DIRECT:  # a [k, M] table (reduced along its rows)
        seg = tuple(v[:, None] for v in _split(edges[cand]))
        return _ANY(np.sqrt(point_segment_d2(centers[:, 0], centers[:, 1], seg)) <= radius, axis=0)
    rows, cols, direct = _candidates(centers, edges, near, lambda dg, rho: dg - rho[:, None] <= radius + 1e-9)
    if len(rows):
        d = np.sqrt(
            point_segment_d2(centers[rows, 0], centers[rows, 1], tuple(v[cols] for v in _split(edges)))
        )
        if direct:
            return _ANY((d <= radius).reshape(m, -1), axis=1)
        out[rows[d <= radius]] = True
    return out


def inside(
    prepared: Any,
    centers: np.ndarray,
    offsets: np.ndarray,
    edges: np.ndarray,
    near: NearPairs | None = None,
    radius: float | None = None,
    around: tuple[np.ndarray, float] | None = None,
    shared: bool = False,
) -> np.ndarray:
    """``[M, N]`` bool: ``centers[m] - offsets[n]`` lies in the (prepared) polygonal geometry.

    Only centres closer than the largest offset to the boundary are tested per sample;
    all other samples share their centre's answer. ``near`` (pairs with ``dmin``) is used
    when given; else :func:`within` finds those centres. ``radius`` (the largest offset)
    and ``around`` (the centres' :func:`ball`) are computed if not given. ``shared``: when
    every sample shares its centre's answer, return it as ``[M, 1]`` (it broadcasts).
    """
    n = len(offsets)
    cols = 1 if shared else n
    radius = _radius(offsets) if radius is None else radius
    ball = _ball(centers, edges, around) if near is None and len(centers) and len(edges) else None
    if ball is not None and _MIN(ball[2]) - ball[1] > radius + 1e-9:
        # no edge comes within rho + R of the centroid: every sample shares its answer
        g = ball[0]
        return np.full((len(centers), cols), bool(shapely.contains_xy(prepared, g[0], g[1])))
    inc = shapely.contains_xy(prepared, centers[:, 0], centers[:, 1])
    if radius > 0:
        close = near.dmin <= radius if near is not None else within(centers, edges, radius, ball)
        if _ANY(close):
            out = inc[:, None].repeat(n, axis=1)
            pts = centers[close][:, None, :] - offsets[None]
            out[close] = shapely.contains_xy(prepared, pts[..., 0].ravel(), pts[..., 1].ravel()).reshape(
                -1, n
            )
            return out
    return inc[:, None] if shared else inc[:, None].repeat(n, axis=1)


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
