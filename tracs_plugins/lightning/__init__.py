"""Lightning integration: AV2 data module, backbone wrapper, prediction cache, TraCS callback.

Heavy or optional parts load on first use (``from tracs_plugins.lightning import
TraCSCallback`` imports the callback and the scoring stack only then), so importing the
data module does not pull in the rules engine.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "AV2DataModule",
    "AV2ScenarioDataset",
    "AdapterOutput",
    "BackboneAdapter",
    "BackboneCheckpointError",
    "BackboneWrapper",
    "ChunkBatchSampler",
    "DataRootError",
    "FeatureConfig",
    "HookPathError",
    "LatentHooks",
    "PredictionCacheWriter",
    "ScenarioResults",
    "ScoringSpec",
    "TraCSCallback",
    "TraCSPostProcessor",
    "existing_chunks",
    "load_scene_fast",
    "collate_scenarios",
    "extract_features",
    "to_global",
    "to_local",
]

#: public name -> module that defines it (imported lazily by ``__getattr__``).
_EXPORTS: dict[str, str] = {
    "AV2DataModule": "tracs_plugins.lightning.datamodule",
    "ChunkBatchSampler": "tracs_plugins.lightning.datamodule",
    "DataRootError": "tracs_plugins.lightning.datamodule",
    "AV2ScenarioDataset": "tracs_plugins.lightning.dataset",
    "collate_scenarios": "tracs_plugins.lightning.dataset",
    "FeatureConfig": "tracs_plugins.lightning.features",
    "extract_features": "tracs_plugins.lightning.features",
    "to_global": "tracs_plugins.lightning.features",
    "to_local": "tracs_plugins.lightning.features",
    "AdapterOutput": "tracs_plugins.lightning.adapter",
    "BackboneAdapter": "tracs_plugins.lightning.adapter",
    "BackboneCheckpointError": "tracs_plugins.lightning.checkpoint",
    "BackboneWrapper": "tracs_plugins.lightning.wrapper",
    "HookPathError": "tracs_plugins.lightning.hooks",
    "LatentHooks": "tracs_plugins.lightning.hooks",
    "PredictionCacheWriter": "tracs_plugins.lightning.cache_writer",
    "existing_chunks": "tracs_plugins.lightning.cache_writer",
    "TraCSCallback": "tracs_plugins.lightning.callback",
    "TraCSPostProcessor": "tracs_plugins.lightning.postprocess",
    "ScoringSpec": "tracs_plugins.lightning.postprocess",
    "ScenarioResults": "tracs_plugins.lightning.results",
    "load_scene_fast": "tracs_plugins.lightning.scene_loader",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tracs_plugins.lightning' has no attribute {name!r}")
    try:
        value = getattr(importlib.import_module(module), name)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise ImportError(f"tracs_plugins.lightning.{name} is not available: {module} is not installed") from exc
        raise
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
