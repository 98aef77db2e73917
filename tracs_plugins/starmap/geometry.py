"""Static feature geometries in the arrays the vectorised relations need.

One :class:`MapFeature` per feature type holds the shapely geometry (for plots and the
reference implementation) and, precomputed once per scene, the flat edge arrays that the
fast path works on: boundary edges of areas / segments of lines, and the directed
segments of the feature's central lines (used by ``follows``/``opposes``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

__all__ = ["MapFeature", "AREA", "LINE", "segments_of_lines", "boundary_edges", "empty_edges"]

AREA = "area"
LINE = "line"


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
    """``[E, 4]`` edges of every ring (exterior and holes) of a (multi)polygon."""
    if geometry is None or geometry.is_empty:
        return empty_edges()
    rings = shapely.get_rings(shapely.get_parts(geometry))
    return segments_of_lines([np.asarray(shapely.get_coordinates(r)) for r in rings])


@dataclass
class MapFeature:
    """One static feature type of the scene.

    Attributes:
        name: the feature type (``bike_lane``, ``solid_line``, ...).
        kind: ``"area"`` (polygons: inside = over) or ``"line"`` (polylines: over = within
            the line tolerance).
        geometry: the union of all geometries of the type (shapely), or None when absent.
        components: connected parts of ``geometry`` (the paper's Comp(M_f)).
        edges: ``[E, 4]`` boundary edges (areas) or segments (lines).
        directions: ``[S, 4]`` directed segments of the central lines through the feature.
        std: placement std (m, per axis) it was built with (informational: the samples
            are drawn by :meth:`StarMap.map_offsets` from ``StarMapConfig.placement_std``).
    """

    name: str
    kind: str
    geometry: Any
    components: list[Any]
    edges: np.ndarray
    directions: np.ndarray
    std: float
    _prepared: Any = field(default=None, repr=False)
    _vertices: Any = field(default=None, repr=False)

    @property
    def vertices(self) -> np.ndarray:
        """``[V, 4]`` the feature's vertices as zero-length segments (the paper's V_f)."""
        if self._vertices is None:
            pts = (
                np.unique(np.concatenate([self.edges[:, :2], self.edges[:, 2:]]), axis=0)
                if len(self.edges)
                else np.zeros((0, 2))
            )
            self._vertices = np.concatenate([pts, pts], axis=1)
        return self._vertices

    @property
    def present(self) -> bool:
        return self.geometry is not None and not self.geometry.is_empty and len(self.edges) > 0

    @property
    def prepared(self) -> Any:
        """The geometry prepared once for fast repeated point-in-polygon tests."""
        if self._prepared is None and self.present:
            shapely.prepare(self.geometry)  # in place: later predicates use the index
            self._prepared = self.geometry
        return self._prepared

    @classmethod
    def area(cls, name: str, polygons: list[Any], directions: list[np.ndarray], std: float) -> MapFeature:
        valid = [shapely.make_valid(p) for p in polygons if p is not None and not p.is_empty]
        union = shapely.union_all(valid) if valid else None
        if union is not None:
            # make_valid may leave lines/points of degenerate inputs: keep only the (disjoint) polygons
            parts = shapely.get_parts(union)
            polys = [g for g in parts if g.geom_type == "Polygon"]
            if len(polys) != len(parts):
                union = shapely.multipolygons(polys) if polys else None
            if union is not None and union.is_empty:
                union = None
        comps = list(shapely.get_parts(union)) if union is not None else []
        return cls(name, AREA, union, comps, boundary_edges(union), segments_of_lines(directions), std)

    @classmethod
    def line(cls, name: str, lines: list[np.ndarray], std: float) -> MapFeature:
        lines = [np.asarray(ln, dtype=np.float64)[:, :2] for ln in lines if len(ln) >= 2]
        geom = shapely.multilinestrings([shapely.linestrings(ln) for ln in lines]) if lines else None
        comps = [shapely.linestrings(ln) for ln in lines]
        segs = segments_of_lines(lines)
        return cls(name, LINE, geom, comps, segs, segs, std)
