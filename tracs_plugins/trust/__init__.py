"""The trust gate (paper appendix B): when to let TraCS re-weight the backbone.

- :mod:`.features`: the 43 hand-crafted features of Table 3 (+ latents), vectorised.
- :mod:`.targets`: w* from a 1000-point grid minimising expected ADE.
- :mod:`.network`: the two-branch MLP (:class:`TrustHead`, plain ``nn.Module``).
- :mod:`.module`: :class:`TrustHeadModule` (LightningModule) and its datamodule.
- :mod:`.sweep`: gate policies and the theta sweep for bMinADE1.
- :mod:`.gate`: :class:`TrustGate`, loaded from the fitted checkpoint.
- :mod:`.fit` / :mod:`.pipeline` / :mod:`.cli`: ``tracs trust fit`` end to end.

Names are loaded on first use so ``import tracs_plugins.trust`` stays light.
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
    "TrustHeadModule",
    "TrustDataModule",
    "TrustConfig",
    "TrustGate",
    "TrustInputs",
    "threshold_sweep",
    "apply_policy",
    "fit_trust",
    "run_fit",
    "run_evaluate",
]

_WHERE = {
    "TRUST_FEATURE_NAMES": "features",
    "TrustInputError": "features",
    "trust_feature_names": "features",
    "trust_features": "features",
    "trust_latents": "features",
    "optimal_weights": "targets",
    "TrustHead": "network",
    "TrustHeadModule": "module",
    "TrustDataModule": "module",
    "TrustConfig": "config",
    "TrustGate": "gate",
    "TrustInputs": "inputs",
    "threshold_sweep": "sweep",
    "apply_policy": "sweep",
    "fit_trust": "fit",
    "run_fit": "pipeline",
    "run_evaluate": "pipeline",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"tracs_plugins.trust.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'tracs_plugins.trust' has no attribute {name!r}")
