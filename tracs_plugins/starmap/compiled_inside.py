"""Compiled crossing counts: which samples lie on the other side of an area's boundary than their centre.

The inside test of :mod:`.inside_kernel` asks shapely only for the centres; this loop counts,
with orientation signs, how often the segment from a centre to each of its samples crosses
the boundary, and marks the samples whose signs are too close to call for shapely.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .compiled import _OUTER_BLOCKS, _ball, _near_reach, seg_d2

__all__ = ["inside_flips"]


@numba.njit(cache=True, nogil=True, inline="always")
def _orient(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> tuple[float, float]:
    """Orientation of p to the line ab and a bound its rounding error stays under."""
    left = (bx - ax) * (py - ay)
    right = (by - ay) * (px - ax)
    return left - right, 1e-12 * (abs(left) + abs(right))


@numba.njit(cache=True, nogil=True, inline="always")
def _crossing(
    cx: float, cy: float, px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> int:
    """Segment cp against edge ab: 1 if they cross properly, 0 if they do not meet, -1 if a sign
    is within its rounding bound where their boxes meet (a touch: only an exact test can tell)."""
    if (
        max(cx, px) < min(ax, bx)
        or max(ax, bx) < min(cx, px)
        or max(cy, py) < min(ay, by)
        or max(ay, by) < min(cy, py)
    ):
        return 0  # the boxes are apart
    o1, t1 = _orient(ax, ay, bx, by, cx, cy)
    o2, t2 = _orient(ax, ay, bx, by, px, py)
    o3, t3 = _orient(cx, cy, px, py, ax, ay)
    o4, t4 = _orient(cx, cy, px, py, bx, by)
    if abs(o1) <= t1 or abs(o2) <= t2 or abs(o3) <= t3 or abs(o4) <= t4:
        return -1
    return 1 if (o1 > 0) != (o2 > 0) and (o3 > 0) != (o4 > 0) else 0


@numba.njit(cache=True, nogil=True, inline="always")
def _flip_samples(
    centers: np.ndarray, offsets: np.ndarray, reach: np.ndarray, edges: np.ndarray, idx: np.ndarray, k: int,
    slack: float, i: int, close: np.ndarray, flips: np.ndarray, unsure: np.ndarray,
) -> None:
    """:func:`inside_flips` for centre ``i`` and its block's candidate edges ``idx[:k]``
    (``reach[s]``: how far sample s is from its centre, ``|d_s|`` plus rounding)."""
    n = offsets.shape[0]
    cx = centers[i, 0]
    cy = centers[i, 1]
    for q in range(k):
        j = idx[q]
        ax, ay, bx, by = edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
        dce = math.sqrt(seg_d2(cx, cy, ax, ay, bx, by))
        if dce > slack:
            continue
        close[i] = True
        for s in range(n):
            if dce > reach[s] or unsure[i, s]:  # the sample's segment cannot reach the edge
                continue
            hit = _crossing(cx, cy, cx - offsets[s, 0], cy - offsets[s, 1], ax, ay, bx, by)
            if hit < 0:  # a sign rounding could flip: only the exact test can tell
                unsure[i, s] = True
            elif hit > 0:
                flips[i, s] = not flips[i, s]


@numba.njit(cache=True, nogil=True)
def inside_flips(
    centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, radius: float, block: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which samples ``centers[m] - offsets[n]`` lie on the other side of the boundary than their centre.

    A sample's segment from its centre is at most ``radius`` long, so only the edges within
    ``radius`` of the centre can cross it, and the sample is inside iff its centre is and the
    segment crosses the boundary an even number of times (the edges are the rings of a valid
    polygonal area: they do not cross each other). Crossings are counted with orientation
    signs; where a sign is within its rounding bound (the segment touches a vertex or runs
    along an edge, or an end is on the boundary) the sample is marked ``unsure``, for an exact
    test by the caller.

    Returns:
        close ``[M]`` bool (some edge is within ``radius`` of the centre, give or take
        rounding: only these rows' samples can differ from their centre), flips ``[M, N]``
        and unsure ``[M, N]`` bool.
    """
    m = centers.shape[0]
    n = offsets.shape[0]
    e = edges.shape[0]
    close = np.zeros(m, dtype=np.bool_)
    flips = np.zeros((m, n), dtype=np.bool_)
    unsure = np.zeros((m, n), dtype=np.bool_)
    if e == 0:
        return close, flips, unsure
    every = np.arange(e)
    outer_idx = np.empty(e, dtype=np.intp)
    idx = np.empty(e, dtype=np.intp)
    slack = radius + 1e-9 * (1.0 + radius)  # a rounded sample may sit a little further than radius
    reach = np.empty(n)
    for s in range(n):
        reach[s] = math.sqrt(offsets[s, 0] ** 2 + offsets[s, 1] ** 2) + 1e-9 * (1.0 + radius)
    outer = block * _OUTER_BLOCKS
    for o0 in range(0, m, outer):
        o1 = min(o0 + outer, m)
        gx, gy, rho = _ball(centers, o0, o1)
        k_outer = _near_reach(gx, gy, rho, edges, every, e, slack, outer_idx)
        if k_outer == 0:
            continue
        for b0 in range(o0, o1, block):
            b1 = min(b0 + block, o1)
            gx, gy, rho = _ball(centers, b0, b1)
            k = _near_reach(gx, gy, rho, edges, outer_idx, k_outer, slack, idx)
            for i in range(b0, b1):
                _flip_samples(centers, offsets, reach, edges, idx, k, slack, i, close, flips, unsure)
    return close, flips, unsure
