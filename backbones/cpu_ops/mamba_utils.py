"""The names ``mamba_ssm.utils.generation`` / ``mamba_ssm.utils.hf`` export that upstream code imports.

DeMo's and Polaris' ``vim_mamba.py`` import ``GenerationMixin``, ``load_config_hf`` and
``load_state_dict_hf`` but never call them; text generation and Hugging Face hub downloads
are out of scope (and offline here), so the functions fail loudly instead of half-working.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

__all__ = ["GenerationMixin", "InferenceParams", "load_config_hf", "load_state_dict_hf"]

_NO_HUB = (
    "the CPU stand-in for mamba_ssm does not download from the Hugging Face hub ({what}: {name!r}); "
    "load a local checkpoint with torch.load and load_state_dict instead"
)


@dataclass
class InferenceParams:
    """Decoding state container of ``mamba_ssm.utils.generation`` (kept for imports; unused on CPU)."""

    max_seqlen: int
    max_batch_size: int
    seqlen_offset: int = 0
    batch_size_offset: int = 0
    key_value_memory_dict: dict = field(default_factory=dict)
    lengths_per_sample: torch.Tensor | None = None


class GenerationMixin:
    """Plain mixin; the generation methods are not implemented on CPU."""

    def allocate_inference_cache(
        self, batch_size: int, max_seqlen: int, dtype: torch.dtype | None = None, **kwargs: Any
    ) -> Any:
        raise NotImplementedError("the CPU stand-in for mamba_ssm does not implement incremental decoding")

    def generate(self, *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError("the CPU stand-in for mamba_ssm does not implement generate()")


def load_config_hf(model_name: str) -> dict:
    """Always raises: no hub access at run time."""
    raise RuntimeError(_NO_HUB.format(what="config", name=model_name))


def load_state_dict_hf(model_name: str, device: Any = None, dtype: Any = None) -> dict:
    """Always raises: no hub access at run time."""
    raise RuntimeError(_NO_HUB.format(what="weights", name=model_name))
