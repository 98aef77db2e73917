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

__all__ = [
    "MapFeature",
    "Members",
    "LocalArea",
    "ring_polygons",
    "check_members",
    "AREA",
    "LINE",
    "segments_of_lines",
    "boundary_edges",
    "empty_edges",
]

AREA = "area"
LINE = "line"
_POLYGONAL = (3, 6)  # shapely type ids of Polygon, MultiPolygon
_VALID = "Valid Geometry"  # shapely.is_valid_reason of a valid geometry
_LOCAL_CACHE = 32  # local unions kept per feature type (keyed by their member set)
_FULL_FRACTION = 0.5  # a query needing more than this share of the members uses the full union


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


def check_members(requests: list[tuple[Members, np.ndarray]]) -> None:
    """Make and check (``Members.usable``) the polygons of several ring member sets in one batch.

    ``requests``: ``(members, idx)`` pairs (``idx`` may repeat members; a member set may appear
    once). The same polygons and answers as each set's own check, with one
    ``from_ragged_array``, ``is_valid_reason`` and ``area`` call for all of them: a cold scene
    asks a few members of each of several area types.
    """
    todo = []
    for m, idx in requests:
        if m._rings is not None and len(idx):
            missing = idx[m._usable[idx] < 0]
            if len(missing):
                todo.append((m, np.unique(missing)))
    if len(todo) < 2:
        for m, idx in todo:
            m._check(idx)
        return
    rings, offsets, base = [], [np.zeros(1, dtype=np.intp)], 0
    for m, idx in todo:
        ring, off = m._ring_coords(idx)
        rings.append(ring)
        offsets.append(off[1:] + base)
        base += len(ring)
    count = sum(len(idx) for _, idx in todo)
    g = shapely.from_ragged_array(
        shapely.GeometryType.POLYGON, np.concatenate(rings), (np.concatenate(offsets), np.arange(count + 1))
    )
    ok = _usable(g)
    at = 0
    for m, idx in todo:
        m._geoms[idx] = g[at : at + len(idx)]
        m._usable[idx] = ok[at : at + len(idx)]
        at += len(idx)


def ring_polygons(coords: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Polygons of rings given back to back (``coords``, ``lengths`` each), in one ``shapely.polygons`` call."""
    ids = np.repeat(np.arange(len(lengths)), lengths)
    return shapely.polygons(shapely.linearrings(coords, indices=ids))


def _runs(start: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``start[i]:start[i+1]`` of every ``i`` in ``idx``, back to back, and each run's length."""
    s0 = start[idx]
    lens = start[idx + 1] - s0
    ends = lens.cumsum()
    s0 -= ends
    s0 += lens  # each run's start minus where it goes
    return s0.repeat(lens) + np.arange(ends[-1] if len(ends) else 0), lens


class Members:
    """The member polygons of an area type, with their bounding boxes and vertices as arrays.

    Shapely polygons are made and checked (``is_valid``) only for the members a query
    needs, in one batch per query and each once, and repaired (``make_valid``) only where
    invalid and needed.

    Attributes:
        bounds: ``[P, 4]`` (xmin, ymin, xmax, ymax) of each member.
        vertices: ``[V, 2]`` the members' vertices, member by member; ``owner [V]`` the member of each.
    """

    def __init__(
        self,
        bounds: np.ndarray,
        vertices: np.ndarray | None,
        owner: np.ndarray | None,
        geoms: np.ndarray | None = None,
        rings: tuple[np.ndarray, np.ndarray] | Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        self.bounds = bounds
        n = self.count = len(bounds)
        self._vertices = vertices
        self._owner = owner
        # the members' rings: (coordinates back to back, [P + 1] ring starts), or a callable
        # making them on first use; None when the members were given as polygons
        self._rings = rings
        self._geoms = np.empty(n, dtype=object) if geoms is None else geoms  # (None) made on first use
        self._fixed = np.empty(n, dtype=object)  # make_valid-ed (the originals where valid; None: not yet)
        self._usable = np.empty(n, dtype=np.int8)  # a valid polygon of positive area (-1: not checked)
        self._usable.fill(-1)
        self._ring_edges: tuple[np.ndarray, np.ndarray] | None = None

    def _ring_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(ring coordinates back to back, ``[P + 1]`` ring starts); ring members only."""
        if callable(self._rings):
            self._rings = self._rings()
        return self._rings

    @property
    def vertices(self) -> np.ndarray:
        """``[V, 2]`` the members' vertices, member by member."""
        if self._vertices is None:
            self._vertices = self._ring_arrays()[0]
        return self._vertices

    @property
    def owner(self) -> np.ndarray:
        """``[V]`` the member of each vertex."""
        if self._owner is None:
            start = self._ring_arrays()[1]
            self._owner = np.arange(self.count).repeat(start[1:] - start[:-1])
        return self._owner

    @classmethod
    def from_polygons(cls, polygons: list[Any]) -> Members:
        """Members from shapely geometries (None and empty ones are dropped)."""
        geoms = np.asarray([p for p in polygons if p is not None], dtype=object)
        if len(geoms):
            geoms = geoms[~shapely.is_empty(geoms)]
        if not len(geoms):
            return cls(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0, dtype=np.intp), geoms)
        vertices, owner = shapely.get_coordinates(geoms, return_index=True)
        return cls(shapely.bounds(geoms), vertices, owner, geoms)

    @classmethod
    def from_rings(cls, coords: np.ndarray, lengths: np.ndarray) -> Members:
        """Members whose polygons are the rings ``coords`` (back to back, ``lengths`` each; closed or not).

        Each ring is closed as ``shapely.linearrings`` closes it (the first point appended
        unless the last one equals it); polygons are then made from the closed rings by
        ``shapely.from_ragged_array``, the same geometries as ``shapely.polygons(shapely.linearrings(...))``.
        """
        n = len(lengths)
        if not n:
            return cls(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0, dtype=np.intp))
        start = np.zeros(n + 1, dtype=np.intp)
        np.add.accumulate(lengths, out=start[1:])
        bounds = np.empty((n, 4))
        np.minimum.reduceat(coords, start[:-1], out=bounds[:, :2])
        np.maximum.reduceat(coords, start[:-1], out=bounds[:, 2:])
        return cls(bounds, coords, None, rings=(coords, start))

    @classmethod
    def from_ring_table(
        cls, coords: np.ndarray, start: np.ndarray, bounds: np.ndarray, idx: np.ndarray
    ) -> Members:
        """Members whose rings are rings ``idx`` of a table (``coords`` back to back from ``start
        [R + 1]``, ``bounds [R, 4]`` each): as :meth:`from_rings` of those rings, which are
        gathered only when a query needs more than the bounding boxes."""
        if not len(idx):
            return cls(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0, dtype=np.intp))

        def gather() -> tuple[np.ndarray, np.ndarray]:
            rows, lens = _runs(start, idx)
            own = np.zeros(len(idx) + 1, dtype=np.intp)
            np.add.accumulate(lens, out=own[1:])
            return coords[rows], own

        return cls(bounds[idx], None, None, rings=gather)

    def __len__(self) -> int:
        return len(self.bounds)

    def _build(self, idx: np.ndarray) -> np.ndarray:
        """The polygons of members ``idx`` (one ``from_ragged_array`` call) from their rings."""
        ring, offsets = self._ring_coords(idx)
        return shapely.from_ragged_array(
            shapely.GeometryType.POLYGON, ring, (offsets, np.arange(len(idx) + 1))
        )

    def _ring_coords(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rings of members ``idx`` back to back and their ``[len(idx) + 1]`` offsets, each
        closed as ``shapely.linearrings`` closes it (its first point appended unless the last
        one equals it)."""
        coords, start = self._ring_arrays()
        s0, s1 = start[idx], start[idx + 1]
        lens = s1 - s0
        first, last = coords[s0], coords[s1 - 1]
        open_ = first[:, 0] != last[:, 0]
        open_ |= first[:, 1] != last[:, 1]
        if len(idx) == 1:  # one ring: a slice
            a, b = int(s0[0]), int(s1[0])
            ring = np.concatenate([coords[a:b], coords[a : a + 1]]) if open_[0] else coords[a:b]
            offsets = np.array([0, len(ring)])
        else:
            clens = lens + open_
            offsets = np.zeros(len(idx) + 1, dtype=np.intp)
            np.add.accumulate(clens, out=offsets[1:])
            which = np.arange(len(idx)).repeat(clens)
            pos = np.arange(offsets[-1]) - offsets[which]
            ring = coords[s0[which] + np.where(pos < lens[which], pos, 0)]
        return ring, offsets

    def _check(self, idx: np.ndarray) -> None:
        """Make and check the polygons of members ``idx`` (sorted, unique) not seen yet, in one batch."""
        missing = idx[self._usable[idx] < 0]
        if len(missing):
            g = self._geoms[missing] if self._rings is None else self._build(missing)
            ok = _usable(g)
            if self._rings is None:
                ok &= _polygonal(g)
            self._geoms[missing] = g
            self._usable[missing] = ok

    def geoms(self, idx: np.ndarray) -> np.ndarray:
        self._check(idx)
        return self._geoms[idx]

    def fixed(self, idx: np.ndarray) -> np.ndarray:
        """The members ``make_valid``-ed (as the union of a whole type uses them; valid ones as they are)."""
        self._check(idx)
        missing = idx[self._fixed[idx] == None]  # noqa: E711 (element-wise)
        if len(missing):
            ok = self._usable[missing] > 0
            valid, bad = missing[ok], missing[~ok]
            self._fixed[valid] = self._geoms[valid]  # make_valid of a valid polygon is an equal copy
            if len(bad):
                self._fixed[bad] = shapely.make_valid(self._geoms[bad])
        return self._fixed[idx]

    def usable(self, idx: np.ndarray) -> np.ndarray:
        """``[len(idx)]`` bool: the member is a valid polygon of positive area (all its vertices are in the union)."""
        self._check(idx)
        return self._usable[idx] > 0

    def ring_edges(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``([S, 4], [S])`` the edges of every member's closed ring (zero-length ones dropped) and
        the member of each; None when the members were given as polygons (made once)."""
        if self._rings is None:
            return None
        if self._ring_edges is None:
            # each vertex to the next one of its ring, the last one back to the first: the edges of
            # the ring closed as shapely closes it (an already closed ring's extra edge has length 0)
            coords, start = self._ring_arrays()
            segs = np.empty((len(coords), 4))
            segs[:, :2] = coords
            segs[:-1, 2:] = coords[1:]
            segs[start[1:] - 1, 2:] = coords[start[:-1]]
            keep = segs[:, 0] != segs[:, 2]  # no zero-length ones
            keep |= segs[:, 1] != segs[:, 3]
            self._ring_edges = (segs[keep], self.owner[keep])
        return self._ring_edges

    def edges(self, idx: np.ndarray) -> np.ndarray:
        """``[E, 4]`` boundary edges of the polygonal parts of the (made valid) members ``idx`` (sorted)."""
        out = []
        if self._rings is not None:  # valid rings: their own edges (those of the polygons made from them)
            ok = self.usable(idx)
            if np.logical_or.reduce(ok):
                segs, seg_owner = self.ring_edges()
                chosen = np.zeros(self.count, dtype=bool)
                chosen[idx[ok]] = True
                out.append(segs[chosen[seg_owner]])
            idx = idx[~ok]
        if len(idx):
            parts = shapely.get_parts(self.fixed(idx))
            out.append(boundary_edges(parts[_polygonal(parts)]))
        return np.concatenate(out) if len(out) > 1 else (out[0] if out else empty_edges())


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
