"""Transitional StaR Maps: scene features, transitional spatial relations, uncertainty.

``StarMap(config).sources(scene, trajectories[K, T, 2], atoms)`` returns, for every atom
a Resin program needs, its values over all K x T candidate states in the source form of
:mod:`tracs_plugins.sources`. See ``docs/starmap.md``.
"""

from __future__ import annotations

from .config import DEFAULT_AGENT_RADIUS, DEFAULT_PLACEMENT_STD, StarMapConfig
from .errors import StarMapError
from .features import SceneFeatures
from .geometry import MapFeature
from .kinematics import Kinematics, kinematics
from .map_part import mark_category
from .starmap import StarMap

__all__ = [
    "DEFAULT_AGENT_RADIUS",
    "DEFAULT_PLACEMENT_STD",
    "Kinematics",
    "MapFeature",
    "SceneFeatures",
    "StarMap",
    "StarMapConfig",
    "StarMapError",
    "kinematics",
    "mark_category",
]
