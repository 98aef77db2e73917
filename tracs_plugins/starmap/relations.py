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

from functools import cached_property

import numpy as np

from . import kernels
from .agents import AgentSet
from .config import StarMapConfig
from .geometry import AREA, MapFeature

__all__ = ["MapProbe", "AgentProbe", "absent_value"]

_FAR = 1e9  # metres


def absent_value(relation: str, config: StarMapConfig) -> float:
    """The value of a relation to a feature type the scene does not have."""
    return float(config.absent_distance) if relation == "distance" else 0.0


class _States:
    """M states: positions, next positions, look-ahead ends, unit headings, moving flags."""

    def __init__(
        self, x: np.ndarray, velocity: np.ndarray, moving: np.ndarray, config: StarMapConfig
    ) -> None:
        self.x = x
        self.next = x + config.dt * velocity
        speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
        self.heading = np.where(moving[:, None], velocity / np.where(speed > 0, speed, 1.0), 0.0)
        self.moving = moving
        self.ray_end = x + config.faces_range * self.heading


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
    @cached_property
    def _window(self) -> float:
        return 2.0 * float(np.sqrt((self.d**2).sum(axis=1)).max()) + 1e-9

    @cached_property
    def _near_x(self) -> kernels.NearPairs:
        return kernels.near_pairs(self.s.x, self.f.edges, self._window)

    @cached_property
    def _near_next(self) -> kernels.NearPairs:
        return kernels.near_pairs(self.s.next, self.f.edges, self._window)

    def _edge_dist(self, pts: np.ndarray, near: kernels.NearPairs, over: np.ndarray | None) -> np.ndarray:
        rows = None
        if over is not None:  # areas: samples inside have distance 0, skip centres inside for all samples
            rows = ~over.all(axis=1)
        return kernels.nearest_distance(pts, self.d, self.f.edges, near=near, rows=rows)

    @cached_property
    def over_x(self) -> np.ndarray:
        if self.f.kind == AREA:
            return kernels.inside(self.f.prepared, self.s.x, self.d, self.f.edges, near=self._near_x)
        return self.distance_x <= self.config.line_tolerance

    @cached_property
    def over_next(self) -> np.ndarray:
        if self.f.kind == AREA:
            return kernels.inside(self.f.prepared, self.s.next, self.d, self.f.edges, near=self._near_next)
        return self.distance_next <= self.config.line_tolerance

    @cached_property
    def distance_x(self) -> np.ndarray:
        """Shapely distance at x (0 inside an area)."""
        if self.f.kind == AREA:
            return np.where(self.over_x, 0.0, self._edge_dist(self.s.x, self._near_x, self.over_x))
        return self._edge_dist(self.s.x, self._near_x, None)

    @cached_property
    def distance_next(self) -> np.ndarray:
        if self.f.kind == AREA:
            return np.where(
                self.over_next, 0.0, self._edge_dist(self.s.next, self._near_next, self.over_next)
            )
        return self._edge_dist(self.s.next, self._near_next, None)

    @cached_property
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

    @cached_property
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
        """``[M, N]`` samples of relation ``name``."""
        if name == "over":
            return self.over_x.astype(np.float64)
        if name == "distance":
            return self.distance_x
        if name == "approaches":
            if self.config.approach_metric == "vertices":  # the paper's min over vertices V_f
                v = self.f.vertices
                now = kernels.nearest_distance(self.s.x, self.d, v)
                nxt = kernels.nearest_distance(self.s.next, self.d, v)
                return (nxt < now).astype(np.float64)
            return (self.distance_next < self.distance_x).astype(np.float64)
        if name == "enters":
            return (~self.over_x & self.over_next).astype(np.float64)
        if name == "exits":
            return (self.over_x & ~self.over_next).astype(np.float64)
        if name == "intersects":
            return self._segment_meets(self.s.next, self.over_next if self.f.kind == AREA else None).astype(
                np.float64
            )
        if name == "crosses":
            touch, proper = self.step_hits
            if self.f.kind == AREA:
                return ((self.over_x != self.over_next) | proper).astype(np.float64)
            return proper.astype(np.float64)
        if name == "follows":
            return np.clip(self.cos, 0.0, 1.0)
        if name == "opposes":
            return np.clip(-self.cos, 0.0, 1.0)
        if name == "faces":
            meets = self._segment_meets(self.s.ray_end, None)
            return (meets & self.s.moving[:, None]).astype(np.float64)
        raise KeyError(f"unknown relation {name!r}")


class AgentProbe:
    """Relations of states (k, t) to the agents of one class at the same future step t.

    Agent a's n-th sample at step t is ``mu[a, t] + std[a, t] * z[n, a]``: one standard-normal
    draw per agent and sample, scaled by the horizon's std, so a sample is a coherent
    trajectory per agent. Agents are discs of the class's radius.

    Arrays are laid out ``[A, K, T, N]`` (agents first, so reductions over agents are
    element-wise) and only agents that can matter are expanded: for the nearest-agent
    relations those whose lower-bound distance beats the best upper bound, for the
    "within the disc" relations those that can come within reach at all.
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
        valid = agents.valid  # [A, T]
        mu = np.where(valid[..., None], agents.positions, _FAR)  # invalid agents parked far away (finite)
        spread = agents.std * np.sqrt((z**2).sum(-1)).max(axis=0)[:, None]  # [A, T] max sample displacement
        self.cx = mu[:, :, 0, None] + agents.std[..., None] * z.transpose(1, 0, 2)[:, None, :, 0]  # [A, T, N]
        self.cy = mu[:, :, 1, None] + agents.std[..., None] * z.transpose(1, 0, 2)[:, None, :, 1]
        self.velocities = agents.velocities  # [A, T, 2]
        self.valid = valid
        x = states.x.reshape(k, t, 2)
        nxt = states.next.reshape(k, t, 2)
        # [A, K, T] distances of the states (and next states) to the agents' mean positions
        self._mean_x = np.hypot(x[None, ..., 0] - mu[:, None, :, 0], x[None, ..., 1] - mu[:, None, :, 1])
        self._mean_next = np.hypot(
            nxt[None, ..., 0] - mu[:, None, :, 0], nxt[None, ..., 1] - mu[:, None, :, 1]
        )
        self._spread = spread[:, None, :]  # [A, 1, T]
        step_len = np.linalg.norm(nxt - x, axis=-1)  # [K, T]
        reach = self.r + self._spread
        self._near_step = np.flatnonzero((self._mean_x - reach <= step_len[None]).any(axis=(1, 2)))
        self._near_ray = np.flatnonzero((self._mean_x - reach <= config.faces_range).any(axis=(1, 2)))
        best = []
        for dm in (self._mean_x, self._mean_next):
            ub = (dm + self._spread).min(axis=0, keepdims=True)
            best.append(((dm - self._spread) <= ub).any(axis=(1, 2)))
        self._nearest = np.flatnonzero(best[0] | best[1])

    # --- per-subset distances [S, K, T, N] ------------------------------------------------
    def _d2(self, idx: np.ndarray, pts: np.ndarray) -> np.ndarray:
        p = pts.reshape(self.k, self.t, 2)
        dx = p[None, :, :, 0, None] - self.cx[idx][:, None]
        dy = p[None, :, :, 1, None] - self.cy[idx][:, None]
        return dx * dx + dy * dy

    def _seg_d2(self, idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        pa, pb = a.reshape(self.k, self.t, 2), b.reshape(self.k, self.t, 2)
        seg = tuple(v[None, :, :, None] for v in (pa[..., 0], pa[..., 1], pb[..., 0], pb[..., 1]))
        return kernels.point_segment_d2(self.cx[idx][:, None], self.cy[idx][:, None], seg)

    def _flat(self, v: np.ndarray) -> np.ndarray:
        return v.reshape(self.k * self.t, -1)

    def _min_dist(self, idx: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """``[K, T, N]`` distance to the nearest disc (0 inside)."""
        absent = float(self.config.absent_distance)
        if len(idx) == 0:
            return np.full((self.k, self.t, self.cx.shape[-1]), absent)
        d = np.maximum(np.sqrt(np.minimum.reduce(self._d2(idx, pts), axis=0)) - self.r, 0.0)
        return np.where(d > _FAR / 2, absent, d)  # no valid agent at that step: the absent default

    @cached_property
    def dist_x(self) -> np.ndarray:
        return self._min_dist(self._nearest, self.s.x)

    @cached_property
    def dist_next(self) -> np.ndarray:
        return self._min_dist(self._nearest, self.s.next)

    def _any_within(self, idx: np.ndarray, d2: np.ndarray | None) -> np.ndarray:
        if d2 is None or len(idx) == 0:
            return np.zeros((self.k, self.t, self.cx.shape[-1]), dtype=bool)
        return np.logical_or.reduce(d2 <= self.r * self.r, axis=0)

    def relation(self, name: str) -> np.ndarray:
        r = self.r
        step, ray = self._near_step, self._near_ray
        if name == "distance":
            return self._flat(self.dist_x)
        if name == "approaches":
            return self._flat(self.dist_next < self.dist_x).astype(np.float64)
        if name in ("over", "enters", "exits"):
            a = self._any_within(step, self._d2(step, self.s.x) if len(step) else None)
            if name == "over":
                return self._flat(a).astype(np.float64)
            b = self._any_within(step, self._d2(step, self.s.next) if len(step) else None)
            return self._flat(~a & b if name == "enters" else a & ~b).astype(np.float64)
        if name == "intersects":
            hit = self._any_within(step, self._seg_d2(step, self.s.x, self.s.next) if len(step) else None)
            return self._flat(hit).astype(np.float64)
        if name == "crosses":
            if len(step) == 0:
                return np.zeros((self.k * self.t, self.cx.shape[-1]))
            seg = self._seg_d2(step, self.s.x, self.s.next) < r * r
            ends = np.maximum(self._d2(step, self.s.x), self._d2(step, self.s.next)) > r * r
            return self._flat(np.logical_or.reduce(seg & ends, axis=0)).astype(np.float64)
        if name == "faces":
            hit = self._any_within(ray, self._seg_d2(ray, self.s.x, self.s.ray_end) if len(ray) else None)
            return self._flat(hit & self.s.moving.reshape(self.k, self.t, 1)).astype(np.float64)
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
