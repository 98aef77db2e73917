"""Compiled per-sample loops (numba) for the kernels whose NumPy form is mostly call overhead.

A state of a candidate trajectory has a handful of edges near it and N = 32 samples: a NumPy
pair path spends most of its time on the few hundred array calls that find, classify and
gather those pairs, not on the arithmetic. Here the same exact pruning runs as one compiled
loop over balls of states, states, pairs and samples (docs/starmap.md, "Compiled kernels").

This module holds the primitives they share (the point-segment distance, balls of centres,
edge pruning, boxes); the kernels are :mod:`.compiled_distance` (nearest distances),
:mod:`.compiled_inside` (crossing counts of the inside test), :mod:`.compiled_agents`
(distances to the other agents) and :mod:`.compiled_moments` (the samples' mean and std).

Every kernel gives the answers of the exact formula up to rounding (distances ~1e-16
relative; inside tests exactly shapely's, deferring the degenerate cases to it; moments
bit for bit NumPy's). numba comes with ``av2``; the compiled code is cached beside these files
(or in numba's user cache where that is read-only), so only the first use on a machine
compiles (about 10 s for all of them) and later processes load it (about 0.4 s). No kernel
is recursive: numba cannot load a cached recursive function. numba checks a cached
function against its own file only: after editing a primitive here, delete the
``__pycache__`` entries of the ``compiled_*`` modules that use it (or touch those files).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "box_of_two",
    "boxes_meeting",
    "nearest_candidates",
    "point_edge_distances",
    "seg_d2",
]


@numba.njit(cache=True, nogil=True, inline="always")
def seg_d2(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance of point p to segment ab: :func:`kernels.point_segment_d2`'s operations."""
    ux = bx - ax
    uy = by - ay
    wx = px - ax
    wy = py - ay
    den = ux * ux + uy * uy
    t = (wx * ux + wy * uy) / (den if den > 0 else 1.0)
    t = max(t, 0.0)
    t = min(t, 1.0)
    dx = wx - t * ux
    dy = wy - t * uy
    return dx * dx + dy * dy


#: consecutive centres per outer ball (six inner blocks): one mode's 60 AV2 steps
_OUTER_BLOCKS = 6


@numba.njit(cache=True, nogil=True, inline="always")
def _ball(centers: np.ndarray, b0: int, b1: int) -> tuple[float, float, float]:
    """Centroid and radius of centres ``b0:b1`` (the radius grown for rounding: bounds stay conservative)."""
    gx = 0.0
    gy = 0.0
    for i in range(b0, b1):
        gx += centers[i, 0]
        gy += centers[i, 1]
    gx /= b1 - b0
    gy /= b1 - b0
    rho = 0.0
    for i in range(b0, b1):
        rho = max(rho, math.sqrt((centers[i, 0] - gx) ** 2 + (centers[i, 1] - gy) ** 2))
    return gx, gy, rho + 1e-9 * (1.0 + rho)


@numba.njit(cache=True, nogil=True)
def _near_min(
    gx: float, gy: float, rho: float, edges: np.ndarray, cand: np.ndarray, count: int, window: float,
    dist: np.ndarray, out: np.ndarray,
) -> int:
    """Of the ``count`` edges ``cand``, into ``out``: those that can be within ``window`` of the
    nearest edge of a centre in the ball (g, rho), i.e. ``d(g, e) - rho <= min d(g, .) + rho +
    window`` (a centre c of the ball has ``d(c, e) >= d(g, e) - rho`` and ``dmin(c) <= d(g, e') +
    rho``; every centre's nearest edge passes). ``dist``: scratch. Returns how many."""
    low = np.inf
    for q in range(count):
        j = cand[q]
        d = math.sqrt(seg_d2(gx, gy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]))
        dist[q] = d
        low = min(low, d)
    limit = low + 2.0 * rho + window + 1e-9 * (1.0 + low)
    k = 0
    for q in range(count):
        if dist[q] <= limit:
            out[k] = cand[q]
            k += 1
    return k


@numba.njit(cache=True, nogil=True)
def _near_reach(
    gx: float, gy: float, rho: float, edges: np.ndarray, cand: np.ndarray, count: int, reach: float, out: np.ndarray
) -> int:
    """Of the ``count`` edges ``cand``, into ``out``: those within ``reach`` of some centre of the
    ball (g, rho) can be (``d(g, e) - rho <= reach``). Returns how many."""
    limit = reach + rho + 1e-9 * (1.0 + reach)
    k = 0
    for q in range(count):
        j = cand[q]
        if math.sqrt(seg_d2(gx, gy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])) <= limit:
            out[k] = j
            k += 1
    return k


@numba.njit(cache=True, nogil=True)
def point_edge_distances(px: float, py: float, edges: np.ndarray) -> np.ndarray:
    """``[E]`` distance of one point to each edge (a ball's centroid to every edge of a type)."""
    out = np.empty(edges.shape[0])
    for j in range(edges.shape[0]):
        out[j] = math.sqrt(seg_d2(px, py, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]))
    return out


@numba.njit(cache=True, nogil=True)
def nearest_candidates(
    gx: float, gy: float, rho: float, window: float, edges: np.ndarray, owner: np.ndarray, members: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ring edges that can be nearest to a sample of a centre in the ball (g, rho): indices
    ``[k]`` with ``d(g, e) - rho <= min d(g, .) + rho + window``, their distances to g, and the
    sorted members owning them (``owner``: each edge's member, of ``members``)."""
    e = edges.shape[0]
    dg = point_edge_distances(gx, gy, edges)
    limit = dg.min() + rho + window if e else 0.0
    keep = np.empty(e, dtype=np.intp)
    k = 0
    which = np.zeros(members, dtype=np.bool_)
    for j in range(e):
        if dg[j] - rho <= limit:
            keep[k] = j
            k += 1
            which[owner[j]] = True
    kept = keep[:k].copy()
    return kept, dg[kept], np.nonzero(which)[0]


@numba.njit(cache=True, nogil=True)
def boxes_meeting(bounds: np.ndarray, lx: float, ly: float, hx: float, hy: float) -> np.ndarray:
    """Indices of the boxes ``bounds [P, 4]`` (xmin, ymin, xmax, ymax) that meet ``[lx, hx] x [ly, hy]``."""
    out = np.empty(bounds.shape[0], dtype=np.intp)
    k = 0
    for i in range(bounds.shape[0]):
        if bounds[i, 0] <= hx and bounds[i, 1] <= hy and bounds[i, 2] >= lx and bounds[i, 3] >= ly:
            out[k] = i
            k += 1
    return out[:k].copy()


@numba.njit(cache=True, nogil=True)
def box_of_two(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of the points ``a [M, 2]`` and ``b [M, 2]`` together."""
    x0 = np.inf
    y0 = np.inf
    x1 = -np.inf
    y1 = -np.inf
    for i in range(a.shape[0]):
        x0 = min(x0, a[i, 0])
        y0 = min(y0, a[i, 1])
        x1 = max(x1, a[i, 0])
        y1 = max(y1, a[i, 1])
    for i in range(b.shape[0]):
        x0 = min(x0, b[i, 0])
        y0 = min(y0, b[i, 1])
        x1 = max(x1, b[i, 0])
        y1 = max(y1, b[i, 1])
    return x0, y0, x1, y1
