"""A vectorised shapely 2 StaR Map for the atoms of the seven paper rules: the fair baseline.

This is what a competent shapely 2 user would write to compute the same atom values as
:class:`tracs_plugins.starmap.StarMap` for the atoms that the seven paper rule files read
(``over`` / ``distance`` / ``approaches`` of area features and of other agents, plus
``speed`` / ``acceleration`` / ``yaw_rate`` and the ``is_<class>`` context atoms), with the
same semantics and the same samples:

- Geometry is built from the loaded Scene's av2 map objects: lane polygons (right boundary
  + reversed left boundary, av2's ``polygon_boundary`` ring) grouped by ``lane_type``,
  ``is_intersection`` lanes, drivable areas, crossings (edge1 + reversed edge2), each
  ``shapely.make_valid``-ed, merged with ``shapely.union_all`` and ``shapely.prepare``-d.
  Only the feature types the asked atoms need are built. (An ``STRtree`` of the lane
  polygons, ``query_nearest(..., return_distance=True)`` and ``query(predicate="within")``,
  skips the union but was 1.4-2.5x slower on the real scenario, so the union it is.)
- The n-th sampled map translates feature type f by ``d_n = StarMap.map_offsets(f)[n]``;
  as in our design, translating the geometry by d equals translating the query by -d, so
  every query is one array call over all K x T x N points ``x - d_n``:
  ``shapely.contains_xy(prepared, px, py)`` for ``over`` and
  ``shapely.distance(prepared, shapely.points(px, py))`` for ``distance`` (0 inside).
  ``approaches`` compares the distances at ``x' = x + dt * x_dot`` and at ``x``.
- Other agents: the same constant-velocity extrapolation from each track's last observed
  state (at most ``agent_max_staleness_steps`` old), the same per-sample draws
  (``StarMap.agent_draws``) and per-class disc radii; distances from the K x T x N query
  points to the A x T x N sampled centres are plain NumPy broadcasting (point-to-point
  distances need no GEOS call; ``shapely.distance`` on those point arrays gives the same
  numbers, ~25x slower here).
- Kinematics are the same NumPy finite differences (the history's last two points must be
  finite; the fast path also extrapolates when they are not); moments are NumPy means (Bernoulli p)
  and standard deviations (Normal) over the N samples.

``tests/starmap/test_shapely_baseline.py`` checks it agrees with ``StarMap`` on the real
AV2 scenario; ``tools/bench_starmap.py`` times it against the fast path.

    baseline = ShapelyStarMap(StarMapConfig(num_samples=32))
    built = baseline.build(scene, atoms)                 # geometry, prepared; agents
    values = baseline.sources(built, trajectories, atoms)  # same forms as StarMap.sources
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from tracs_plugins.sources import Normal
from tracs_plugins.starmap import StarMap, StarMapConfig
from tracs_plugins.vocabulary import (
    AGENT_CLASSES,
    AV2_OBJECT_TYPE_TO_CLASS,
    CONTEXT_ATOMS,
    KINEMATICS,
    SourceKind,
    lookup,
)

__all__ = ["AREA_FEATURES", "RELATIONS", "BaselineScene", "ShapelyStarMap"]

#: Area feature types this baseline builds (the seven rules read drivable_area, bus_lane,
#: bike_lane, intersection, crossing; vehicle_lane comes for free).
AREA_FEATURES = ("drivable_area", "vehicle_lane", "bus_lane", "bike_lane", "intersection", "crossing")
#: Relations this baseline computes (those the seven rules read).
RELATIONS = ("over", "distance", "approaches")
_LANE_TYPES = {"VEHICLE": "vehicle_lane", "BUS": "bus_lane", "BIKE": "bike_lane"}
_KMH_PER_MS = 3.6


@dataclass
class BaselineScene:
    """What :meth:`ShapelyStarMap.build` makes of a Scene.

    Attributes:
        areas: feature type -> prepared union of its polygons (None when the map has none).
        agents: class -> (last position ``[A, 2]``, velocity ``[A, 2]``, steps since observed ``[A]``).
        focal_class: the focal agent's class (None outside AGENT_CLASSES).
        history: ``[H, 2]`` focal history.
    """

    areas: dict[str, Any]
    agents: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    focal_class: str | None
    history: np.ndarray


def _xy(polyline: Any) -> np.ndarray:
    return np.asarray(polyline.xyz, dtype=np.float64)[:, :2]


def _union(polygons: list[Any]) -> Any:
    """make_valid + union_all, keeping only the polygonal parts (as the StaR Map does); None if empty."""
    if not polygons:
        return None
    union = shapely.union_all(shapely.make_valid(np.asarray(polygons, dtype=object)))
    parts = shapely.get_parts(union)
    polys = [g for g in parts if g.geom_type == "Polygon"]
    if len(polys) != len(parts):
        union = shapely.multipolygons(polys) if polys else None
    if union is None or union.is_empty:
        return None
    shapely.prepare(union)
    return union


class ShapelyStarMap:
    """The StaR Map atoms of the paper rules, computed with shapely 2 array calls.

    Args:
        config: the StaR Map settings (samples, stds, radii, dt, ...); the samples are
            those of ``StarMap(config)``.
    """

    def __init__(self, config: StarMapConfig | None = None) -> None:
        self.config = config or StarMapConfig()
        self._samples = StarMap(self.config)  # only for map_offsets / agent_draws (seeded draws)

    # --- atoms ----------------------------------------------------------------------------
    @staticmethod
    def parse(atoms: Iterable[str] | Mapping[str, Any]) -> dict[str, SourceKind]:
        """Atom key -> source kind (as ``StarMap.sources`` reads ``atoms``); unsupported atoms raise."""
        kinds = dict(atoms) if isinstance(atoms, Mapping) else {a: None for a in atoms}
        out: dict[str, SourceKind] = {}
        for key, kind in kinds.items():
            voc = lookup(str(key))
            if voc is None:
                raise ValueError(f"atom `{key}` is not a StaR Map vocabulary atom")
            if voc.argument is not None and (
                voc.name not in RELATIONS or voc.argument not in AREA_FEATURES + AGENT_CLASSES
            ):
                raise ValueError(
                    f"atom `{key}`: this baseline covers {list(RELATIONS)} of {list(AREA_FEATURES + AGENT_CLASSES)}"
                )
            out[str(key)] = SourceKind(kind) if kind is not None else voc.kind
        return out

    # --- geometry -------------------------------------------------------------------------
    def build(self, scene: Any, atoms: Iterable[str] | Mapping[str, Any]) -> BaselineScene:
        """Shapely geometries (unions, prepared) of the asked area types, and the other agents."""
        wanted = {lookup(k).argument for k in self.parse(atoms)} - {None}
        smap = scene.static_map
        polys: dict[str, list] = {f: [] for f in AREA_FEATURES}
        if wanted & {"vehicle_lane", "bus_lane", "bike_lane", "intersection"}:
            for lane in smap.vector_lane_segments.values():
                kind = _LANE_TYPES.get(str(lane.lane_type.value).upper())
                if kind is None or not ({kind, "intersection"} & wanted):
                    continue
                ring = np.concatenate([_xy(lane.right_lane_boundary), _xy(lane.left_lane_boundary)[::-1]])
                poly = shapely.Polygon(ring)
                polys[kind].append(poly)
                if lane.is_intersection:
                    polys["intersection"].append(poly)
        if "drivable_area" in wanted:
            for da in smap.vector_drivable_areas.values():
                xy = _xy(da)
                if len(xy) >= 3:
                    polys["drivable_area"].append(shapely.Polygon(xy))
        if "crossing" in wanted:
            for pc in smap.vector_pedestrian_crossings.values():
                e1, e2 = _xy(pc.edge1), _xy(pc.edge2)
                if np.dot(e1[-1] - e1[0], e2[-1] - e2[0]) < 0:
                    e2 = e2[::-1]
                polys["crossing"].append(shapely.Polygon(np.concatenate([e1, e2[::-1]])))
        areas = {f: _union(polys[f]) for f in AREA_FEATURES if f in wanted}
        agents = self._agents(scene, wanted & set(AGENT_CLASSES))
        return BaselineScene(
            areas, agents, scene.focal_class, np.asarray(scene.focal_history, dtype=np.float64)
        )

    def _agents(self, scene: Any, classes: set[str]) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Each other agent's last observed position, velocity and age (in steps), per class."""
        cfg = self.config
        h_last = scene.num_history_steps - 1
        focal = scene.scenario.focal_track_id
        rows: dict[str, list] = {c: [] for c in classes}
        for track in scene.scenario.tracks:
            cls = AV2_OBJECT_TYPE_TO_CLASS.get(track.object_type.value)
            if cls not in rows or track.track_id == focal:
                continue
            observed = [s for s in track.object_states if int(s.timestep) <= h_last]
            if not observed:
                continue
            last = max(observed, key=lambda s: int(s.timestep))
            age = h_last - int(last.timestep)
            row = (*last.position[:2], *last.velocity[:2], age)
            if age <= cfg.agent_max_staleness_steps and np.all(np.isfinite(row)):
                rows[cls].append(row)
        out = {}
        for cls, r in rows.items():
            a = np.asarray(r, dtype=np.float64).reshape(-1, 5)
            out[cls] = (a[:, 0:2], a[:, 2:4], a[:, 4])
        return out

    # --- values ---------------------------------------------------------------------------
    def sources(
        self,
        built: BaselineScene,
        trajectories: np.ndarray,
        atoms: Iterable[str] | Mapping[str, Any],
        history: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """Atom key -> ``[K, T]`` array or ``Normal`` of two, as ``StarMap.sources`` returns them."""
        cfg = self.config
        traj = np.asarray(trajectories, dtype=np.float64)
        k, t = traj.shape[:2]
        hist = built.history if history is None else np.asarray(history, dtype=np.float64)
        kin, vel = _kinematics(traj, hist, cfg)
        nxt = traj + cfg.dt * vel
        wanted = self.parse(atoms)
        cache: dict[tuple, np.ndarray] = {}
        out: dict[str, Any] = {}
        for key, kind in wanted.items():
            voc = lookup(key)
            if voc.name in KINEMATICS:
                value = kin[voc.name]
                out[key] = Normal(value, np.zeros_like(value)) if kind == SourceKind.DENSITY else value
                continue
            if voc.name in CONTEXT_ATOMS:
                out[key] = np.full((k, t), 1.0 if built.focal_class == CONTEXT_ATOMS[voc.name] else 0.0)
                continue
            rel, feature = voc.name, voc.argument
            if rel == "approaches":
                samples = (self._value(built, feature, "distance", nxt, cache, "next")
                           < self._value(built, feature, "distance", traj, cache, "x")).astype(np.float64)  # fmt: skip
            else:
                samples = self._value(built, feature, rel, traj, cache, "x")
            mean = samples.mean(axis=-1)
            if kind == SourceKind.DENSITY:
                n = samples.shape[-1]
                ddof = cfg.std_ddof if n > cfg.std_ddof else 0
                out[key] = Normal(mean, samples.std(axis=-1, ddof=ddof))
            else:
                out[key] = mean
        return out

    def _value(
        self, built: BaselineScene, feature: str, rel: str, pts: np.ndarray, cache: dict, tag: str
    ) -> np.ndarray:
        """``[K, T, N]`` samples of ``over`` or ``distance`` at ``pts [K, T, 2]`` (cached per call)."""
        key = (feature, rel, tag)
        if key not in cache:
            if feature in AGENT_CLASSES:
                cache[key] = self._agent_value(built, feature, rel, pts)
            else:
                cache[key] = self._area_value(built.areas[feature], feature, rel, pts)
        return cache[key]

    def _area_value(self, geom: Any, feature: str, rel: str, pts: np.ndarray) -> np.ndarray:
        cfg = self.config
        n = cfg.num_samples
        if geom is None:  # absent feature type
            return np.full((*pts.shape[:2], n), cfg.absent_distance if rel == "distance" else 0.0)
        q = pts[:, :, None, :] - self._samples.map_offsets(feature)  # [K, T, N, 2]: x - d_n
        if rel == "over":
            return shapely.contains_xy(geom, q[..., 0], q[..., 1]).astype(np.float64)
        return shapely.distance(geom, shapely.points(q))  # 0 inside

    def _agent_value(self, built: BaselineScene, cls: str, rel: str, pts: np.ndarray) -> np.ndarray:
        cfg = self.config
        k, t = pts.shape[:2]
        p0, v0, age = built.agents[cls]
        if len(p0) == 0:
            return np.full((k, t, cfg.num_samples), cfg.absent_distance if rel == "distance" else 0.0)
        h = np.arange(1, t + 1)[None, :] * cfg.dt + age[:, None] * cfg.dt  # [A, T] horizon, seconds
        mu = p0[:, None, :] + v0[:, None, :] * h[..., None]  # [A, T, 2]
        std = cfg.agent_std + cfg.agent_std_growth * h  # [A, T]
        z = self._samples.agent_draws(cls, len(p0)).transpose(1, 0, 2)  # [A, N, 2]
        cx = mu[:, :, None, 0] + std[:, :, None] * z[:, None, :, 0]  # [A, T, N] sampled centres
        cy = mu[:, :, None, 1] + std[:, :, None] * z[:, None, :, 1]
        dx = pts[None, :, :, None, 0] - cx[:, None]  # [A, K, T, N]
        dy = pts[None, :, :, None, 1] - cy[:, None]
        d = np.sqrt(np.min(dx * dx + dy * dy, axis=0))  # to the nearest centre
        r = float(cfg.agent_radius[cls])
        if rel == "over":
            return (d <= r).astype(np.float64)
        return np.maximum(d - r, 0.0)


def _kinematics(
    traj: np.ndarray, hist: np.ndarray, cfg: StarMapConfig
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Speed (km/h), signed acceleration ((km/h)/s), |yaw rate| (rad/s) and velocities ``[K, T, 2]``.

    Backward differences with the history's last two points before t = 0 (both must be finite).
    """
    k = traj.shape[0]
    full = np.concatenate([np.broadcast_to(hist[-2:], (k, 2, 2)), traj], axis=1)  # [K, T+2, 2]
    vel = np.diff(full, axis=1) / cfg.dt
    speed = np.hypot(vel[..., 0], vel[..., 1])
    turn = (
        np.abs((np.diff(np.arctan2(vel[..., 1], vel[..., 0]), axis=1) + np.pi) % (2 * np.pi) - np.pi) / cfg.dt
    )
    ok = (speed[:, 1:] >= cfg.heading_min_speed) & (speed[:, :-1] >= cfg.heading_min_speed)
    kin = {
        "speed": speed[:, 1:] * _KMH_PER_MS,
        "acceleration": np.diff(speed, axis=1) * _KMH_PER_MS / cfg.dt,
        "yaw_rate": np.where(ok, turn, 0.0),
    }
    return kin, vel[:, 1:]
