"""Compiled per-sample loops (numba) for the kernels whose NumPy form is mostly call overhead.

A state of a candidate trajectory has a handful of edges near it and N = 32 samples: the
NumPy pair path spends most of its time on the few hundred array calls that find, classify
and gather those pairs, not on the arithmetic. Here the same pruning and the same clamped
point-segment formula run as one compiled loop over blocks, centres, pairs and samples.

The numbers are those of :func:`kernels.point_segment_d2` evaluated the way the NumPy pair path
forms them (``p = c - d_n`` first, then ``p - a``): the minimum over a superset of the
candidate edges is exact, so only the per-pair formula decides the result, and it is the same
sequence of IEEE operations. numba comes with ``av2`` (its rendering uses it); the compiled
code is cached beside this file (or in numba's user cache where that is read-only), so only
the first call on a machine compiles (about a second).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "agent_min_distance",
    "inside_flips",
    "nearest_distance_blocks",
    "point_edge_distances",
    "sample_moments",
    "seg_d2",
    "within_blocks",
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


@numba.njit(cache=True, nogil=True)
def nearest_distance_blocks(
    centers: np.ndarray, offsets: np.ndarray, edges: np.ndarray, ask: np.ndarray, window: float, block: int
) -> np.ndarray:
    """``[M, N]`` distance of ``centers[m] - offsets[n]`` to the nearest of ``edges [E, 4]`` (0 where not ``ask``).

    Exact pruning as :func:`kernels.near_pairs`: for a block of consecutive centres (centroid
    g, radius rho) only edges with ``d(g, e) - rho <= min_e d(g, e) + rho + window`` can be
    within ``window`` of a member's nearest edge, and per centre only edges with ``d(c, e) <=
    dmin(c) + window`` are measured sample by sample (``window`` = 2R + slack: a sample moves at
    most R from its centre).
    """
    m = centers.shape[0]
    n = offsets.shape[0]
    e = edges.shape[0]
    out = np.zeros((m, n))
    if e == 0:
        return out
    dg = np.empty(e)
    dc = np.empty(e)
    idx = np.empty(e, dtype=np.intp)
    best = np.empty(n)
    ox = np.ascontiguousarray(offsets[:, 0])  # (separate columns: the sample loop vectorises)
    oy = np.ascontiguousarray(offsets[:, 1])
    for b0 in range(0, m, block):
        b1 = min(b0 + block, m)
        wanted = False
        for i in range(b0, b1):
            if ask[i]:
                wanted = True
        if not wanted:
            continue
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
        rho += 1e-9 * (1.0 + rho)  # rounding: the bounds stay conservative
        low = np.inf
        for j in range(e):
            dg[j] = math.sqrt(seg_d2(gx, gy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]))
            low = min(low, dg[j])
        limit = low + 2.0 * rho + window + 1e-9 * (1.0 + low)
        k = 0
        for j in range(e):
            if dg[j] <= limit:
                idx[k] = j
                k += 1
        for i in range(b0, b1):
            if not ask[i]:
                continue
            cx = centers[i, 0]
            cy = centers[i, 1]
            dmin = np.inf
            for q in range(k):
                j = idx[q]
                dc[q] = math.sqrt(seg_d2(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]))
                dmin = min(dmin, dc[q])
            reach = dmin + window
            best[:] = np.inf
            for q in range(k):
                if dc[q] > reach:
                    continue
                j = idx[q]
                ax = edges[j, 0]
                ay = edges[j, 1]
                bx = edges[j, 2]
                by = edges[j, 3]
                for s in range(n):
                    best[s] = min(best[s], seg_d2(cx - ox[s], cy - oy[s], ax, ay, bx, by))
            for s in range(n):
                out[i, s] = math.sqrt(best[s])
    return out


@numba.njit(cache=True, nogil=True)
def within_blocks(centers: np.ndarray, edges: np.ndarray, radius: float, block: int) -> np.ndarray:
    """``[M]`` bool: the centre is within ``radius`` of some edge (``dmin <= radius``), exactly.

    A block of consecutive centres (centroid g, radius rho) measures only the edges with
    ``d(g, e) - rho <= radius`` from its members (``d(c, e) >= d(g, e) - rho``), and a centre
    stops at its first edge within reach.
    """
    m = centers.shape[0]
    e = edges.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    if e == 0:
        return out
    idx = np.empty(e, dtype=np.intp)
    for b0 in range(0, m, block):
        b1 = min(b0 + block, m)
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
        reach = radius + rho + 1e-9 * (1.0 + rho + radius)  # rounding: the bound stays conservative
        k = 0
        for j in range(e):
            if math.sqrt(seg_d2(gx, gy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])) <= reach:
                idx[k] = j
                k += 1
        for i in range(b0, b1):
            cx = centers[i, 0]
            cy = centers[i, 1]
            for q in range(k):
                j = idx[q]
                if math.sqrt(seg_d2(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])) <= radius:
                    out[i] = True
                    break
    return out


@numba.njit(cache=True, nogil=True)
def agent_min_distance(
    states: np.ndarray,
    mu: np.ndarray,
    std: np.ndarray,
    z: np.ndarray,
    valid: np.ndarray,
    radius: float,
    absent: float,
) -> np.ndarray:
    """``[K, T, N]`` distance of state (k, t) to the nearest disc among the agents' n-th samples at step t.

    Agent a's n-th sample at step t is ``mu[a, t] + std[a, t] * z[a, n]`` (``states [K, T, 2]``,
    ``mu [A, T, 2]``, ``std [A, T]``, ``z [A, N, 2]``, ``valid [A, T]``); discs of ``radius``,
    0 inside, ``absent`` where no agent is valid at step t. Per step, only agents whose lower
    bound ``|mu - g| - rho - spread`` (g, rho: the ball of the K states; spread: the agent's
    largest sample displacement) beats the best upper bound are measured: the same pruning as
    :attr:`relations.AgentProbe._nearest`, and the same operations per sample as its NumPy path.
    """
    k_modes, t_steps = states.shape[0], states.shape[1]
    a_count, n = z.shape[0], z.shape[1]
    out = np.empty((k_modes, t_steps, n))
    zmax = np.zeros(a_count)
    for a in range(a_count):
        for s in range(n):
            zmax[a] = max(zmax[a], math.sqrt(z[a, s, 0] * z[a, s, 0] + z[a, s, 1] * z[a, s, 1]))
    dg = np.empty(a_count)
    spread = np.empty(a_count)
    keep = np.empty(a_count, dtype=np.intp)
    cx = np.empty((a_count, n))
    cy = np.empty((a_count, n))
    best = np.empty(n)
    for t in range(t_steps):
        gx = 0.0
        gy = 0.0
        for k in range(k_modes):
            gx += states[k, t, 0]
            gy += states[k, t, 1]
        gx /= k_modes
        gy /= k_modes
        rho = 0.0
        for k in range(k_modes):
            rho = max(rho, math.sqrt((states[k, t, 0] - gx) ** 2 + (states[k, t, 1] - gy) ** 2))
        upper = np.inf
        for a in range(a_count):
            if valid[a, t]:
                dg[a] = math.sqrt((mu[a, t, 0] - gx) ** 2 + (mu[a, t, 1] - gy) ** 2)
                spread[a] = std[a, t] * zmax[a]
                upper = min(upper, dg[a] + rho + spread[a])
        upper += 1e-9 * (1.0 + upper)  # rounding: the bound stays conservative
        kept = 0
        for a in range(a_count):
            if valid[a, t] and dg[a] - rho - spread[a] <= upper:
                keep[kept] = a
                for s in range(n):  # the samples' centres, as the NumPy path forms them
                    cx[kept, s] = mu[a, t, 0] + std[a, t] * z[a, s, 0]
                    cy[kept, s] = mu[a, t, 1] + std[a, t] * z[a, s, 1]
                kept += 1
        for k in range(k_modes):
            if kept == 0:
                out[k, t, :] = absent
                continue
            px = states[k, t, 0]
            py = states[k, t, 1]
            best[:] = np.inf
            for q in range(kept):
                for s in range(n):
                    dx = px - cx[q, s]
                    dy = py - cy[q, s]
                    d2 = dx * dx + dy * dy
                    if d2 < best[s]:
                        best[s] = d2
            for s in range(n):
                out[k, t, s] = max(math.sqrt(best[s]) - radius, 0.0)
    return out


@numba.njit(cache=True, nogil=True)
def sample_moments(samples: np.ndarray, ddof: int, with_std: bool) -> tuple[np.ndarray, np.ndarray]:
    """``[M]`` mean over the N samples of each row and (``with_std``) their std with ``ddof``.

    One pass per row instead of NumPy's reduce, subtract, square and reduce over ``[M, N]``
    temporaries; sums are in rank order (NumPy sums pairwise: the two differ by rounding, ~1e-16).
    """
    m, n = samples.shape
    mean = np.empty(m)
    std = np.zeros(m)
    for i in range(m):
        total = 0.0
        for s in range(n):
            total += samples[i, s]
        mu = total / n
        mean[i] = mu
        if with_std:
            sq = 0.0
            for s in range(n):
                dev = samples[i, s] - mu
                sq += dev * dev
            std[i] = math.sqrt(sq / max(n - ddof, 0))
    return mean, std


@numba.njit(cache=True, nogil=True, inline="always")
def _orient(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> tuple[float, float]:
    """Orientation of p to the line ab and a bound its rounding error stays under."""
    left = (bx - ax) * (py - ay)
    right = (by - ay) * (px - ax)
    return left - right, 1e-12 * (abs(left) + abs(right))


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
    idx = np.empty(e, dtype=np.intp)
    near = np.empty(e, dtype=np.intp)
    slack = radius + 1e-9 * (1.0 + radius)  # a rounded sample may sit a little further than radius
    for b0 in range(0, m, block):
        b1 = min(b0 + block, m)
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
        reach = slack + rho + 1e-9 * (1.0 + rho + radius)
        k = 0
        for j in range(e):
            if math.sqrt(seg_d2(gx, gy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])) <= reach:
                idx[k] = j
                k += 1
        for i in range(b0, b1):
            cx = centers[i, 0]
            cy = centers[i, 1]
            c = 0
            for q in range(k):
                j = idx[q]
                if math.sqrt(seg_d2(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3])) <= slack:
                    near[c] = j
                    c += 1
            if c == 0:
                continue
            close[i] = True
            for s in range(n):
                px = cx - offsets[s, 0]
                py = cy - offsets[s, 1]
                odd = False
                for q in range(c):
                    j = near[q]
                    ax, ay, bx, by = edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
                    o1, t1 = _orient(ax, ay, bx, by, cx, cy)
                    o2, t2 = _orient(ax, ay, bx, by, px, py)
                    o3, t3 = _orient(cx, cy, px, py, ax, ay)
                    o4, t4 = _orient(cx, cy, px, py, bx, by)
                    if abs(o1) <= t1 or abs(o2) <= t2 or abs(o3) <= t3 or abs(o4) <= t4:
                        # a sign rounding could flip: only the exact test can tell, unless the
                        # segment's and the edge's boxes are apart
                        if (
                            max(cx, px) >= min(ax, bx)
                            and max(ax, bx) >= min(cx, px)
                            and max(cy, py) >= min(ay, by)
                            and max(ay, by) >= min(cy, py)
                        ):
                            unsure[i, s] = True
                            break
                        continue
                    if (o1 > 0) != (o2 > 0) and (o3 > 0) != (o4 > 0):
                        odd = not odd
                flips[i, s] = odd
    return close, flips, unsure


@numba.njit(cache=True, nogil=True)
def point_edge_distances(px: float, py: float, edges: np.ndarray) -> np.ndarray:
    """``[E]`` distance of one point to each edge (a ball's centroid to every edge of a type)."""
    out = np.empty(edges.shape[0])
    for j in range(edges.shape[0]):
        out[j] = math.sqrt(seg_d2(px, py, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]))
    return out
