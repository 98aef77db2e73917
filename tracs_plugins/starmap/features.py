"""Scene features: the paper's feature types from an AV2 map, plus other agents.

Built once per scene and cached on the :class:`~tracs_plugins.scene.Scene` (keyed by
the config), so scoring six candidates, or re-scoring with other rules, reuses it. Each
feature type is built on first use, so a rule set pays only for the types it reads.
The map-only part (every feature type but ``focal_lane``, whose lane depends on the
focal agent) is also kept in a small process-wide LRU keyed by the map file's digest
(``Scene.map_digest``) and the config, so scenarios with byte-identical maps (generated
scenarios of one SUMO episode often crop the same elements) prepare it once.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import MutableMapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .agents import AgentStates, agent_states_from_forecast, agent_states_from_scene
from .config import StarMapConfig
from .errors import StarMapError
from .geometry import MapFeature
from .map_part import _MapPart
from .scene_map import _SceneMapFeatures

__all__ = ["SceneFeatures", "MAP_CACHE_SIZE", "clear_map_cache"]


#: Maps whose static features the process keeps (LRU; about 1-5 MB each). AV2 scenarios
#: each have their own map, so there this only costs the digest; 0 disables it.
MAP_CACHE_SIZE = 16
_MAP_CACHE: OrderedDict[tuple[str, str], _MapPart] = OrderedDict()


def clear_map_cache() -> None:
    """Forget every cached map (tests; or to free memory)."""
    _MAP_CACHE.clear()


@dataclass
class SceneFeatures:
    """All features of one scene that relations are computed against.

    Attributes:
        scenario_id: the scene's id.
        map_features: feature type -> :class:`MapFeature` (every MAP_FEATURES entry, maybe
            absent). From :meth:`from_scene` it is a mapping that builds each feature type on
            first access, so scoring that never asks about, say, vehicle lanes or painted
            marks never builds them; assigning an entry replaces it for this scene only. A
            plain dict works too.
        agents: other agents' states (or forecasts) per class.
        focal_class: the focal agent's class (None for classes outside AGENT_CLASSES).
        history: ``[H, 2]`` focal history (NaN where unobserved).
        focal_lane_id: (property) the lane chosen as focal lane, or None when unknown; from
            :meth:`from_scene` it is looked up, with the focal lane, on first use.
    """

    scenario_id: str
    map_features: MutableMapping[str, MapFeature]
    agents: AgentStates
    focal_class: str | None
    history: np.ndarray
    _focal_lane_id: int | None = None

    @property
    def focal_lane_id(self) -> int | None:
        feats = self.map_features
        return feats.focal_lane_id if isinstance(feats, _SceneMapFeatures) else self._focal_lane_id

    @classmethod
    def from_scene(
        cls,
        scene: Any,
        config: StarMapConfig | None = None,
        other_agents: Any = None,
        batch_index: int = 0,
    ) -> SceneFeatures:
        """Features of ``scene``; static-map work is cached on the scene per config.

        Args:
            scene: a :class:`~tracs_plugins.scene.Scene`.
            config: StaR Map settings (defaults if None).
            other_agents: optional ``OtherAgentsForecast``; its scene ``batch_index`` replaces
                constant-velocity extrapolation of the other agents.
        """
        config = config or StarMapConfig()
        if not hasattr(scene, "static_map") or not hasattr(scene, "scenario"):
            raise StarMapError(
                f"Expected a tracs Scene (see tracs_plugins.scene.load_scene) but got {type(scene).__name__}"
            )
        history = np.asarray(scene.focal_history, dtype=np.float64)
        cache = getattr(scene, "_cache", None)
        key = ("starmap.static", config.key)
        if cache is not None and key in cache:
            static = cache[key]
        else:
            static = _SceneMapFeatures(_map_part(scene, config), history, config, str(scene.scenario_id))
            if cache is not None:
                cache[key] = static
        if other_agents is not None:
            agents = agent_states_from_forecast(other_agents, batch_index)
        else:
            akey = ("starmap.agents", config.key)
            if cache is not None and akey in cache:
                agents = cache[akey]
            else:
                agents = agent_states_from_scene(scene, config)
                if cache is not None:
                    cache[akey] = agents
        return cls(
            scenario_id=str(scene.scenario_id),
            map_features=static,
            agents=agents,
            focal_class=scene.focal_class,
            history=history,
        )


def _map_part(scene: Any, config: StarMapConfig) -> _MapPart:
    """The map-only features, from the LRU when a scene with the same map file was seen."""
    digest = getattr(scene, "map_digest", None)
    if digest is None or MAP_CACHE_SIZE <= 0:
        return _MapPart(scene, config)
    key = (str(digest), config.key)
    part = _MAP_CACHE.get(key)
    if part is not None:
        _MAP_CACHE.move_to_end(key)
        return part
    part = _MapPart(scene, config)
    _MAP_CACHE[key] = part
    while len(_MAP_CACHE) > MAP_CACHE_SIZE:
        _MAP_CACHE.popitem(last=False)
    return part


