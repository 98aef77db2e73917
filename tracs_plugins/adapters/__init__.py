"""How a backbone is called and read, without Lightning: the adapter contract, hooks, weights.

- :mod:`.adapter`: :class:`BackboneAdapter` turns a backbone + batch into trajectories
  (global frame) and mode logits; subclass it for an upstream model (docs/lightning.md);
- :mod:`.hooks`: :class:`LatentHooks` captures latents with forward hooks on module paths
  (the backbone is never edited);
- :mod:`.checkpoint`: loading backbone weights from a state dict or an upstream
  Lightning checkpoint, with one readable error on a mismatch.

``tracs_plugins.lightning.BackboneWrapper`` puts these together in a LightningModule.
"""

from __future__ import annotations

from tracs_plugins.adapters.adapter import AdapterOutput, BackboneAdapter, BackboneSetupError, Frame
from tracs_plugins.adapters.checkpoint import (
    RANDOM_WEIGHTS,
    BackboneCheckpointError,
    MissingWeightsError,
    adopt_checkpoint_settings,
    checkpoint_hyper_parameters,
    extract_backbone_state,
    load_backbone_weights,
    read_checkpoint,
)
from tracs_plugins.adapters.hooks import HookPathError, LatentHooks, resolve_module

__all__ = [
    "AdapterOutput",
    "BackboneAdapter",
    "BackboneCheckpointError",
    "BackboneSetupError",
    "Frame",
    "HookPathError",
    "LatentHooks",
    "MissingWeightsError",
    "RANDOM_WEIGHTS",
    "adopt_checkpoint_settings",
    "checkpoint_hyper_parameters",
    "extract_backbone_state",
    "load_backbone_weights",
    "read_checkpoint",
    "resolve_module",
]
