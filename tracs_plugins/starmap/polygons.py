"""Batched shapely polygon work: making polygons from rings, checking them, and their union.

One GEOS call per batch instead of one per polygon (a cold scene makes and checks a few
members of several area types); shared by :mod:`.members`, :mod:`.geometry` and the lane table.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

__all__ = ["ring_polygons"]


_POLYGONAL = (3, 6)  # shapely type ids of Polygon, MultiPolygon


_VALID = "Valid Geometry"  # shapely.is_valid_reason of a valid geometry


def _union(geoms: np.ndarray) -> Any:
    """``union_all`` of polygonal geometries (already valid), keeping only the (disjoint) polygons; None if empty."""
    union = shapely.union_all(geoms) if len(geoms) else None
    if union is not None:
        # make_valid may leave lines/points of degenerate inputs: keep only the polygons
        parts = shapely.get_parts(union)
        polys = [g for g in parts if g.geom_type == "Polygon"]
        if len(polys) != len(parts):
            union = shapely.multipolygons(polys) if polys else None
        if union is not None and union.is_empty:
            union = None
    return union


def _polygonal(geoms: np.ndarray) -> np.ndarray:
    tid = shapely.get_type_id(geoms)
    return (tid == _POLYGONAL[0]) | (tid == _POLYGONAL[1])


def _usable(g: np.ndarray) -> np.ndarray:
    """``[len(g)]`` bool: valid polygons of positive area. (``is_valid_reason``: ``is_valid``
    without its Python warnings filter, a measurable share of a cold scene's few GEOS calls;
    GEOS names a valid geometry "Valid Geometry".)"""
    return (shapely.is_valid_reason(g) == _VALID) & (shapely.area(g) > 0)


def ring_polygons(coords: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Polygons of rings given back to back (``coords``, ``lengths`` each), in one ``shapely.polygons`` call."""
    ids = np.repeat(np.arange(len(lengths)), lengths)
    return shapely.polygons(shapely.linearrings(coords, indices=ids))
