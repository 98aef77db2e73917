"""The lanes of a map as flat arrays: read once, shared by every lane feature type.

Lanes are most of an AV2 map; reading their boundaries once into back-to-back ring arrays
lets the lane areas, the centerlines and the painted marks be built without walking the av2
objects again (and lane polygons be made only for the lanes a query needs).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from operator import attrgetter
from typing import Any

import numpy as np

from .av2_points import _points_xy, _polyline_xy
from .members import Members
from .polygons import ring_polygons

log = logging.getLogger(__name__)


_LANE_TYPES = {"VEHICLE": "vehicle", "BUS": "bus", "BIKE": "bike"}


_KIND_CODE = {"vehicle": 0, "bus": 1, "bike": 2}


@dataclass(frozen=True)
class _Lane:
    """One lane of a known type with its boundaries, read once."""

    lane_id: int
    kind: str  # "vehicle" / "bus" / "bike"
    is_intersection: bool
    left: np.ndarray
    right: np.ndarray
    left_mark: str
    right_mark: str


_LANE_TYPE, _IS_INTERSECTION = attrgetter("lane_type"), attrgetter("is_intersection")


_LEFT_POINTS, _RIGHT_POINTS = (
    attrgetter("left_lane_boundary.waypoints"),
    attrgetter("right_lane_boundary.waypoints"),
)


class _LaneTable:
    """Every lane of a known ``lane_type`` (map order) as flat arrays, read in one pass.

    ``ring`` holds the lane polygons' rings (right boundary + reversed left boundary, av2's
    ``polygon_boundary``) back to back, ``ring_start [L + 1]`` where each begins and
    ``right_len [L]`` how many of its points are the right boundary's.
    """

    def __init__(self, lanes: dict[int, Any], scenario_id: str) -> None:
        keys, objs = list(lanes), list(lanes.values())
        types = list(map(_LANE_TYPE, objs))
        kind_of = {t: _LANE_TYPES.get(str(t.value).upper()) for t in set(types)}
        kinds = [kind_of[t] for t in types]
        if None in kind_of.values():
            keep = [i for i, k in enumerate(kinds) if k is not None]
            for i in sorted(set(range(len(objs))) - set(keep)):
                log.warning(
                    "scene %s: lane %s has unknown lane_type %r; skipped", scenario_id, keys[i], types[i]
                )
            keys, objs, kinds = [keys[i] for i in keep], [objs[i] for i in keep], [kinds[i] for i in keep]
        self.ids: list[int] = list(map(int, keys))
        self.kinds: list[str] = kinds
        self.kind_code = np.fromiter(map(_KIND_CODE.__getitem__, kinds), dtype=np.intp, count=len(kinds))
        self.objects: list[Any] = objs
        n = len(objs)
        self.is_intersection = np.fromiter(map(_IS_INTERSECTION, objs), dtype=bool, count=n)
        try:
            lefts, rights = list(map(_LEFT_POINTS, objs)), list(map(_RIGHT_POINTS, objs))
        except AttributeError:  # not av2 Points: read each boundary the slow way
            lefts = [_polyline_xy(o.left_lane_boundary) for o in objs]
            rights = [_polyline_xy(o.right_lane_boundary) for o in objs]
            rings = [np.concatenate([r, lf[::-1]]) for lf, r in zip(lefts, rights, strict=True)]
            self.ring = np.concatenate(rings) if rings else np.zeros((0, 2))
        else:
            points: list[Any] = []
            for lf, r in zip(lefts, rights, strict=True):
                points += r
                points += lf[::-1]
            self.ring = _points_xy(points)
        self.right_len = np.fromiter(map(len, rights), dtype=np.intp, count=n)
        ring_len = self.right_len + np.fromiter(map(len, lefts), dtype=np.intp, count=n)
        self.ring_start = np.zeros(n + 1, dtype=np.intp)
        np.add.accumulate(ring_len, out=self.ring_start[1:])
        self._polys = np.empty(n, dtype=object)  # (None) made on first use

    def __len__(self) -> int:
        return len(self.ids)

    def left(self, i: int) -> np.ndarray:
        return self.ring[self.ring_start[i] + self.right_len[i] : self.ring_start[i + 1]][::-1].copy()

    def right(self, i: int) -> np.ndarray:
        return self.ring[self.ring_start[i] : self.ring_start[i] + self.right_len[i]].copy()

    def _ring_rows(self, lanes: np.ndarray) -> np.ndarray:
        """Indices into ``ring`` of the rings of ``lanes``, back to back."""
        lens = self.ring_start[lanes + 1] - self.ring_start[lanes]
        first = np.repeat(self.ring_start[lanes] - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
        return first + np.arange(int(lens.sum()))

    def polygons(self, lanes: np.ndarray) -> np.ndarray:
        """The lane polygons of table rows ``lanes`` (made in one ``shapely.polygons`` call, each once)."""
        lanes = np.asarray(lanes, dtype=np.intp)
        missing = lanes[self._polys[lanes] == None]  # noqa: E711 (element-wise)
        if len(missing):
            missing = np.unique(missing)
            rows = self._ring_rows(missing)
            self._polys[missing] = ring_polygons(
                self.ring[rows], self.ring_start[missing + 1] - self.ring_start[missing]
            )
        return self._polys[lanes]

    @cached_property
    def bounds(self) -> np.ndarray:
        """``[L, 4]`` (xmin, ymin, xmax, ymax) of each lane's ring."""
        out = np.empty((len(self.ids), 4))
        if len(out):
            np.minimum.reduceat(self.ring, self.ring_start[:-1], out=out[:, :2])
            np.maximum.reduceat(self.ring, self.ring_start[:-1], out=out[:, 2:])
        return out

    def members(self, chosen: np.ndarray) -> Members:
        """The polygons of the lanes where ``chosen [L]`` (bool) holds, as the members of an area type
        (their rings are gathered from the table when a query needs them)."""
        return Members.from_ring_table(self.ring, self.ring_start, self.bounds, chosen.nonzero()[0])
