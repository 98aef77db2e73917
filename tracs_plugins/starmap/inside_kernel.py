"""Inside tests of all M*N sample points ``c - d_n`` against a prepared polygonal area.

Shapely tests the centres only; a sample's answer is its centre's unless the short segment
between them crosses the boundary (counted by :func:`compiled_inside.inside_flips`), so
shapely's answers come at the cost of the centres plus the few unsure samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from . import compiled_inside
from .kernels import _ANY, _MIN, BLOCK, _ball, _radius

__all__ = ["inside"]


def inside(
    prepared: Any,
    centers: np.ndarray,
    offsets: np.ndarray,
    edges: np.ndarray,
    radius: float | None = None,
    around: tuple[np.ndarray, float] | None = None,
    shared: bool = False,
) -> np.ndarray:
    """``[M, N]`` bool: ``centers[m] - offsets[n]`` lies in the (prepared) polygonal geometry.

    The centres are tested with shapely. A sample within the largest offset R of no edge shares
    its centre's answer; the others differ from it where the segment from the centre crosses
    the boundary an odd number of times (:func:`compiled_inside.inside_flips`), and the few whose
    segment touches a vertex or an end lies on the boundary go to shapely too, so the answers
    are shapely's (``contains``: the boundary is outside). ``radius`` and ``around`` (the
    centres' :func:`ball`) are computed if not given. ``shared``: when every sample shares its
    centre's answer, return it as ``[M, 1]`` (it broadcasts).
    """
    n = len(offsets)
    cols = 1 if shared else n
    radius = _radius(offsets) if radius is None else radius
    ball = _ball(centers, edges, around) if len(centers) and len(edges) else None
    if ball is not None and _MIN(ball[2]) - ball[1] > radius + 1e-9:
        # no edge comes within rho + R of the centroid: every sample shares its answer
        g = ball[0]
        return np.full((len(centers), cols), bool(shapely.contains_xy(prepared, g[0], g[1])))
    inc = shapely.contains_xy(prepared, centers[:, 0], centers[:, 1])
    if radius > 0 and ball is not None:
        near = ball[2] - ball[1] <= radius + 1e-6 * (1.0 + radius)  # d(c, e) >= d(g, e) - rho
        close, flips, unsure = compiled_inside.inside_flips(
            np.ascontiguousarray(centers, dtype=np.float64),
            np.ascontiguousarray(offsets, dtype=np.float64),
            np.ascontiguousarray(edges[near], dtype=np.float64),
            float(radius),
            BLOCK,
        )
        if _ANY(close):
            out = inc[:, None].repeat(n, axis=1)
            out ^= flips
            if _ANY(unsure, axis=None):
                m_idx, n_idx = unsure.nonzero()
                px = centers[m_idx, 0] - offsets[n_idx, 0]  # the same points as the kernel's
                py = centers[m_idx, 1] - offsets[n_idx, 1]
                out[m_idx, n_idx] = shapely.contains_xy(prepared, px, py)
            return out
    return inc[:, None] if shared else inc[:, None].repeat(n, axis=1)
