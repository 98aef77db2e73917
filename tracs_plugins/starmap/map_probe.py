"""The ten transitional relations of M states to one static feature type under its N sampled placements.

The definitions are in :mod:`.relations`; a :class:`MapProbe` computes the shared
intermediates (distances at x and x', inside tests, segment hits) once and answers every
relation asked of its feature type from them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import inside_kernel, kernels, segment_kernels
from ._lazy import lazy
from .config import StarMapConfig
from .geometry import _FULL_FRACTION, AREA, LocalArea, MapFeature
from .probe_states import _States
from .relations import absent_value

__all__ = ["MapProbe"]


def _zero_where(inside: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``np.where(inside, 0.0, dist)`` (distances are 0 inside an area), skipped when nothing is inside."""
    return np.where(inside, 0.0, dist) if np.logical_or.reduce(inside, axis=None) else dist


class MapProbe:
    """Relations of M states to one static feature type under its N sampled placements."""

    def __init__(
        self, feature: MapFeature, states: _States, offsets: np.ndarray, config: StarMapConfig
    ) -> None:
        self.f = feature
        self.s = states
        self.d = offsets
        self.config = config

    # --- shared intermediates -------------------------------------------------------------
    @lazy
    def _radius(self) -> float:
        """The largest sample offset ``|d_n|``."""
        return kernels._radius(self.d)

    @lazy
    def _box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Bounding box of every sample point ``x - d_n`` and ``x' - d_n`` (rounding is monotone: it holds them all)."""
        (x0, y0), (x1, y1) = self.s.box  # (Python floats: the same IEEE operations, no array calls)
        dx, dy = self.d[:, 0], self.d[:, 1]
        dx0, dy0 = float(np.minimum.reduce(dx)), float(np.minimum.reduce(dy))
        dx1, dy1 = float(np.maximum.reduce(dx)), float(np.maximum.reduce(dy))
        lx, ly, hx, hy = x0 - dx1, y0 - dy1, x1 - dx0, y1 - dy0
        lo = (lx - 1e-9 * (1.0 + abs(lx)), ly - 1e-9 * (1.0 + abs(ly)))
        hi = (hx + 1e-9 * (1.0 + abs(hx)), hy + 1e-9 * (1.0 + abs(hy)))
        return lo, hi

    @lazy
    def _reach_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """A box holding every sample point: the states' box grown by the largest offset ``|d_n|``
        (and rounding; a little larger than :attr:`_box`, with no further array calls)."""
        (x0, y0), (x1, y1) = self.s.box
        r = self._radius
        lx, ly, hx, hy = x0 - r, y0 - r, x1 + r, y1 + r
        lo = (lx - 1e-9 * (1.0 + abs(lx)), ly - 1e-9 * (1.0 + abs(ly)))
        hi = (hx + 1e-9 * (1.0 + abs(hx)), hy + 1e-9 * (1.0 + abs(hy)))
        return lo, hi

    @lazy
    def _inside_area(self) -> LocalArea:
        """(areas) The union of the members that can contain a sample point (those meeting a box
        holding them all: any larger box gives the same inside answers, see :meth:`MapFeature.local`)."""
        m = self.f.members
        sel = self._inside_members if m is not None and m.count else None
        return self.f.local(*self._reach_box, distance=False, sel=sel)

    @lazy
    def _inside_members(self) -> np.ndarray:
        """(areas with members) :meth:`MapFeature.inside_members` of :attr:`_reach_box`."""
        return self.f.inside_members(*self._reach_box)

    @lazy
    def _distance_area(self) -> LocalArea:
        """(areas) The boundary edges of every member that can be nearest to a sample point (no union)."""
        return self.f.local(*self._box, distance=True)

    @lazy
    def _edges(self) -> np.ndarray:
        """The edges distances are measured to: the local union's (areas) or every segment (lines)."""
        return self._distance_area.edges if self.f.kind == AREA else self.f.edges

    def _candidates(self, around: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(areas) :meth:`MapFeature.nearest_candidates` for the centres' ball ``around`` (or None)."""
        return self.f.nearest_candidates(around[0], around[1], 2 * self._radius + 1e-9)

    @lazy
    def _cand_x(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        return self._candidates(self.s.ball_x)

    @lazy
    def _cand_next(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        return self._candidates(self.s.ball_next)

    def _near_edges(self, cand: tuple | None) -> tuple[np.ndarray, np.ndarray] | None:
        """(areas) :meth:`MapFeature.nearest_edges` from its candidates (None: the local part answers)."""
        if cand is None or not np.logical_and.reduce(self.f.members.usable(cand[2])):
            return None
        return cand[0], cand[1]

    @lazy
    def _near_x(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self._near_edges(self._cand_x)

    @lazy
    def _near_next(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self._near_edges(self._cand_next)

    def pending(self, relations: set[str]) -> list[tuple[Any, np.ndarray]]:
        """``(members, idx)``: the member polygons that computing ``relations`` will check
        (``Members.usable``), for :func:`members.check_members` to check with other types' in
        one batch; nothing is checked here. ``idx`` may repeat members (usually all are checked
        already, so only the unchecked ones are deduplicated, there)."""
        m = self.f.members
        if self.f.kind != AREA or m is None or m._rings is None or not m.count:
            return []
        wanted = []
        if "distance" in relations or (
            "approaches" in relations and self.config.approach_metric != "vertices"
        ):
            for cand in (self._cand_x, self._cand_next) if "approaches" in relations else (self._cand_x,):
                if cand is not None:
                    wanted.append(cand[2])
        if relations - {"follows", "opposes"}:  # the inside tests
            sel = self._inside_members
            wanted.append(sel if len(sel) <= _FULL_FRACTION * m.count else np.arange(m.count))
        if not wanted:
            return []
        return [(m, wanted[0] if len(wanted) == 1 else np.concatenate(wanted))]  # (check_members dedupes)

    def _edge_dist(
        self, pts: np.ndarray, over: np.ndarray | None, around: tuple, near: tuple | None = None
    ) -> np.ndarray:
        rows = None
        if over is not None:  # areas: samples inside have distance 0, skip centres inside for all samples
            rows = ~np.logical_and.reduce(over, axis=1)
            if not np.logical_or.reduce(rows):
                return np.zeros((len(pts), len(self.d)))
        if near is not None:  # the edges that can be nearest and their distances to the ball's centre
            return kernels.nearest_distance(
                pts, self.d, near[0], rows=rows, radius=self._radius, ball_dg=(around[0], around[1], near[1])
            )
        return kernels.nearest_distance(
            pts, self.d, self._edges, rows=rows, around=around, radius=self._radius
        )

    def _absent(self, name: str) -> bool:
        """(areas) The type turns out to have no area: ``over``/``enters``/``exits`` need not ask
        (their local unions are then empty: 0, the default), distances learn it from their
        nearest edges or local part, every other relation asks :attr:`MapFeature.present`."""
        if name in ("over", "enters", "exits"):
            return False
        if name == "distance" or (name == "approaches" and self.config.approach_metric != "vertices"):
            return self._near_x is None and self._distance_area.absent  # near edges: a valid member
        return not self.f.present

    def _inside(self, pts: np.ndarray, around: tuple) -> np.ndarray:
        """``[M, N]`` bool, or ``[M, 1]`` when every sample shares its state's answer."""
        area = self._inside_area
        if area.empty:
            return np.zeros((len(pts), 1), dtype=bool)
        return inside_kernel.inside(
            area.prepared, pts, self.d, area.edges, radius=self._radius, around=around, shared=True
        )

    @lazy
    def over_x(self) -> np.ndarray:
        if self.f.kind == AREA:
            return self._inside(self.s.x, self.s.ball_x)
        return self.distance_x <= self.config.line_tolerance

    @lazy
    def over_next(self) -> np.ndarray:
        if self.f.kind == AREA:
            return self._inside(self.s.next, self.s.ball_next)
        return self.distance_next <= self.config.line_tolerance

    @lazy
    def distance_x(self) -> np.ndarray:
        """Shapely distance at x (0 inside an area)."""
        if self.f.kind == AREA:
            over = self.over_x
            return _zero_where(over, self._edge_dist(self.s.x, over, self.s.ball_x, self._near_x))
        return self._edge_dist(self.s.x, None, self.s.ball_x)

    @lazy
    def distance_next(self) -> np.ndarray:
        if self.f.kind == AREA:
            over = self.over_next
            return _zero_where(over, self._edge_dist(self.s.next, over, self.s.ball_next, self._near_next))
        return self._edge_dist(self.s.next, None, self.s.ball_next)

    @lazy
    def step_hits(self) -> tuple[np.ndarray, np.ndarray]:
        return segment_kernels.segment_hits(self.s.x, self.s.next, self.d, self.f.edges)

    def _segment_meets(self, end: np.ndarray, over_end: np.ndarray | None) -> np.ndarray:
        if self.f.kind == AREA:
            touch, _ = (
                self.step_hits
                if end is self.s.next
                else segment_kernels.segment_hits(self.s.x, end, self.d, self.f.edges)
            )
            if over_end is None:
                over_end = inside_kernel.inside(self.f.prepared, end, self.d, self.f.edges)
            return self.over_x | over_end | touch
        return segment_kernels.segment_distance_within(
            self.s.x, end, self.d, self.f.edges, self.config.line_tolerance
        )

    @lazy
    def cos(self) -> np.ndarray:
        if len(self.f.directions) == 0:
            return np.zeros((len(self.s.x), len(self.d)))
        if self.config.follows_metric == "vertex":  # the paper's formula: closest vertex v', next(v') - v'
            points, units = kernels.vertex_directions(self.f.directions)
            tangent = kernels.nearest_tangent(self.s.x, self.d, points, units)
        else:
            tangent = kernels.nearest_tangent(self.s.x, self.d, self.f.directions)
        return np.einsum("mnc,mc->mn", tangent, self.s.heading)

    # --- relations ------------------------------------------------------------------------
    def relation(self, name: str) -> np.ndarray:
        """``[M, N]`` samples of relation ``name``: bool for the 0/1 relations, else float (``[M, 1]``
        of its default when the type has no area, or when every sample shares its state's answer)."""
        if self.f.kind == AREA and self._absent(name):
            return np.full((len(self.s.x), 1), absent_value(name, self.config))
        if name == "over":
            return self.over_x
        if name == "distance":
            return self.distance_x
        if name == "approaches":
            if self.config.approach_metric == "vertices":  # the paper's min over vertices V_f
                v = self.f.vertices
                now = kernels.nearest_distance(self.s.x, self.d, v)
                nxt = kernels.nearest_distance(self.s.next, self.d, v)
                return nxt < now
            return self.distance_next < self.distance_x
        if name == "enters":
            return ~self.over_x & self.over_next
        if name == "exits":
            return self.over_x & ~self.over_next
        if name == "intersects":
            return self._segment_meets(self.s.next, self.over_next if self.f.kind == AREA else None)
        if name == "crosses":
            touch, proper = self.step_hits
            if self.f.kind == AREA:
                return (self.over_x != self.over_next) | proper
            return proper
        if name == "follows":
            return np.clip(self.cos, 0.0, 1.0)
        if name == "opposes":
            return np.clip(-self.cos, 0.0, 1.0)
        if name == "faces":
            meets = self._segment_meets(self.s.ray_end, None)
            return meets & self.s.moving[:, None]
        raise KeyError(f"unknown relation {name!r}")
