"""The member polygons of an area type (lanes, drivable areas, crossings) as arrays.

Holding the members as bounding boxes and rings lets a query make and check only the
polygons it needs (:class:`Members`), and check those of several types in one batch
(:func:`check_members`), instead of building every polygon of the map.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import shapely

from .edge_arrays import boundary_edges, empty_edges
from .polygons import _polygonal, _usable

__all__ = ["Members", "check_members"]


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
