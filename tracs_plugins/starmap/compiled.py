"""Compiled per-sample loops (numba) for the kernels whose NumPy form is mostly call overhead.

A state of a candidate trajectory has a handful of edges near it and N = 32 samples: a NumPy
pair path spends most of its time on the few hundred array calls that find, classify and
gather those pairs, not on the arithmetic. Here the same exact pruning runs as one compiled
loop over balls of states, states, pairs and samples (docs/starmap.md, "Compiled kernels").

Every kernel gives the answers of the exact formula up to rounding (distances ~1e-16
relative; inside tests exactly shapely's, deferring the degenerate cases to it; moments
bit for bit NumPy's). numba comes with ``av2``; the compiled code is cached beside this file
(or in numba's user cache where that is read-only), so only the first use on a machine
compiles (about 10 s for all of them) and later processes load it (about 0.4 s). No kernel
is recursive: numba cannot load a cached recursive function.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "agent_min_distance",
    "box_of_two",
    "boxes_meeting",
    "inside_flips",
    "nearest_candidates",
    "nearest_distance_blocks",
    "point_edge_distances",
    "sample_moments",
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


@numba.njit(cache=True, nogil=True, inline="always")
def _block_sum(values: np.ndarray, start: int, count: int) -> float:
    """NumPy's ``pairwise_sum`` of at most 128 values: eight interleaved partial sums."""
    if count < 8:
        total = 0.0  # (NumPy starts from -0.0: the same sum unless every value is -0.0)
        for i in range(count):
            total += values[start + i]
        return total
    r0 = values[start]
    r1 = values[start + 1]
    r2 = values[start + 2]
    r3 = values[start + 3]
    r4 = values[start + 4]
    r5 = values[start + 5]
    r6 = values[start + 6]
    r7 = values[start + 7]
    i = 8
    while i < count - count % 8:
        r0 += values[start + i]
        r1 += values[start + i + 1]
        r2 += values[start + i + 2]
        r3 += values[start + i + 3]
        r4 += values[start + i + 4]
        r5 += values[start + i + 5]
        r6 += values[start + i + 6]
        r7 += values[start + i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < count:
        total += values[start + i]
        i += 1
    return total


@numba.njit(cache=True, nogil=True)
def _pairwise_sum(values: np.ndarray, start: int, count: int) -> float:
    """``values[start:start + count].sum()`` as NumPy's float64 add-reduce forms it (``pairwise_sum``:
    blocks of up to 128 values, halved above that, a multiple of 8 on the left), so the same number,
    with eight independent additions per step instead of one chain. NumPy's recursion is walked
    with an explicit stack (numba's cache cannot hold a recursive function)."""
    if count <= 128:
        return _block_sum(values, start, count)
    starts = np.empty(128, dtype=np.intp)
    counts = np.empty(128, dtype=np.intp)
    split = np.zeros(128, dtype=np.bool_)
    done = np.empty(128)  # the children's sums, left below right
    top = 0
    starts[0] = start
    counts[0] = count
    ready = 0
    while top >= 0:
        c = counts[top]
        s0 = starts[top]
        if c <= 128:
            done[ready] = _block_sum(values, s0, c)
            ready += 1
            top -= 1
        elif not split[top]:
            split[top] = True
            half = c // 2
            half -= half % 8
            top += 1  # the right half, summed second
            starts[top] = s0 + half
            counts[top] = c - half
            split[top] = False
            top += 1  # the left half, on top: summed first
            starts[top] = s0
            counts[top] = half
            split[top] = False
        else:  # both halves summed: left + right, as NumPy adds them
            ready -= 1
            done[ready - 1] = done[ready - 1] + done[ready]
            top -= 1
    return done[0]


@numba.njit(cache=True, nogil=True)
def sample_moments(samples: np.ndarray, ddof: int, with_std: bool) -> tuple[np.ndarray, np.ndarray]:
    """``[M]`` mean over the N samples of each row and (``with_std``) their std with ``ddof``.

    The numbers of ``np.add.reduce(samples, axis=1, dtype=float64) / n`` and of the std formed
    from the squared deviations the same way (NumPy's pairwise summation, :func:`_pairwise_sum`),
    in one call without ``[M, N]`` temporaries.
    """
    m, n = samples.shape
    mean = np.empty(m)
    std = np.zeros(m)
    if n == 1:  # one sample per row (every sample shares its state's answer): std 0
        for i in range(m):
            mean[i] = samples[i, 0] + 0.0
        return mean, std
    row = np.empty(n)
    for i in range(m):
        for s in range(n):
            row[s] = samples[i, s]
        total = _block_sum(row, 0, n) if n <= 128 else _pairwise_sum(row, 0, n)
        mu = total / n
        mean[i] = mu
        if with_std:
            for s in range(n):
                dev = row[s] - mu
                row[s] = dev * dev
            sq = _block_sum(row, 0, n) if n <= 128 else _pairwise_sum(row, 0, n)
            std[i] = math.sqrt(sq / max(n - ddof, 0))
    return mean, std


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
