"""Slow, obviously correct reference StaR Map: shapely, one point and one sampled map at a time.

It follows the definitions literally: it *moves the map* (``shapely.affinity.translate``
of every geometry by the sample's offset) and queries the unmoved state, so it also checks
the fast path's "sample the points, not the map" shortcut. Kinematics come from explicit
per-state loops. It is the ground truth of the agreement tests and the secondary,
per-point line of ``tools/bench_starmap.py`` (whose fair baseline is the vectorised
``tools/starmap_shapely_baseline.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely
from shapely.affinity import translate
from shapely.geometry import LineString, Point

from tracs_plugins.starmap import StarMap
from tracs_plugins.starmap.geometry import AREA
from tracs_plugins.vocabulary import AGENT_FEATURES, lookup

TIE_EPS = 1e-6


def reference_velocity(traj: np.ndarray, history: np.ndarray, dt: float) -> np.ndarray:
    """``[K, T, 2]`` backward differences, state by state (history's last point before t=0)."""
    k, t = traj.shape[:2]
    vel = np.zeros((k, t, 2))
    for i in range(k):
        for j in range(t):
            prev = history[-1] if j == 0 else traj[i, j - 1]
            vel[i, j] = (traj[i, j] - prev) / dt
    return vel


def reference_kinematics(
    traj: np.ndarray, history: np.ndarray, dt: float, min_speed: float
) -> dict[str, np.ndarray]:
    """Speed (km/h), acceleration ((km/h)/s), |yaw rate| (rad/s) by explicit loops."""
    k, t = traj.shape[:2]
    out = {n: np.zeros((k, t)) for n in ("speed", "acceleration", "yaw_rate")}
    for i in range(k):
        pts = [history[-2], history[-1]] + [traj[i, j] for j in range(t)]
        for j in range(t):
            p0, p1, p2 = pts[j], pts[j + 1], pts[j + 2]
            v_prev = (p1 - p0) / dt
            v_now = (p2 - p1) / dt
            s_prev, s_now = math.hypot(*v_prev), math.hypot(*v_now)
            out["speed"][i, j] = s_now * 3.6
            out["acceleration"][i, j] = (s_now - s_prev) * 3.6 / dt
            if s_prev >= min_speed and s_now >= min_speed:
                a = math.atan2(v_now[1], v_now[0]) - math.atan2(v_prev[1], v_prev[0])
                a = (a + math.pi) % (2 * math.pi) - math.pi
                out["yaw_rate"][i, j] = abs(a) / dt
    return out


def _segment(a: np.ndarray, b: np.ndarray) -> Any:
    return Point(a) if np.allclose(a, b, rtol=0, atol=0) else LineString([a, b])


class ReferenceMap:
    """One sampled map of one static feature type: the geometries translated by ``offset``."""

    def __init__(self, feature: Any, offset: np.ndarray) -> None:
        self.source = feature  # (keeps it alive: see _sampled_map)
        self.kind = feature.kind
        dx, dy = float(offset[0]), float(offset[1])
        self.geometry = translate(feature.geometry, dx, dy)
        self.components = [translate(c, dx, dy) for c in feature.components]
        self._dirs = feature.directions
        self._offset = (dx, dy)
        self._dir_lines: Any = None

    def _directions(self) -> tuple[np.ndarray, np.ndarray]:
        """The translated central-line segments (built on first use: only follows/opposes need them)."""
        dirs = self._dirs
        if self._dir_lines is None:
            dx, dy = self._offset
            self._dir_lines = np.array(
                [LineString([(s[0] + dx, s[1] + dy), (s[2] + dx, s[3] + dy)]) for s in dirs], dtype=object
            )
        units = (dirs[:, 2:] - dirs[:, :2]) / np.linalg.norm(dirs[:, 2:] - dirs[:, :2], axis=1, keepdims=True)
        return self._dir_lines, units

    def over(self, p: np.ndarray, tol: float) -> bool:
        if self.kind == AREA:
            return bool(self.geometry.contains(Point(p)))
        return bool(self.geometry.distance(Point(p)) <= tol)

    def distance(self, p: np.ndarray) -> float:
        return float(self.geometry.distance(Point(p)))

    def vertex_distance(self, p: np.ndarray) -> float:
        """Distance to the nearest vertex of the (translated) geometry: the paper's min over V_f."""
        if getattr(self, "_vertex_points", None) is None:
            self._vertex_points = shapely.MultiPoint(shapely.get_coordinates(self.geometry))
        return float(self._vertex_points.distance(Point(p)))

    def meets(self, a: np.ndarray, b: np.ndarray, tol: float) -> bool:
        seg = _segment(a, b)
        if self.kind == AREA:
            return bool(seg.intersects(self.geometry))
        return bool(seg.distance(self.geometry) <= tol)

    def crosses(self, a: np.ndarray, b: np.ndarray) -> bool:
        seg = _segment(a, b)
        if seg.geom_type == "Point":
            return False
        return any(bool(seg.crosses(c)) for c in self.components)

    def _vertex_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vertex of the translated central lines (as shapely Points) with next(v) - v as a unit."""
        if getattr(self, "_vertex_cache", None) is None:
            dx, dy = self._offset
            segs = self._dirs
            vertices, dirs = [], []
            for i, s in enumerate(segs):  # walk the polylines vertex by vertex
                vertices.append(Point(s[0] + dx, s[1] + dy))
                dirs.append((s[2:] - s[:2]) / np.linalg.norm(s[2:] - s[:2]))
                if i == len(segs) - 1 or not np.array_equal(segs[i + 1, :2], s[2:]):  # a line's last vertex
                    vertices.append(Point(s[2] + dx, s[3] + dy))
                    dirs.append(np.zeros(2))
            self._vertex_cache = (np.array(vertices, dtype=object), np.array(dirs))
        return self._vertex_cache

    def vertex_cos(self, p: np.ndarray, heading: np.ndarray) -> float:
        """The paper's literal follows: closest vertex v' of the central lines, direction next(v') - v'."""
        if len(self._dirs) == 0:
            return 0.0
        vertices, dirs = self._vertex_table()
        d = shapely.distance(vertices, Point(p))
        t = dirs[d <= d.min() + TIE_EPS].sum(axis=0)
        n = math.hypot(*t)
        return float(np.dot(t / n, heading)) if n > 1e-9 else 0.0

    def cos(self, p: np.ndarray, heading: np.ndarray) -> float:
        if len(self._dirs) == 0:
            return 0.0
        lines, units = self._directions()
        d = shapely.distance(lines, Point(p))
        tied = d <= d.min() + TIE_EPS
        t = units[tied].sum(axis=0)
        n = math.hypot(*t)
        return float(np.dot(t / n, heading)) if n > 1e-9 else 0.0


_MAPS: dict[tuple, ReferenceMap] = {}


def _sampled_map(feature: Any, offset: np.ndarray) -> ReferenceMap:
    """Translated copies are reused across relations (building them is the slow part).

    Keyed by the feature's ``id``; the entry keeps the feature alive, so no other feature
    can reuse that id while the entry exists (a freed feature's id is often handed to the
    next one made, e.g. by the next test, whose zero offsets would then hit a stale copy).
    """
    key = (id(feature), float(offset[0]), float(offset[1]))
    hit = _MAPS.get(key)
    if hit is None or hit.source is not feature:
        if len(_MAPS) > 4096:
            _MAPS.clear()
        hit = _MAPS[key] = ReferenceMap(feature, offset)
    return hit


def reference_relation_samples(
    starmap: StarMap, features: Any, key: str, traj: np.ndarray, history: np.ndarray
) -> np.ndarray:
    """``[K, T, N]`` samples of atom ``key`` for every state and sampled map, one at a time."""
    cfg = starmap.config
    voc = lookup(key)
    assert voc is not None and voc.argument is not None
    relation, feature = voc.name, voc.argument
    vel = reference_velocity(traj, history, cfg.dt)
    k, t = traj.shape[:2]
    n_samples = cfg.num_samples
    out = np.zeros((k, t, n_samples))
    if feature in AGENT_FEATURES:
        agents = features.agents.at_steps(feature, t, cfg)
        if agents.count == 0:
            out[:] = cfg.absent_distance if relation == "distance" else 0.0
            return out
        z = starmap.agent_draws(feature, agents.count)
        for n in range(n_samples):
            for j in range(t):
                centers = [
                    Point(agents.positions[a, j] + agents.std[a, j] * z[n, a])
                    for a in range(agents.count)
                    if agents.valid[a, j]
                ]
                vels = [agents.velocities[a, j] for a in range(agents.count) if agents.valid[a, j]]
                for i in range(k):
                    out[i, j, n] = _agent_relation(
                        relation, centers, vels, traj[i, j], vel[i, j], agents.radius, cfg
                    )
        return out
    mf = features.map_features[feature]
    if not mf.present:
        out[:] = cfg.absent_distance if relation == "distance" else 0.0
        return out
    offsets = starmap.map_offsets(feature)
    for n in range(n_samples):
        m = _sampled_map(mf, offsets[n])  # the n-th sampled map
        for i in range(k):
            for j in range(t):
                out[i, j, n] = _map_relation(relation, m, traj[i, j], vel[i, j], cfg)
    return out


def _heading(v: np.ndarray, min_speed: float) -> tuple[np.ndarray, bool]:
    s = math.hypot(*v)
    return (v / s, True) if s >= min_speed else (np.zeros(2), False)


def _map_relation(relation: str, m: ReferenceMap, x: np.ndarray, v: np.ndarray, cfg: Any) -> float:
    x2 = x + cfg.dt * v
    tol = cfg.line_tolerance
    if relation == "over":
        return float(m.over(x, tol))
    if relation == "distance":
        return m.distance(x)
    if relation == "approaches":
        if cfg.approach_metric == "vertices":
            return float(m.vertex_distance(x2) < m.vertex_distance(x))
        return float(m.distance(x2) < m.distance(x))
    if relation == "enters":
        return float(not m.over(x, tol) and m.over(x2, tol))
    if relation == "exits":
        return float(m.over(x, tol) and not m.over(x2, tol))
    if relation == "intersects":
        return float(m.meets(x, x2, tol))
    if relation == "crosses":
        return float(m.crosses(x, x2))
    heading, moving = _heading(v, cfg.heading_min_speed)
    if relation in ("follows", "opposes"):
        if not moving:
            return 0.0
        c = m.vertex_cos(x, heading) if cfg.follows_metric == "vertex" else m.cos(x, heading)
        return min(max(c if relation == "follows" else -c, 0.0), 1.0)
    if relation == "faces":
        return float(moving and m.meets(x, x + cfg.faces_range * heading, tol))
    raise KeyError(relation)


def _agent_relation(
    relation: str, centers: list, vels: list, x: np.ndarray, v: np.ndarray, r: float, cfg: Any
) -> float:
    x2 = x + cfg.dt * v
    if not centers:
        return cfg.absent_distance if relation == "distance" else 0.0

    def dist(p: np.ndarray) -> float:
        return min(max(c.distance(Point(p)) - r, 0.0) for c in centers)

    def over(p: np.ndarray) -> bool:
        return any(c.distance(Point(p)) <= r for c in centers)

    heading, moving = _heading(v, cfg.heading_min_speed)
    if relation == "distance":
        return dist(x)
    if relation == "over":
        return float(over(x))
    if relation == "approaches":
        return float(dist(x2) < dist(x))
    if relation == "enters":
        return float(not over(x) and over(x2))
    if relation == "exits":
        return float(over(x) and not over(x2))
    seg = _segment(x, x2)
    if relation == "intersects":
        return float(any(seg.distance(c) <= r for c in centers))
    if relation == "crosses":
        return float(
            any(seg.distance(c) < r and max(c.distance(Point(x)), c.distance(Point(x2))) > r for c in centers)
        )
    if relation == "faces":
        ray = _segment(x, x + cfg.faces_range * heading)
        return float(moving and any(ray.distance(c) <= r for c in centers))
    if relation in ("follows", "opposes"):
        if not moving:
            return 0.0
        nearest = int(np.argmin([c.distance(Point(x)) for c in centers]))
        u, ok = _heading(vels[nearest], cfg.heading_min_speed)
        if not ok:
            return 0.0
        c = float(np.dot(u, heading))
        return min(max(c if relation == "follows" else -c, 0.0), 1.0)
    raise KeyError(relation)
