"""Compiled nearest distances of every sample point ``c - d_n`` to the edges of a feature type.

The hottest kernel of a scene (``distance``, ``approaches``, ``over`` of lines): the edges
are pruned per ball of consecutive centres and per centre with the primitives of
:mod:`.compiled`, and the survivors are measured sample by sample in one loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .compiled import _OUTER_BLOCKS, _ball, _near_min, seg_d2

__all__ = ["nearest_distance_blocks"]


@numba.njit(cache=True, nogil=True, inline="always")
def _pair_samples(
    cx: float, cy: float, ax: float, ay: float, bx: float, by: float, ox: np.ndarray, oy: np.ndarray,
    radius: float, best: np.ndarray,
) -> None:
    """``best[s] = min(best[s], |(c - d_s) - ab|^2)`` over the samples, by the pair's class.

    A sample's projection parameter on ab is within ``R / |u|`` of its centre's ``t0``: if that
    keeps every sample's nearest point at an end, the distance is the point distance to that end
    (the clamped formula with t = 0 or 1: the same numbers); if it keeps it inside the segment,
    the distance to the line ``|n x w|`` (~1e-16 relative from the clamped formula, no division
    or clamp per sample); else the clamped formula.
    """
    ux = bx - ax
    uy = by - ay
    den = ux * ux + uy * uy
    n = ox.shape[0]
    if den > 0:
        length = math.sqrt(den)
        t0 = ((cx - ax) * ux + (cy - ay) * uy) / den
        slack = radius / length
        if t0 + slack <= 0.0:
            mode = 1
        elif t0 - slack >= 1.0:
            mode = 2
        elif t0 - slack >= 0.0 and t0 + slack <= 1.0:
            mode = 0
        else:
            mode = 3
    else:
        mode = 1  # a point: the clamped formula's t is 0
    if mode == 0:
        nx = ux / length
        ny = uy / length
        for s in range(n):
            q = nx * ((cy - oy[s]) - ay) - ny * ((cx - ox[s]) - ax)
            best[s] = min(best[s], q * q)
    elif mode == 1:
        for s in range(n):
            wx = (cx - ox[s]) - ax
            wy = (cy - oy[s]) - ay
            best[s] = min(best[s], wx * wx + wy * wy)
    elif mode == 2:
        for s in range(n):
            wx = (cx - ox[s]) - bx
            wy = (cy - oy[s]) - by
            best[s] = min(best[s], wx * wx + wy * wy)
    else:
        for s in range(n):
            wx = (cx - ox[s]) - ax
            wy = (cy - oy[s]) - ay
            t = min(max((wx * ux + wy * uy) / den, 0.0), 1.0)
            dx = wx - t * ux
            dy = wy - t * uy
            best[s] = min(best[s], dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True)
def nearest_distance_blocks(
    centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, ask: np.ndarray, radius: float, block: int
) -> np.ndarray:
    """``[M, N]`` distance of ``centers[m] - offsets[n]`` to the nearest of ``edges [E, 4]`` (0 where not ``ask``).

    Exact pruning as :func:`kernels.near_pairs`, in three levels: the edges that can be within
    ``window`` of a centre's nearest edge for a ball of ``_OUTER_BLOCKS * block`` consecutive
    centres (:func:`_near_min`), of those for each block of ``block`` centres, and of those per
    centre (``d(c, e) <= dmin(c) + window``, compared in squares), which are measured sample by
    sample (:func:`_pair_samples`; ``window`` = 2R + slack: a sample moves at most R =
    ``radius``, the largest offset, from its centre).
    """
    window = 2.0 * radius + 1e-9
    m = centers.shape[0]
    n = offsets.shape[0]
    e = edges.shape[0]
    out = np.zeros((m, n))
    if e == 0:
        return out
    every = np.arange(e)
    outer_idx = np.empty(e, dtype=np.intp)
    idx = np.empty(e, dtype=np.intp)
    dist = np.empty(e)
    dc = np.empty(e)
    best = np.empty(n)
    ox = np.ascontiguousarray(offsets[:, 0])  # (separate columns: the sample loop vectorises)
    oy = np.ascontiguousarray(offsets[:, 1])
    outer = block * _OUTER_BLOCKS
    for o0 in range(0, m, outer):
        o1 = min(o0 + outer, m)
        if not ask[o0:o1].any():
            continue
        gx, gy, rho = _ball(centers, o0, o1)
        k_outer = _near_min(gx, gy, rho, edges, every, e, window, dist, outer_idx)
        for b0 in range(o0, o1, block):
            b1 = min(b0 + block, o1)
            if not ask[b0:b1].any():
                continue
            gx, gy, rho = _ball(centers, b0, b1)
            k = _near_min(gx, gy, rho, edges, outer_idx, k_outer, window, dist, idx)
            for i in range(b0, b1):
                if not ask[i]:
                    continue
                cx = centers[i, 0]
                cy = centers[i, 1]
                dmin2 = np.inf
                for q in range(k):
                    j = idx[q]
                    dc[q] = seg_d2(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])
                    dmin2 = min(dmin2, dc[q])
                reach = math.sqrt(dmin2) + window
                reach *= reach  # (the window's slack covers the rounding of the squares)
                best[:] = np.inf
                for q in range(k):
                    if dc[q] > reach:
                        continue
                    j = idx[q]
                    _pair_samples(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3], ox, oy, radius, best)
                for s in range(n):
                    out[i, s] = math.sqrt(best[s])
    return out
