"""Compiled mean and std over the N samples of each state, bit for bit NumPy's.

Every source value of the StaR Map ends as these moments; one compiled pass with NumPy's
pairwise summation replaces the ``[M, N]`` temporaries of ``mean``/``std`` and gives the
same numbers.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["sample_moments"]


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
