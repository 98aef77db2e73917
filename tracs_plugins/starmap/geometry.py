"""Static feature geometries in the arrays the vectorised relations need.

One :class:`MapFeature` per feature type holds the shapely geometry (for plots and the
reference implementation) and the flat edge arrays that the fast path works on: boundary
edges of areas / segments of lines, and the directed segments of the feature's central
lines (used by ``follows``/``opposes``; built on first use when given as a callable, so
scoring rules that never ask ``follows`` never read the centerlines).

An area type is the union of its member polygons (lanes, drivable areas, crossings). The
union of a whole map is expensive (``shapely.union_all`` of the bike lanes alone is most
of a scene's geometry work) and mostly far from the states asked about, so it is built
only when needed (``geometry``, ``edges``: plots, the segment relations, the reference);
``over`` and ``distance`` use :meth:`MapFeature.local`, the union of just the members
that can matter for a query box, which equals the full union wherever a sample can fall.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from . import compiled
from .edge_arrays import boundary_edges, segments_of_lines
from .members import Members
from .polygons import _union

__all__ = ["MapFeature", "LocalArea", "AREA", "LINE"]

AREA = "area"
LINE = "line"
_LOCAL_CACHE = 32  # local unions kept per feature type (keyed by their member set)
_FULL_FRACTION = 0.5  # a query needing more than this share of the members uses the full union


@dataclass
class LocalArea:
    """Part of an area type: its prepared union (None when only edges are needed) and boundary edges."""

    prepared: Any
    edges: np.ndarray
    absent: bool = False  # the type has no polygon at all (its relations take the absent defaults)

    @property
    def empty(self) -> bool:
        return len(self.edges) == 0


_NO_AREA = LocalArea(None, np.zeros((0, 4)))
_ABSENT = LocalArea(None, np.zeros((0, 4)), absent=True)


class MapFeature:
    """One static feature type of the scene.

    Attributes:
        name: the feature type (``bike_lane``, ``solid_line``, ...).
        kind: ``"area"`` (polygons: inside = over) or ``"line"`` (polylines: over = within
            the line tolerance).
        geometry: the union of all geometries of the type (shapely), or None when absent
            (areas: built on first access).
        components: connected parts of ``geometry`` (the paper's Comp(M_f)).
        edges: ``[E, 4]`` boundary edges (areas) or segments (lines).
        directions: ``[S, 4]`` directed segments of the central lines through the feature
            (given as a callable returning the central polylines, converted on first access).
        members: (areas) the member polygons, see :meth:`local`.
        std: placement std (m, per axis) it was built with (informational: the samples
            are drawn by :meth:`StarMap.map_offsets` from ``StarMapConfig.placement_std``).
    """

    def __init__(
        self,
        name: str,
        kind: str,
        geometry: Any,
        components: list[Any] | None,
        edges: np.ndarray | None,
        directions: np.ndarray | Callable[[], list[np.ndarray]],
        std: float,
        members: Members | None = None,
    ) -> None:
        self.name = name
        self.kind = kind
        self.std = std
        self.members = members
        self._directions = directions
        self._full: tuple[Any, list[Any], np.ndarray] | None = (
            None if members is not None else (geometry, list(components or []), edges)
        )
        self._prepared: Any = None
        self._vertices: Any = None
        self._present: bool | None = None
        self._local: dict[tuple[bool, bytes], LocalArea] = {}

    def __repr__(self) -> str:
        return f"MapFeature(name={self.name!r}, kind={self.kind!r}, std={self.std})"

    # --- the whole type ------------------------------------------------------------------
    def _whole(self) -> tuple[Any, list[Any], np.ndarray]:
        if self._full is None:
            m = self.members
            union = _union(m.fixed(np.arange(m.count))) if m.count else None
            comps = list(shapely.get_parts(union)) if union is not None else []
            self._full = (union, comps, boundary_edges(union))
        return self._full

    @property
    def geometry(self) -> Any:
        return self._whole()[0]

    @property
    def components(self) -> list[Any]:
        return self._whole()[1]

    @property
    def edges(self) -> np.ndarray:
        return self._whole()[2]

    @property
    def directions(self) -> np.ndarray:
        """``[S, 4]`` directed segments of the central lines through the feature."""
        if callable(self._directions):
            self._directions = segments_of_lines(self._directions())
        return self._directions

    @property
    def vertices(self) -> np.ndarray:
        """``[V, 4]`` the feature's vertices as zero-length segments (the paper's V_f)."""
        if self._vertices is None:
            edges = self.edges
            pts = (
                np.unique(np.concatenate([edges[:, :2], edges[:, 2:]]), axis=0)
                if len(edges)
                else np.zeros((0, 2))
            )
            self._vertices = np.concatenate([pts, pts], axis=1)
        return self._vertices

    @property
    def present(self) -> bool:
        """The type has some area (its union is not empty)."""
        if self._present is None:
            m = self.members
            if m is not None and self._full is None and m.count and m.usable(np.arange(m.count)).any():
                self._present = True  # a valid polygon of positive area survives the union
            else:
                g, _, edges = self._whole()
                self._present = g is not None and not g.is_empty and len(edges) > 0
        return self._present

    @property
    def maybe_present(self) -> bool:
        """False only if the type surely has no area (no members; lines: :attr:`present`), without building anything."""
        return self.members.count > 0 if self.members is not None else self.present

    @property
    def prepared(self) -> Any:
        """The geometry prepared once for fast repeated point-in-polygon tests."""
        if self._prepared is None and self.present:
            shapely.prepare(self.geometry)  # in place: later predicates use the index
            self._prepared = self.geometry
        return self._prepared

    # --- the part a query needs ----------------------------------------------------------
    def nearest_edges(self, g: np.ndarray, rho: float, window: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The member ring edges that can be nearest to a sample of centres in the ball (g, rho),
        and their ``[k]`` distances to g: those with ``d(g, e) - rho <= min + rho + window``
        (``window``: twice the largest sample offset, as :func:`kernels.nearest_distance` prunes).
        None when the members are not rings, there are none, or one of these edges' members is
        not a valid polygon of positive area (then :meth:`local` answers).

        For a point outside the type's union the distance to the union is the least distance to
        a member; a valid member's is the distance to its ring, and an invalid member's
        ``make_valid``-ed polygonal part is bounded by (part of) its ring's linework, so it is
        never nearer than its ring. So if every edge that can be nearest to some sample belongs
        to a valid member, these edges give the distances of the whole union (the edges of
        :meth:`local`, with no member selection, polygon or validity check of the others).
        """
        cand = self.nearest_candidates(g, rho, window)
        if cand is None or not np.logical_and.reduce(self.members.usable(cand[2])):
            return None
        return cand[0], cand[1]

    def nearest_candidates(
        self, g: np.ndarray, rho: float, window: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`nearest_edges` before the validity check: the edges, their distances to g and
        the (sorted) members they belong to; None when the members are not rings or there are none."""
        m = self.members
        ring = m.ring_edges() if m is not None else None
        if ring is None or not len(ring[0]):
            return None
        segs, owner = ring
        keep, dg, which = compiled.nearest_candidates(float(g[0]), float(g[1]), float(rho), float(window), segs, owner, m.count)
        return segs[keep], dg, which

    def inside_members(self, lo: Any, hi: Any) -> np.ndarray:
        """The members whose bounding box meets the box ``[lo, hi]`` (``(x, y)`` pairs; members only)."""
        (lx, ly), (hx, hy) = lo, hi
        tx, ty = 1e-9 * (1.0 + max(-lx, hx)), 1e-9 * (1.0 + max(-ly, hy))  # (rounding)
        return compiled.boxes_meeting(self.members.bounds, lx - tx, ly - ty, hx + tx, hy + ty)

    def local(self, lo: Any, hi: Any, distance: bool, sel: np.ndarray | None = None) -> LocalArea:
        """What inside tests or distances need for points in the box ``[lo, hi]`` (an area type;
        ``lo``, ``hi``: (x, y) pairs).

        - ``distance=False``: the union (prepared) and its boundary edges of the members
          whose bounding box meets the box. A point of the box is inside it iff it is
          inside the whole type's union (a member that holds it, or any point near it,
          meets the box), so inside tests on the box are the whole union's, shared edges
          between adjacent lanes included.
        - ``distance=True``: only edges (``prepared`` is None): every boundary edge of the
          members that can be nearest to a point of the box, i.e. whose bounding box is
          within ``U`` of it, ``U`` being an upper bound of the distance from any point of
          the box to the type (the farthest corner of the box from the vertex that is
          nearest in that sense). For a point outside the union the distance to the union
          is the least distance to a member, which is the least distance to these edges;
          so no union is needed (points inside get 0 from the inside test).

        Equal to the whole union's answers up to floating-point noise (its noded
        vertices); cached per member set.
        """
        m = self.members
        if m is None:  # an area given as its union
            if not self.present:
                return _ABSENT
            return LocalArea(self.prepared, self.edges)
        if not m.count:
            return _ABSENT
        if distance:
            lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
            # per axis, the gap between a member's bounding box and the box (< 0: overlap)
            apart = np.maximum(m.bounds[:, :2] - hi, lo - m.bounds[:, 2:])
            c, h = (lo + hi) / 2, (hi - lo) / 2  # the box as centre and half sizes
            v = np.abs(m.vertices - c)
            v += h
            far = np.hypot(v[:, 0], v[:, 1])  # the farthest point of the box from each vertex
            np.maximum(apart, 0.0, out=apart)
            gap = np.hypot(apart[:, 0], apart[:, 1])
            j = int(far.argmin())
            bound = far[j] * (1 + 1e-9) + 1e-9  # (rounding: a bound for all points of the box)
            sel = (gap <= bound).nonzero()[0]  # holds the vertex's member
            if not m.usable(sel)[sel.searchsorted(m.owner[j])]:  # that vertex might not be in the union
                ok = m.usable(np.arange(m.count))
                if np.logical_or.reduce(ok):
                    j = int(np.where(ok[m.owner], far, np.inf).argmin())
                    sel = (gap <= far[j] * (1 + 1e-9) + 1e-9).nonzero()[0]
                elif self.present:  # only repaired polygons: any member may be the nearest
                    sel = np.arange(m.count)
                else:
                    return _ABSENT
        elif sel is None:  # (``sel``: ``inside_members(lo, hi)`` if known)
            sel = self.inside_members(lo, hi)
        if not len(sel):
            return _NO_AREA
        if not distance and len(sel) > _FULL_FRACTION * m.count:
            return LocalArea(self.prepared, self.edges) if self.present else _NO_AREA
        key = (distance, sel.tobytes())
        area = self._local.get(key)
        if area is None:
            if distance:
                area = LocalArea(None, m.edges(sel))
            elif len(sel) == 1 and m.usable(sel)[0]:  # one valid polygon: its own union
                poly = m._geoms[sel[0]]
                shapely.prepare(poly)
                area = LocalArea(poly, m.edges(sel))
            else:
                union = _union(m.fixed(sel))
                if union is not None:
                    shapely.prepare(union)
                area = _NO_AREA if union is None else LocalArea(union, boundary_edges(union))
            if len(self._local) >= _LOCAL_CACHE:
                self._local.clear()
            self._local[key] = area
        return area

    # --- constructors --------------------------------------------------------------------
    @classmethod
    def area(
        cls,
        name: str,
        polygons: list[Any] | Members,
        directions: list[np.ndarray] | Callable[[], list[np.ndarray]],
        std: float,
    ) -> MapFeature:
        """Union of ``polygons`` (each made valid; built on first use); ``directions`` are its
        central polylines, or a callable returning them (then read on first use of :attr:`directions`)."""
        members = polygons if isinstance(polygons, Members) else Members.from_polygons(polygons)
        dirs = directions if callable(directions) else segments_of_lines(directions)
        return cls(name, AREA, None, None, None, dirs, std, members=members)

    @classmethod
    def line(cls, name: str, lines: list[np.ndarray], std: float) -> MapFeature:
        lines = [np.asarray(ln, dtype=np.float64)[:, :2] for ln in lines if len(ln) >= 2]
        geom = shapely.multilinestrings([shapely.linestrings(ln) for ln in lines]) if lines else None
        comps = [shapely.linestrings(ln) for ln in lines]
        segs = segments_of_lines(lines)
        return cls(name, LINE, geom, comps, segs, segs, std)
