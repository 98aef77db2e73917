"""Edges and segments as ``[E, 4]`` arrays ``(ax, ay, bx, by)``: what the vectorised kernels measure.

The boundary edges of areas and the directed segments of lines, made once per geometry by
array passes (no per-vertex Python), for :mod:`.members`, :mod:`.geometry` and the tests.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

__all__ = ["segments_of_lines", "boundary_edges", "empty_edges"]


def empty_edges() -> np.ndarray:
    return np.zeros((0, 4), dtype=np.float64)


def segments_of_lines(lines: list[np.ndarray]) -> np.ndarray:
    """``[S, 4]`` directed segments ``(ax, ay, bx, by)`` of polylines (each ``[n, 2+]``), in order."""
    lines = [p for p in lines if len(p) >= 2]
    if not lines:
        return empty_edges()
    pts = np.concatenate([np.asarray(p, dtype=np.float64)[:, :2] for p in lines])
    ids = np.repeat(np.arange(len(lines)), [len(p) for p in lines])
    segs = np.concatenate([pts[:-1], pts[1:]], axis=1)[ids[1:] == ids[:-1]]  # no segment across two lines
    return segs[np.any(segs[:, :2] != segs[:, 2:], axis=1)]  # drop zero-length segments


def boundary_edges(geometry: Any) -> np.ndarray:
    """``[E, 4]`` edges of every ring (exterior and holes) of a (multi)polygon, or of an array of them."""
    if geometry is None or (not isinstance(geometry, np.ndarray) and geometry.is_empty):
        return empty_edges()
    coords, ring = shapely.get_coordinates(shapely.get_rings(shapely.get_parts(geometry)), return_index=True)
    segs = np.concatenate([coords[:-1], coords[1:]], axis=1)[ring[1:] == ring[:-1]]  # one array pass
    return segs[np.any(segs[:, :2] != segs[:, 2:], axis=1)]
