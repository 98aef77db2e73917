"""Feature type -> :class:`~.geometry.MapFeature` of one scene: the shared map part plus its own focal lane.

The mapping :attr:`SceneFeatures.map_features <.features.SceneFeatures>` holds from
``from_scene``: entries are built on first access, and assigning one overrides it for this
scene only.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, MutableMapping

import numpy as np

from tracs_plugins.vocabulary import MAP_FEATURES

from .config import StarMapConfig
from .focal_lane import _focal_lane
from .geometry import MapFeature
from .map_part import _MapPart

log = logging.getLogger(__name__)


class _SceneMapFeatures(MutableMapping):
    """Feature type -> :class:`MapFeature` of one scene: the shared map part's entries (built on
    first access) and this scene's own ``focal_lane`` (it depends on the focal agent).

    Assigning an entry overrides it for this scene only (the shared map part is untouched);
    deleting an override restores the built entry. The keys are always ``MAP_FEATURES``.
    """

    def __init__(self, part: _MapPart, history: np.ndarray, config: StarMapConfig, scenario_id: str) -> None:
        self._part = part
        self._history = history
        self._config = config
        self._scenario_id = scenario_id
        self._own: dict[str, MapFeature] = {}
        self._focal: tuple[int | None, MapFeature] | None = None

    @property
    def focal_lane_id(self) -> int | None:
        """The focal lane's id (None when unknown)."""
        return self._focal_lane()[0]

    def _focal_lane(self) -> tuple[int | None, MapFeature]:
        if self._focal is None:
            cfg = self._config
            lane_id, lines = _focal_lane(self._history, self._part, cfg)
            feat = MapFeature.line("focal_lane", lines, cfg.placement_std["focal_lane"])
            if not feat.present:
                log.info(
                    "scene %s: no focal lane; its relations take the documented defaults", self._scenario_id
                )
            self._focal = (lane_id, feat)
        return self._focal

    def __getitem__(self, name: str) -> MapFeature:
        if name in self._own:
            return self._own[name]
        if name == "focal_lane":
            return self._focal_lane()[1]
        if name not in MAP_FEATURES:
            raise KeyError(name)
        return self._part.feature(name)

    def __setitem__(self, name: str, value: MapFeature) -> None:
        if name not in MAP_FEATURES:
            raise KeyError(f"{name!r} is not a map feature type; expected one of {list(MAP_FEATURES)}")
        self._own[name] = value

    def __delitem__(self, name: str) -> None:
        del self._own[name]

    def __iter__(self) -> Iterator[str]:
        return iter(MAP_FEATURES)

    def __len__(self) -> int:
        return len(MAP_FEATURES)

    def __contains__(self, name: object) -> bool:
        return name in MAP_FEATURES
