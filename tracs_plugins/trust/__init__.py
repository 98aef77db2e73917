"""The trust gate (paper appendix B): when to let TraCS re-weight the backbone.

- :mod:`.features`: the 43 hand-crafted features of Table 3 (+ latents), vectorised.
- :mod:`.targets`: w* from a 1000-point grid minimising expected ADE.
- :mod:`.network`: the two-branch MLP (:class:`TrustHead`, plain ``nn.Module``).
- :mod:`.sweep`: gate policies and the theta sweep for bMinADE1.
- :mod:`.gate`: :class:`TrustGate`, loaded from the fitted checkpoint.
- :mod:`.inputs`: a split's inputs (prediction cache + TraCS scores; the scores are made by
  :mod:`tracs_plugins.pipeline.symbolic_cache`).
- :mod:`.evaluate`: a fitted gate on a split (``tracs trust evaluate`` runs it end to end from
  :mod:`tracs_plugins.jobs.trust_runs`, above this package).

The fit trains with Lightning, so it lives in :mod:`tracs_plugins.lightning`
(:mod:`~tracs_plugins.lightning.trust_module`, :mod:`~tracs_plugins.lightning.trust_fit`);
nothing in this package imports Lightning. Names are loaded on first use so
``import tracs_plugins.trust`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "TRUST_FEATURE_NAMES",
    "TrustInputError",
    "trust_feature_names",
    "trust_features",
    "trust_latents",
    "optimal_weights",
    "TrustHead",
    "TrustConfig",
    "TrustGate",
    "TrustInputs",
    "threshold_sweep",
    "apply_policy",
]

_WHERE = {
    "TRUST_FEATURE_NAMES": "features",
    "TrustInputError": "features",
    "trust_feature_names": "features",
    "trust_features": "features",
    "trust_latents": "features",
    "optimal_weights": "targets",
    "TrustHead": "network",
    "TrustConfig": "config",
    "TrustGate": "gate",
    "TrustInputs": "inputs",
    "threshold_sweep": "sweep",
    "apply_policy": "sweep",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"tracs_plugins.trust.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'tracs_plugins.trust' has no attribute {name!r}")
