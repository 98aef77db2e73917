"""The adapter contract: how the wrapper calls a backbone and reads its outputs.

An adapter turns ``backbone`` + ``batch`` into an :class:`AdapterOutput`: trajectories
``[B, K, T, 2]`` in the GLOBAL frame and mode logits ``[B, K]`` (or ``None`` when a
``mode_logits`` hook supplies them). Latents come from forward hooks (module paths in
config) or, failing that, from output keys of the same name. Subclass
:class:`BackboneAdapter` for an upstream model (QCNet, DeMo, Polaris): override
:meth:`~BackboneAdapter.run` to build the model's own input from the batch and pick
its outputs, and :meth:`~BackboneAdapter.select` to reduce per-agent hook outputs to
the focal rows. See ``docs/lightning.md``.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import torch
from torch import nn

from tracs_plugins.contracts import OtherAgentsForecast
from tracs_plugins.errors import TracsError
from tracs_plugins.frames import to_global

__all__ = ["AdapterOutput", "BackboneAdapter", "BackboneSetupError", "Frame"]

Frame = Literal["agent", "global"]


class BackboneSetupError(TracsError, RuntimeError):
    """A backbone cannot be built here: a checkout, package or build it needs is missing.

    The message says what to install or set; the CLI prints it as one line (exit 2).
    Upstream loaders (``backbones.upstream.UpstreamError``) raise subclasses of it.
    """


@dataclass
class AdapterOutput:
    """What the wrapper needs from one backbone call.

    Attributes:
        trajectories: ``[B, K, T, 2]`` global frame, metres.
        logits: ``[B, K]`` mode logits (softmax gives the probabilities) or None.
        latents: optional ``focal_embedding`` / ``scene_embedding`` ``[B, D]`` from the output.
        raw: the backbone's own output (the training loss reads it).
        other_agents: the backbone's forecasts of the other agents (global frame), where it
            makes them (QCNet: every agent; DeMo / Polaris: their dense predictor).
    """

    trajectories: torch.Tensor
    logits: torch.Tensor | None
    latents: dict[str, torch.Tensor] = field(default_factory=dict)
    raw: Any = None
    other_agents: OtherAgentsForecast | None = None


class BackboneAdapter:
    """Default adapter: ``backbone(batch)`` returns a mapping with trajectories and logits.

    Args:
        frame: frame of the returned trajectories: ``"agent"`` (focal frame at the last
            observed step; mapped to global with the batch's ``origin``/``rotation``) or
            ``"global"``. ``None`` reads the backbone's ``frame`` attribute (default global).
        trajectories_key, logits_key: keys of the backbone's output mapping.
    """

    def __init__(self, frame: Frame | None = None, trajectories_key: str = "trajectories",
                 logits_key: str = "logits") -> None:
        if frame not in (None, "agent", "global"):
            raise ValueError(f"Expected `frame` to be one of ['agent', 'global', None] but got {frame!r}")
        self.frame = frame
        self.trajectories_key = trajectories_key
        self.logits_key = logits_key

    def run(self, backbone: nn.Module, batch: Mapping[str, Any]) -> Any:
        """Call the backbone on a batch; override to build an upstream model's input."""
        return backbone(batch)

    def __call__(self, backbone: nn.Module, batch: Mapping[str, Any]) -> AdapterOutput:
        if type(self).run is BackboneAdapter.run:
            try:
                inspect.signature(backbone.forward).bind(batch)
            except TypeError as exc:
                raise TypeError(
                    f"{type(backbone).__name__}.forward cannot take the batch dict ({exc}); write a "
                    "BackboneAdapter subclass whose `run` builds the model's inputs (docs/lightning.md, "
                    "'Adapter contract')"
                ) from None
        raw = self.run(backbone, batch)
        if not isinstance(raw, Mapping):
            raise TypeError(
                f"{type(backbone).__name__} returned {type(raw).__name__}; the default adapter expects a mapping "
                f"with {self.trajectories_key!r} and {self.logits_key!r}: write a BackboneAdapter subclass "
                "(see docs/lightning.md, 'Adapter contract')"
            )
        if self.trajectories_key not in raw:
            raise KeyError(f"{type(backbone).__name__} output has no {self.trajectories_key!r}; keys: {sorted(raw)}")
        traj = raw[self.trajectories_key]
        if traj.ndim != 4 or traj.shape[-1] != 2:
            raise ValueError(f"Expected backbone trajectories [B, K, T, 2] but got {tuple(traj.shape)}")
        frame = self.frame or getattr(backbone, "frame", "global")
        if frame == "agent":  # in float64: city coordinates (~1e4 m) have ~1e-3 m float32 steps
            traj = to_global(traj.double(), batch["origin"].double(), batch["rotation"].double())
        latents = {k: raw[k] for k in ("focal_embedding", "scene_embedding") if k in raw}
        other = raw.get("other_agents")
        if other is not None and not isinstance(other, OtherAgentsForecast):
            raise TypeError(f"{type(backbone).__name__} output 'other_agents' is a {type(other).__name__}, "
                            "expected a tracs_plugins.contracts.OtherAgentsForecast")
        return AdapterOutput(traj, raw.get(self.logits_key), latents, raw, other)

    def select(self, name: str, value: torch.Tensor, batch: Mapping[str, Any]) -> torch.Tensor:
        """Reduce a hook output to ``[B, D]`` (``[B, K]`` for mode_logits); default: as is.

        Upstream models that encode every agent output ``[num_agents_total, D]``: pick the
        focal rows here (e.g. with the batch's focal index).
        """
        return value
