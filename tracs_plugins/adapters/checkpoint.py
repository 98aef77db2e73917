"""Load backbone weights from a plain state dict or a Lightning checkpoint, with clear errors.

A checkpoint of the wrong backbone is caught before any data is touched: the error
summarises missing and unexpected keys and shape mismatches, and names the backbone
class recorded in the checkpoint when there is one.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from tracs_plugins.errors import TracsError

__all__ = ["BackboneCheckpointError", "MissingWeightsError", "RANDOM_WEIGHTS", "adopt_checkpoint_settings",
           "checkpoint_hyper_parameters", "extract_backbone_state", "load_backbone_weights", "read_checkpoint"]

#: The weights source of a backbone nobody trained (recorded in prediction-cache manifests).
RANDOM_WEIGHTS = "random initialisation"

logger = logging.getLogger(__name__)

_PREFIXES = ("backbone.", "model.", "module.", "net.")


class BackboneCheckpointError(TracsError, RuntimeError):
    """A checkpoint that does not fit the configured backbone."""


class MissingWeightsError(BackboneCheckpointError):
    """A backbone with parameters asked to predict without trained weights."""


def _sample(keys: list[str], n: int = 5) -> str:
    more = f" ... (+{len(keys) - n})" if len(keys) > n else ""
    return ", ".join(keys[:n]) + more


def extract_backbone_state(obj: Any, target_keys: set[str]) -> tuple[dict[str, torch.Tensor], str]:
    """The backbone's state dict inside ``obj`` and the prefix that was stripped.

    Accepts a plain state dict, a Lightning checkpoint (``state_dict``), or a dict with
    ``model``/``model_state_dict``; picks the key prefix that matches most target keys.
    """
    state = obj
    for key in ("state_dict", "model_state_dict", "model"):
        if isinstance(state, Mapping) and key in state and isinstance(state[key], Mapping):
            state = state[key]
            break
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise BackboneCheckpointError("no state dict of tensors found (expected a state_dict or a Lightning checkpoint)")
    best, best_prefix, best_hits = dict(state), "", len(set(state) & target_keys)
    for prefix in _PREFIXES:
        stripped = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
        hits = len(set(stripped) & target_keys)
        if hits > best_hits:
            best, best_prefix, best_hits = stripped, prefix, hits
    return best, best_prefix


def read_checkpoint(path: str | Path) -> Any:
    """The object a checkpoint file holds (read once; weights and hyper-parameters both come from it)."""
    path = Path(path)
    if not path.is_file():
        raise BackboneCheckpointError(f"{path}: checkpoint file not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise BackboneCheckpointError(f"{path}: not a torch checkpoint ({type(exc).__name__}: {exc})") from exc


def checkpoint_hyper_parameters(obj: Any) -> Mapping[str, Any] | None:
    """A Lightning checkpoint's ``hyper_parameters`` (what ``save_hyperparameters`` recorded), else None."""
    hp = obj.get("hyper_parameters") if isinstance(obj, Mapping) else None
    return hp if isinstance(hp, Mapping) and hp else None


def adopt_checkpoint_settings(backbone: nn.Module, obj: Any, source: str | Path) -> None:
    """Let the backbone build itself from the checkpoint's own hyper-parameters, before weights load.

    A backbone opts in with ``adopt_checkpoint_hyper_parameters(hparams, source)`` (the upstream
    adapters do): values that change no parameter shape (radii, time spans) would otherwise be
    wrong without a word. ``hparams`` is None for a plain state dict.
    """
    adopt = getattr(backbone, "adopt_checkpoint_hyper_parameters", None)
    if callable(adopt):
        adopt(checkpoint_hyper_parameters(obj), str(source))


def load_backbone_weights(backbone: nn.Module, path: str | Path, obj: Any = None) -> None:
    """Load ``path`` (or ``obj``, what it holds) into ``backbone`` strictly; one readable error on any mismatch."""
    path = Path(path)
    if obj is None:
        obj = read_checkpoint(path)
    target = backbone.state_dict()
    try:
        state, prefix = extract_backbone_state(obj, set(target))
    except BackboneCheckpointError as exc:
        raise BackboneCheckpointError(f"{path}: {exc}") from None
    missing = sorted(set(target) - set(state))
    unexpected = sorted(set(state) - set(target))
    shapes = [f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(target[k].shape)}"
              for k in sorted(set(state) & set(target)) if state[k].shape != target[k].shape]
    if missing or unexpected or shapes:
        recorded = ""
        hp = checkpoint_hyper_parameters(obj) or {}
        if hp.get("backbone_class"):
            recorded = f" The checkpoint was written for {hp['backbone_class']}."
        first = f"first shape mismatch {shapes[0]}; " if shapes else ""
        raise BackboneCheckpointError(
            f"{path} does not fit {type(backbone).__module__}.{type(backbone).__qualname__}: {first}"
            f"{len(missing)} missing keys [{_sample(missing)}], {len(unexpected)} unexpected keys "
            f"[{_sample(unexpected)}], {len(shapes)} shape mismatches [{_sample(shapes, 3)}].{recorded} "
            "Use the checkpoint of this backbone, or set `model.backbone` to the class it was trained with."
        )
    backbone.load_state_dict(state, strict=True)
    logger.info("loaded backbone weights from %s (prefix %r stripped)", path, prefix)
