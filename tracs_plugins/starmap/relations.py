"""The ten transitional relations of one feature type, per state and sampled map.

A probe answers ``relation -> [M, N]`` samples (0/1 or a degree in [0, 1] for
Probability relations, metres for ``distance``) for M states with positions ``x``,
extrapolated next positions ``x' = x + dt * x_dot`` and the N samples of the feature.
Shared intermediate results (distance at x and x', inside tests, segment hits) are
computed once per probe and reused by every relation that needs them.

Definitions (appendix A.1 of the paper, choices it leaves open in ``docs/starmap.md``):

- over: x in the area (areas); within ``line_tolerance`` (lines); inside the disc (agents).
- distance: shapely distance (0 inside an area).
- approaches: distance(x') < distance(x).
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

    def __init__(self, x: np.ndarray, velocity: np.ndarray, moving: np.ndarray, config: StarMapConfig) -> None:
        self.x = x
        self.next = x + config.dt * velocity
        speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
        self.heading = np.where(moving[:, None], velocity / np.where(speed > 0, speed, 1.0), 0.0)
        self.moving = moving
        self.ray_end = x + config.faces_range * self.heading


class MapProbe:
    """Relations of M states to one static feature type under its N sampled placements."""

    def __init__(self, feature: MapFeature, states: _States, offsets: np.ndarray, config: StarMapConfig) -> None:
        self.f = feature
        self.s = states
        self.d = offsets
        self.config = config

    # --- shared intermediates -------------------------------------------------------------
    @cached_property
    def edge_dist_x(self) -> np.ndarray:
        return kernels.nearest_distance(self.s.x, self.d, self.f.edges)

    @cached_property
    def edge_dist_next(self) -> np.ndarray:
        return kernels.nearest_distance(self.s.next, self.d, self.f.edges)

    @cached_property
    def over_x(self) -> np.ndarray:
        if self.f.kind == AREA:
            return kernels.inside(self.f.prepared, self.s.x, self.d, self.f.edges)
        return self.edge_dist_x <= self.config.line_tolerance

    @cached_property
    def over_next(self) -> np.ndarray:
        if self.f.kind == AREA:
            return kernels.inside(self.f.prepared, self.s.next, self.d, self.f.edges)
        return self.edge_dist_next <= self.config.line_tolerance

    def _distance(self, at_next: bool) -> np.ndarray:
        d = self.edge_dist_next if at_next else self.edge_dist_x
        if self.f.kind == AREA:
            return np.where(self.over_next if at_next else self.over_x, 0.0, d)
        return d

    @cached_property
    def step_hits(self) -> tuple[np.ndarray, np.ndarray]:
        return kernels.segment_hits(self.s.x, self.s.next, self.d, self.f.edges)

    def _segment_meets(self, end: np.ndarray, over_end: np.ndarray | None) -> np.ndarray:
        if self.f.kind == AREA:
            touch, _ = self.step_hits if end is self.s.next else kernels.segment_hits(self.s.x, end, self.d, self.f.edges)
            if over_end is None:
                over_end = kernels.inside(self.f.prepared, end, self.d, self.f.edges)
            return self.over_x | over_end | touch
        return kernels.segment_distance_within(self.s.x, end, self.d, self.f.edges, self.config.line_tolerance)

    @cached_property
    def cos(self) -> np.ndarray:
        if len(self.f.directions) == 0:
            return np.zeros((len(self.s.x), len(self.d)))
        tangent = kernels.nearest_tangent(self.s.x, self.d, self.f.directions)
        return np.einsum("mnc,mc->mn", tangent, self.s.heading)

    # --- relations ------------------------------------------------------------------------
    def relation(self, name: str) -> np.ndarray:
        """``[M, N]`` samples of relation ``name``."""
        if name == "over":
            return self.over_x.astype(np.float64)
        if name == "distance":
            return self._distance(False)
        if name == "approaches":
            return (self._distance(True) < self._distance(False)).astype(np.float64)
        if name == "enters":
            return (~self.over_x & self.over_next).astype(np.float64)
        if name == "exits":
            return (self.over_x & ~self.over_next).astype(np.float64)
        if name == "intersects":
            return self._segment_meets(self.s.next, self.over_next if self.f.kind == AREA else None).astype(np.float64)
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
    """

    def __init__(self, agents: AgentSet, states: _States, shape_kt: tuple[int, int], z: np.ndarray, config: StarMapConfig) -> None:
        k, t = shape_kt
        self.k, self.t = k, t
        self.s = states
        self.config = config
        self.r = agents.radius
        # sampled centres [N, A, T, 2]; invalid agents parked far away (finite: no inf-inf NaNs)
        c = agents.positions[None] + agents.std[None, ..., None] * z[:, :, None, :]
        self.centers = np.where(agents.valid[None, ..., None], c, _FAR)
        self.velocities = agents.velocities  # [A, T, 2]

    def _view(self, pts: np.ndarray) -> np.ndarray:
        return pts.reshape(self.k, self.t, 2)

    def _center_dist(self, pts: np.ndarray) -> np.ndarray:
        """``[K, T, N, A]`` distances of points ``[M, 2]`` to every sampled agent centre at their step."""
        p = self._view(pts)[:, :, None, None, :]  # [K, T, 1, 1, 2]
        c = np.transpose(self.centers, (2, 0, 1, 3))[None]  # [1, T, N, A, 2]
        return np.sqrt(((p - c) ** 2).sum(-1))

    def _seg_dist(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``[K, T, N, A]`` distance of segments a->b to the agent centres at their step."""
        c = np.transpose(self.centers, (2, 0, 1, 3))[None]
        pa, pb = self._view(a)[:, :, None, None, :], self._view(b)[:, :, None, None, :]
        seg = (pa[..., 0], pa[..., 1], pb[..., 0], pb[..., 1])
        return np.sqrt(kernels.point_segment_d2(c[..., 0], c[..., 1], seg))

    def _flat(self, v: np.ndarray) -> np.ndarray:
        return v.reshape(self.k * self.t, -1)

    @cached_property
    def dist_x(self) -> np.ndarray:
        return self._center_dist(self.s.x)

    @cached_property
    def dist_next(self) -> np.ndarray:
        return self._center_dist(self.s.next)

    def _min(self, d: np.ndarray) -> np.ndarray:
        if d.shape[-1] == 0:
            return np.full(d.shape[:-1], np.inf)
        return d.min(axis=-1)

    def relation(self, name: str) -> np.ndarray:
        r = self.r
        if name == "distance":
            return self._flat(np.maximum(self._min(self.dist_x) - r, 0.0))
        if name == "over":
            return self._flat(self._min(self.dist_x) <= r).astype(np.float64)
        if name == "approaches":
            return self._flat(np.maximum(self._min(self.dist_next) - r, 0) < np.maximum(self._min(self.dist_x) - r, 0)).astype(np.float64)
        if name in ("enters", "exits"):
            a, b = self._min(self.dist_x) <= r, self._min(self.dist_next) <= r
            return self._flat(~a & b if name == "enters" else a & ~b).astype(np.float64)
        if name == "intersects":
            return self._flat(self._min(self._seg_dist(self.s.x, self.s.next)) <= r).astype(np.float64)
        if name == "crosses":
            seg = self._seg_dist(self.s.x, self.s.next)
            out = (seg < r) & (np.maximum(self.dist_x, self.dist_next) > r)
            return self._flat(out.any(axis=-1)).astype(np.float64)
        if name == "faces":
            hit = self._min(self._seg_dist(self.s.x, self.s.ray_end)) <= r
            moving = self.s.moving.reshape(self.k, self.t, 1)
            return self._flat(hit & moving).astype(np.float64)
        if name in ("follows", "opposes"):
            d = self.dist_x  # [K, T, N, A]
            if d.shape[-1] == 0:
                return np.zeros((self.k * self.t, d.shape[2]))
            nearest = d.argmin(axis=-1)  # [K, T, N]
            v = np.transpose(self.velocities, (1, 0, 2))  # [T, A, 2]
            vt = v[np.arange(self.t)[None, :, None], nearest]  # [K, T, N, 2]
            speed = np.linalg.norm(vt, axis=-1)
            unit = np.where(speed[..., None] >= self.config.heading_min_speed, vt / np.where(speed > 0, speed, 1.0)[..., None], 0.0)
            cos = np.einsum("ktnc,ktc->ktn", unit, self._view(self.s.heading))
            return self._flat(np.clip(cos if name == "follows" else -cos, 0.0, 1.0))
        raise KeyError(f"unknown relation {name!r}")
