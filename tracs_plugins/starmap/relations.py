"""The ten transitional relations of one feature type, per state and sampled map.

A probe answers ``relation -> [M, N]`` samples (0/1 or a degree in [0, 1] for
Probability relations, metres for ``distance``) for M states with positions ``x``,
extrapolated next positions ``x' = x + dt * x_dot`` and the N samples of the feature.
Shared intermediate results (distance at x and x', inside tests, segment hits) are
computed once per probe and reused by every relation that needs them.

Definitions (appendix A.1 of the paper, choices it leaves open in ``docs/starmap.md``):

- over: x in the area (areas); within ``line_tolerance`` (lines); inside the disc (agents).
- distance: shapely distance (0 inside an area).
- approaches: distance(x') < distance(x) (or, with ``approach_metric="vertices"``, the
  paper's literal distance to the nearest vertex of X).
- enters / exits: over flips from false to true / true to false between x and x'.
- intersects: the closed step segment [x, x'] meets the feature (lines: within tolerance).
- crosses: the step segment meets both the feature's interior and exterior (areas, discs),
  or properly crosses a line (lines): shapely's ``crosses``.
- follows / opposes: clamp(+-cos(x_dot, tangent), 0, 1), tangent of the nearest central
  line segment (lines: themselves; lanes: their centerlines; agents: their velocity).
- faces: moving, and the look-ahead segment [x, x + faces_range * x_dot/|x_dot|] meets the feature.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import compiled, kernels
from ._lazy import lazy
from .agents import AgentSet
from .config import StarMapConfig
from .geometry import _FULL_FRACTION, AREA, LocalArea, MapFeature

__all__ = ["MapProbe", "AgentProbe", "absent_value"]

_FAR = 1e9  # metres


def _zero_where(inside: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``np.where(inside, 0.0, dist)`` (distances are 0 inside an area), skipped when nothing is inside."""
    return np.where(inside, 0.0, dist) if np.logical_or.reduce(inside, axis=None) else dist


def absent_value(relation: str, config: StarMapConfig) -> float:
    """The value of a relation to a feature type the scene does not have."""
    return float(config.absent_distance) if relation == "distance" else 0.0


class _States:
    """M states: positions, next positions, look-ahead ends, unit headings, moving flags."""

    def __init__(
        self, x: np.ndarray, velocity: np.ndarray, moving: np.ndarray, config: StarMapConfig
    ) -> None:
        self.x = x
        self.velocity = velocity
        self.next = x + config.dt * velocity
        self.moving = moving
        self._faces_range = config.faces_range

    @lazy
    def heading(self) -> np.ndarray:
        """``[M, 2]`` unit direction of motion (0 when not moving)."""
        v = self.velocity
        speed = np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=True))  # np.linalg.norm's operations
        return np.where(self.moving[:, None], v / np.where(speed > 0, speed, 1.0), 0.0)

    @lazy
    def ray_end(self) -> np.ndarray:
        """``[M, 2]`` end of the look-ahead ray of ``faces``."""
        return self.x + self._faces_range * self.heading

    @lazy
    def ball_x(self) -> tuple[np.ndarray, float]:
        return kernels.ball(self.x)

    @lazy
    def ball_next(self) -> tuple[np.ndarray, float]:
        return kernels.ball(self.next)

    @lazy
    def box(self) -> tuple[list[float], list[float]]:
        """Bounding box of the positions and next positions: ``[xmin, ymin]``, ``[xmax, ymax]``."""
        x0, y0, x1, y1 = compiled.box_of_two(self.x, self.next)
        return [x0, y0], [x1, y1]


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
        (``Members.usable``), for :func:`geometry.check_members` to check with other types' in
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
        return kernels.inside(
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
        return kernels.segment_hits(self.s.x, self.s.next, self.d, self.f.edges)

    def _segment_meets(self, end: np.ndarray, over_end: np.ndarray | None) -> np.ndarray:
        if self.f.kind == AREA:
            touch, _ = (
                self.step_hits
                if end is self.s.next
                else kernels.segment_hits(self.s.x, end, self.d, self.f.edges)
            )
            if over_end is None:
                over_end = kernels.inside(self.f.prepared, end, self.d, self.f.edges)
            return self.over_x | over_end | touch
        return kernels.segment_distance_within(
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


class AgentProbe:
    """Relations of states (k, t) to the agents of one class at the same future step t.

    Agent a's n-th sample at step t is ``mu[a, t] + std[a, t] * z[n, a]``: one standard-normal
    draw per agent and sample, scaled by the horizon's std, so a sample is a coherent
    trajectory per agent. Agents are discs of the class's radius.

    ``distance`` and ``approaches`` (the distance at x and x') run in
    :func:`compiled.agent_min_distance`, which prunes the agents per step by lower and upper
    distance bounds. The other relations are laid out ``[A, K, T, N]`` (agents first, so
    reductions over agents are element-wise) and only agents that can matter are expanded:
    for ``follows``/``opposes`` those whose lower-bound distance beats the best upper bound
    (:attr:`_nearest`), for the "within the disc" relations those that can come within reach.
    """

    def __init__(
        self,
        agents: AgentSet,
        states: _States,
        shape_kt: tuple[int, int],
        z: np.ndarray,
        config: StarMapConfig,
    ) -> None:
        k, t = shape_kt
        self.k, self.t = k, t
        self.s = states
        self.config = config
        self.r = agents.radius
        self._agents = agents
        valid = agents.valid  # [A, T]
        # invalid agents are parked far away (finite); `_parked`: some agent is, at some step
        self._parked = not np.logical_and.reduce(valid, axis=None)
        self._mu = np.where(valid[..., None], agents.positions, _FAR) if self._parked else agents.positions
        self._std = agents.std
        self._z = z.transpose(1, 0, 2)  # [A, N, 2]
        self._n = z.shape[0]
        self.velocities = agents.velocities  # [A, T, 2]
        self.valid = valid
        self._centres: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    # --- pruning: which agents can matter -------------------------------------------------
    @lazy
    def _spread(self) -> np.ndarray:
        """``[A, 1, T]`` the largest sample displacement of each agent at each step."""
        zx, zy = self._z[..., 0], self._z[..., 1]
        spread = np.maximum.reduce(np.sqrt(zx * zx + zy * zy), axis=1)
        return (self._std * spread[:, None])[:, None, :]

    def _mean_dist(self, pts: np.ndarray) -> np.ndarray:
        """``[A, K, T]`` distances of states ``pts`` to the agents' mean positions."""
        p = pts.reshape(self.k, self.t, 2)
        mu = self._mu
        return np.hypot(p[None, ..., 0] - mu[:, None, :, 0], p[None, ..., 1] - mu[:, None, :, 1])

    @lazy
    def _mean_x(self) -> np.ndarray:
        return self._mean_dist(self.s.x)

    @lazy
    def _mean_next(self) -> np.ndarray:
        return self._mean_dist(self.s.next)

    @lazy
    def _near_step(self) -> np.ndarray:
        """Agents whose disc a sampled position can reach within one step of a state."""
        step = self.s.next - self.s.x
        step_len = np.sqrt(np.add.reduce(step * step, axis=-1)).reshape(self.k, self.t)
        return np.logical_or.reduce(
            self._mean_x - (self.r + self._spread) <= step_len[None], axis=(1, 2)
        ).nonzero()[0]

    @lazy
    def _near_ray(self) -> np.ndarray:
        """Agents whose disc a sampled position can reach along a look-ahead ray."""
        reach = self.r + self._spread
        return np.logical_or.reduce(self._mean_x - reach <= self.config.faces_range, axis=(1, 2)).nonzero()[0]

    @lazy
    def _nearest(self) -> np.ndarray:
        """Agents that can be the nearest one of some sample at x or at x' (lower bound <= best upper bound).

        First for a ball (centroid g, radius rho) holding every state x and x', then (if several
        agents survive) for one per step t holding its K states x and K states x': an agent
        whose ``|mu_t - g| - rho - spread`` exceeds some agent's ``|mu_t - g| + rho + spread`` at
        every step is never the nearest (the agent with the best upper bound of a state passes
        each test, so the survivors hold it); then, if several survive, per state among the
        survivors (the same agents as per state among all: the best upper bound of every state
        is a survivor's).
        """
        spread_all = spread = self._spread[:, 0]  # [A, T]
        # first for one ball holding every state x and x' (those of the map probes)
        (gx, rx), (gn, rn) = self.s.ball_x, self.s.ball_next
        g0, g1 = float(gx[0]), float(gx[1])
        rho0 = max(rx, float(np.hypot(gn[0] - g0, gn[1] - g1)) + rn) + 1e-9
        mu = self._mu
        dg = np.hypot(mu[..., 0] - g0, mu[..., 1] - g1)  # [A, T]
        reach = spread + rho0
        ub = np.minimum.reduce(dg + reach, axis=0) + 1e-9  # [T] (+ rounding: the bounds stay conservative)
        dg -= reach
        first = np.logical_or.reduce(dg <= ub, axis=1).nonzero()[0]
        if len(first) <= 1:
            return first
        spread = spread[first]
        pts = np.concatenate([self.s.x, self.s.next]).reshape(2, self.k, self.t, 2)
        g = np.add.reduce(pts, axis=(0, 1)) / (2 * self.k)  # [T, 2]
        dx, dy = pts[..., 0] - g[:, 0], pts[..., 1] - g[:, 1]
        dx *= dx
        dy *= dy
        dx += dy
        rho = np.sqrt(np.maximum.reduce(dx, axis=(0, 1)))  # [T]
        dx, dy = mu[first, :, 0] - g[:, 0], mu[first, :, 1] - g[:, 1]  # [S, T]
        dx *= dx
        dy *= dy
        dx += dy
        dg = np.sqrt(dx, out=dx)  # [S, T]
        reach = spread + rho
        ub = np.minimum.reduce(dg + reach, axis=0) + 1e-9  # [T] (+ rounding: the bounds stay conservative)
        dg -= reach
        survivors = first[np.logical_or.reduce(dg <= ub, axis=1)]
        if len(survivors) <= 1:
            return survivors
        sub = spread_all[survivors][:, None, :]  # [S, 1, T]
        mu = self._mu[survivors]
        best = []
        for p in (self.s.x, self.s.next):
            q = p.reshape(self.k, self.t, 2)
            d = np.hypot(
                q[None, ..., 0] - mu[:, None, :, 0], q[None, ..., 1] - mu[:, None, :, 1]
            )  # [S, K, T]
            bound = np.minimum.reduce(d + sub, axis=0)
            d -= sub
            best.append(np.logical_or.reduce(d <= bound, axis=(1, 2)))
        return survivors[best[0] | best[1]]

    def _xy(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[S, T, N]`` sampled centres of agents ``idx`` (made once per subset)."""
        key = idx.tobytes()
        out = self._centres.get(key)
        if out is None:
            mu, std, z = self._mu[idx], self._std[idx, :, None], self._z[idx][:, None]
            out = (mu[:, :, 0, None] + std * z[..., 0], mu[:, :, 1, None] + std * z[..., 1])
            self._centres[key] = out
        return out

    # --- per-subset distances [S, K, T, N] ------------------------------------------------
    def _d2(self, idx: np.ndarray, pts: np.ndarray) -> np.ndarray:
        p = pts.reshape(self.k, self.t, 2)
        cx, cy = self._xy(idx)
        dx = p[None, :, :, 0, None] - cx[:, None]
        dy = p[None, :, :, 1, None] - cy[:, None]
        dx *= dx
        dy *= dy
        dx += dy
        return dx

    def _seg_d2(self, idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        pa, pb = a.reshape(self.k, self.t, 2), b.reshape(self.k, self.t, 2)
        seg = tuple(v[None, :, :, None] for v in (pa[..., 0], pa[..., 1], pb[..., 0], pb[..., 1]))
        cx, cy = self._xy(idx)
        return kernels.point_segment_d2(cx[:, None], cy[:, None], seg)

    def _flat(self, v: np.ndarray) -> np.ndarray:
        return v.reshape(self.k * self.t, -1)

    @lazy
    def _compiled_inputs(self) -> tuple[np.ndarray, ...]:
        """The agents' arrays as :func:`compiled.agent_min_distance` takes them (contiguous)."""
        c = np.ascontiguousarray
        return (
            c(self._agents.positions, dtype=np.float64),
            c(self._std, dtype=np.float64),
            c(self._z, dtype=np.float64),
            c(self.valid, dtype=bool),
        )

    def _min_dist(self, pts: np.ndarray) -> np.ndarray:
        """``[K, T, N]`` distance to the nearest disc (0 inside; the absent default where no agent is valid)."""
        return compiled.agent_min_distance(
            np.ascontiguousarray(pts.reshape(self.k, self.t, 2), dtype=np.float64),
            *self._compiled_inputs,
            float(self.r),
            float(self.config.absent_distance),
        )

    @lazy
    def dist_x(self) -> np.ndarray:
        return self._min_dist(self.s.x)

    @lazy
    def dist_next(self) -> np.ndarray:
        return self._min_dist(self.s.next)

    def _any_within(self, idx: np.ndarray, d2: np.ndarray | None) -> np.ndarray:
        if d2 is None or len(idx) == 0:
            return np.zeros((self.k, self.t, self._n), dtype=bool)
        return np.logical_or.reduce(d2 <= self.r * self.r, axis=0)

    def relation(self, name: str) -> np.ndarray:
        if name == "distance":
            return self._flat(self.dist_x)
        if name == "approaches":
            return self._flat(self.dist_next < self.dist_x)
        r = self.r
        step = self._near_step
        ray = self._near_ray if name == "faces" else step
        if name in ("over", "enters", "exits"):
            a = self._any_within(step, self._d2(step, self.s.x) if len(step) else None)
            if name == "over":
                return self._flat(a)
            b = self._any_within(step, self._d2(step, self.s.next) if len(step) else None)
            return self._flat(~a & b if name == "enters" else a & ~b)
        if name == "intersects":
            hit = self._any_within(step, self._seg_d2(step, self.s.x, self.s.next) if len(step) else None)
            return self._flat(hit)
        if name == "crosses":
            if len(step) == 0:
                return np.zeros((self.k * self.t, self._n))
            seg = self._seg_d2(step, self.s.x, self.s.next) < r * r
            ends = np.maximum(self._d2(step, self.s.x), self._d2(step, self.s.next)) > r * r
            return self._flat(np.logical_or.reduce(seg & ends, axis=0))
        if name == "faces":
            hit = self._any_within(ray, self._seg_d2(ray, self.s.x, self.s.ray_end) if len(ray) else None)
            return self._flat(hit & self.s.moving.reshape(self.k, self.t, 1))
        if name in ("follows", "opposes"):
            idx = self._nearest
            nearest = idx[np.argmin(self._d2(idx, self.s.x), axis=0)]  # [K, T, N] agent index
            vt = self.velocities[nearest, np.arange(self.t)[None, :, None]]  # [K, T, N, 2]
            speed = np.linalg.norm(vt, axis=-1, keepdims=True)
            ok = speed >= self.config.heading_min_speed
            unit = np.where(ok, vt / np.where(speed > 0, speed, 1.0), 0.0)
            cos = np.einsum("ktnc,ktc->ktn", unit, self.s.heading.reshape(self.k, self.t, 2))
            return self._flat(np.clip(cos if name == "follows" else -cos, 0.0, 1.0))
        raise KeyError(f"unknown relation {name!r}")
