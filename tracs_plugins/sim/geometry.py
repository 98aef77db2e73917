"""Small vectorised polyline helpers for the map conversion."""

from __future__ import annotations

import numpy as np

__all__ = ["dedupe", "offset_polyline", "convex_hull"]


def dedupe(points: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Drop consecutive points closer than ``tol`` (zero-length segments have no normal)."""
    if len(points) < 2:
        return points
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > tol
    return points[keep]


def offset_polyline(points: np.ndarray, distance: float) -> np.ndarray:
    """The polyline shifted ``distance`` metres to its left (negative: right), mitred at vertices.

    Vertex normals are the normalised mean of the adjacent segment normals, scaled by
    1/cos(half the turn) so that both adjacent segments sit exactly ``distance`` away
    (capped at 4x to keep sharp corners bounded).
    """
    d = np.diff(points, axis=0)
    seg = d / np.linalg.norm(d, axis=1, keepdims=True)
    normals = np.stack([-seg[:, 1], seg[:, 0]], axis=1)  # left normals per segment
    vn = np.empty_like(points)
    vn[0], vn[-1] = normals[0], normals[-1]
    if len(points) > 2:
        mean = normals[:-1] + normals[1:]
        norm = np.linalg.norm(mean, axis=1, keepdims=True)
        mean = np.where(norm > 1e-9, mean / np.maximum(norm, 1e-12), normals[1:])
        cos_half = np.clip(np.sum(mean * normals[1:], axis=1, keepdims=True), 0.25, 1.0)
        vn[1:-1] = mean / cos_half
    return points + distance * vn


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull ``[m, 2]`` (scipy/qhull); degenerate inputs return their extremes."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.unique(np.round(points, 3), axis=0)
    if len(pts) < 3:
        return pts
    try:
        hull = ConvexHull(pts)
    except QhullError:  # collinear points: the segment between the extremes
        order = np.lexsort((pts[:, 1], pts[:, 0]))
        return pts[[order[0], order[-1]]]
    return pts[hull.vertices]  # qhull returns 2-D hull vertices counter-clockwise
