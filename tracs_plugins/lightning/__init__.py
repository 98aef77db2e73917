"""PyTorch Lightning integration: only what subclasses or drives Lightning.

- :class:`AV2DataModule` (``LightningDataModule``) over AV2-layout folders;
- :class:`BackboneWrapper` (``LightningModule``): a frozen backbone emitting Forecasts;
- :class:`PredictionCacheWriter` (``BasePredictionWriter``): ``trainer.predict`` -> cache;
- :class:`TraCSCallback` (``Callback``): TraCS in ``trainer.test``;
- :class:`TrustHeadModule` / :func:`fit_trust` / :func:`run_fit`: the trust head's fit;
- the ``tracs fit|validate|test|predict`` LightningCLI, ``tracs trust`` and ``tracs demo``.

The Lightning-free parts they use live in :mod:`tracs_plugins.pipeline` (scoring pool,
results, features, dataset), :mod:`tracs_plugins.adapters` (adapter contract, hooks,
checkpoints) and :mod:`tracs_plugins.trust`. Names load on first use, so importing the
data module does not pull in the rules engine.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "AV2DataModule",
    "BackboneWrapper",
    "ChunkBatchSampler",
    "DataRootError",
    "PredictionCacheWriter",
    "TraCSCallback",
    "TrustDataModule",
    "TrustHeadModule",
    "existing_chunks",
    "fit_trust",
    "run_fit",
]

#: public name -> module that defines it (imported lazily by ``__getattr__``).
_EXPORTS: dict[str, str] = {
    "AV2DataModule": "tracs_plugins.lightning.datamodule",
    "ChunkBatchSampler": "tracs_plugins.lightning.datamodule",
    "DataRootError": "tracs_plugins.lightning.datamodule",
    "BackboneWrapper": "tracs_plugins.lightning.wrapper",
    "PredictionCacheWriter": "tracs_plugins.lightning.cache_writer",
    "existing_chunks": "tracs_plugins.lightning.cache_writer",
    "TraCSCallback": "tracs_plugins.lightning.callback",
    "TrustDataModule": "tracs_plugins.lightning.trust_module",
    "TrustHeadModule": "tracs_plugins.lightning.trust_module",
    "fit_trust": "tracs_plugins.lightning.trust_fit",
    "run_fit": "tracs_plugins.lightning.trust_fit",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tracs_plugins.lightning' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
