"""Settings of a Transitional StaR Map: uncertainty, sampling and the choices the paper leaves open."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any

from tracs_plugins.constants import AV2_DT
from tracs_plugins.vocabulary import AGENT_CLASSES, MAP_FEATURES

__all__ = ["StarMapConfig", "DEFAULT_PLACEMENT_STD", "DEFAULT_AGENT_RADIUS"]

#: Gaussian placement std (metres, per axis) of each static feature type. Lane-level HD maps
#: such as AV2's are registered to ~0.1-0.3 m; painted marks and crossings are the least certain.
DEFAULT_PLACEMENT_STD: dict[str, float] = {
    "drivable_area": 0.2,
    "vehicle_lane": 0.2,
    "bus_lane": 0.2,
    "bike_lane": 0.2,
    "vehicle_lane_centerline": 0.2,
    "bus_lane_centerline": 0.2,
    "bike_lane_centerline": 0.2,
    "focal_lane": 0.2,
    "solid_line": 0.1,
    "dashed_line": 0.1,
    "intersection": 0.3,
    "crossing": 0.3,
}

#: Footprint radius (metres) of other agents, modelled as discs around their centre.
DEFAULT_AGENT_RADIUS: dict[str, float] = {
    "vehicle": 1.0,
    "bus": 1.3,
    "cyclist": 0.5,
    "motorcyclist": 0.5,
    "pedestrian": 0.3,
}


@dataclass(frozen=True)
class StarMapConfig:
    """How the StaR Map samples uncertain geometry and computes relations.

    Attributes:
        placement_std: per static feature type, std (m, per axis) of the Gaussian
            translation of the whole feature type (one coherent map per sample).
        num_samples: N, the number of sampled maps.
        seed: seeds the samples; the same seed gives the same maps for every atom set.
        dt: step between states in seconds (AV2: 0.1 s).
        agent_std: std (m, per axis) of other agents' positions at the last observed step.
        agent_std_growth: growth of that std per second of extrapolation horizon (m/s).
        agent_radius: per agent class, the disc radius of an agent's footprint (m).
        agent_max_staleness_steps: other agents last observed longer ago than this many
            steps before the last history step are dropped.
        line_tolerance: half-width (m) of line features for ``over``/``enters``/``exits``/
            ``intersects``/``faces``; a zero-width line would make those relations measure zero.
        faces_range: length (m) of the look-ahead ray of ``faces``.
        heading_min_speed: below this speed (m/s) the heading is undefined: ``yaw_rate`` is 0,
            ``follows``/``opposes``/``faces`` are 0.
        absent_distance: ``distance(X)`` when the scene has no feature of type X (the LLM
            prompts promise ``>100 if unknown``).
        focal_lane_max_distance: the focal lane is a lane containing the focal agent at the
            last observed step, else the best lane within this distance (m), else unknown.
        focal_lane_lookahead: metres of successor lanes appended to the focal lane.
        mixed_marks: ``"both"``, ``"solid"`` or ``"dashed"``: where SOLID_DASH/DASH_SOLID
            marks go.
        std_ddof: delta degrees of freedom of the sample std of numeric relations.
        approach_metric: ``"geometry"`` (default: the distance to X decreases) or ``"vertices"``
            (the paper's literal formula: the distance to the nearest *vertex* of X decreases).
        follows_metric: ``"segment"`` (default: direction of the nearest central-line segment)
            or ``"vertex"`` (the paper's literal ``next(v') - v'`` at the closest vertex v').
    """

    placement_std: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_PLACEMENT_STD))
    num_samples: int = 32
    seed: int = 0
    dt: float = AV2_DT
    agent_std: float = 0.2
    agent_std_growth: float = 0.5
    agent_radius: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_AGENT_RADIUS))
    agent_max_staleness_steps: int = 10
    line_tolerance: float = 0.15
    faces_range: float = 20.0
    heading_min_speed: float = 0.5
    absent_distance: float = 1000.0
    focal_lane_max_distance: float = 2.5
    focal_lane_lookahead: float = 150.0
    mixed_marks: str = "both"
    std_ddof: int = 0
    approach_metric: str = "geometry"
    follows_metric: str = "segment"

    def _complete(self, name: str, allowed: tuple[str, ...], defaults: dict[str, float]) -> dict[str, float]:
        """Fill a per-type mapping field with its defaults; unknown keys are an error naming the field."""
        given = getattr(self, name)
        unknown = set(given) - set(allowed)
        if unknown:
            raise ValueError(f"Expected `{name}` keys among {list(allowed)} but got unknown {sorted(unknown)}")
        full = {**defaults, **given}
        object.__setattr__(self, name, full)
        return full

    def __post_init__(self) -> None:
        full = self._complete("placement_std", MAP_FEATURES, DEFAULT_PLACEMENT_STD)
        radius = self._complete("agent_radius", AGENT_CLASSES, DEFAULT_AGENT_RADIUS)
        if any(v < 0 for v in full.values()) or any(v < 0 for v in radius.values()):
            raise ValueError("Expected non-negative `placement_std` and `agent_radius` values")
        if int(self.num_samples) < 1:
            raise ValueError(f"Expected `num_samples` >= 1 but got {self.num_samples}")
        if not self.dt > 0:
            raise ValueError(f"Expected `dt` > 0 seconds but got {self.dt}")
        if self.approach_metric not in ("geometry", "vertices"):
            raise ValueError(
                f"Expected `approach_metric` to be one of ['geometry', 'vertices'] but got {self.approach_metric!r}"
            )
        if self.follows_metric not in ("segment", "vertex"):
            raise ValueError(
                f"Expected `follows_metric` to be one of ['segment', 'vertex'] but got {self.follows_metric!r}"
            )
        if self.mixed_marks not in ("both", "solid", "dashed"):
            raise ValueError(
                f"Expected `mixed_marks` to be one of ['both', 'solid', 'dashed'] but got {self.mixed_marks!r}"
            )
        for name in ("agent_std", "agent_std_growth", "line_tolerance", "faces_range", "heading_min_speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"Expected `{name}` >= 0 but got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def key(self) -> str:
        """A short digest of every setting, used to cache per-scene preprocessing.

        Computed once per config object (it is asked for on every scene); the config is
        frozen and its dicts are completed in ``__post_init__`` and never changed after.
        """
        cached = self.__dict__.get("_key")
        if cached is None:
            text = json.dumps(self.to_dict(), sort_keys=True)
            cached = hashlib.sha1(text.encode()).hexdigest()[:16]
            object.__setattr__(self, "_key", cached)
        return cached
