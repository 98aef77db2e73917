"""The fitted trust gate: a trust head, its threshold and policy, loaded from one checkpoint.

The checkpoint is a Lightning checkpoint of :class:`~tracs_plugins.lightning.trust_module.TrustHeadModule`
(``state_dict`` + ``hyper_parameters``) with one extra key, :data:`GATE_KEY`, holding
the selected ``theta``, the default policy, the feature names and latent size the
head was fitted with, and the sweep that chose theta.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.files import atomic_write_bytes
from tracs_plugins.trust.config import POLICIES
from tracs_plugins.trust.features import TRUST_FEATURE_NAMES, TrustInputError
from tracs_plugins.trust.network import TrustHead
from tracs_plugins.trust.sweep import apply_policy

__all__ = ["GATE_KEY", "TrustGate", "save_gate_checkpoint"]

#: Checkpoint key of the gate's metadata.
GATE_KEY = "tracs_trust"


def save_gate_checkpoint(lightning_ckpt: str | Path, out: str | Path, gate_info: dict[str, Any]) -> Path:
    """Copy a Lightning checkpoint to ``out`` (atomically) with the gate metadata added."""
    checkpoint = torch.load(Path(lightning_ckpt), map_location="cpu", weights_only=True)
    checkpoint[GATE_KEY] = dict(gate_info)
    buffer = io.BytesIO()
    torch.save(checkpoint, buffer)
    atomic_write_bytes(out, buffer.getvalue())
    return Path(out)


class TrustGate:
    """Trust scores and gated fusion weights for new scenarios.

    Attributes:
        head: the trust network (eval mode).
        theta: the threshold chosen on the internal validation fold.
        policy: the default policy of :meth:`gate` ("binary" or "continuous").
        latent_dim: size D of one backbone latent (the head takes ``2 * D``).
        feature_names: the hand-crafted feature layout the head was fitted on.
        info: the checkpoint's whole gate metadata (sweep, seed, settings).

    Example:
        >>> gate = TrustGate(TrustHead(latent_dim=4), theta=0.5)
        >>> gate.gate(torch.tensor([0.2, 0.7])).tolist()
        [0.0, 1.0]
    """

    def __init__(
        self,
        head: TrustHead,
        theta: float,
        policy: str = "binary",
        feature_names: tuple[str, ...] = TRUST_FEATURE_NAMES,
        info: dict[str, Any] | None = None,
    ) -> None:
        if policy not in POLICIES:
            raise ValueError(f"Expected `policy` to be one of {list(POLICIES)} but got {policy!r}")
        self.head = head.eval()
        self.theta = float(theta)
        self.policy = policy
        self.feature_names = tuple(feature_names)
        self.info = dict(info or {})

    @property
    def latent_dim(self) -> int:
        return int(self.head.latent_dim)

    @classmethod
    def from_checkpoint(cls, path: str | Path, map_location: str | torch.device = "cpu") -> TrustGate:
        """Load a gate written by ``tracs trust fit`` (``trust_head.ckpt``)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no trust checkpoint; run `tracs trust fit ... --out DIR` first")
        try:
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as exc:
            raise TrustInputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc
        if not isinstance(ckpt, dict) or GATE_KEY not in ckpt or "state_dict" not in ckpt:
            raise TrustInputError(
                f"{path}: not a trust-gate checkpoint (no `{GATE_KEY}` entry); use the `trust_head.ckpt` "
                "written by `tracs trust fit`, not Lightning's intermediate checkpoints"
            )
        info = ckpt[GATE_KEY]
        hp = dict(ckpt.get("hyper_parameters", {}))
        names = tuple(info.get("feature_names", ()))
        if len(names) != hp.get("num_features"):
            raise TrustInputError(f"{path}: {len(names)} feature names for a head of {hp.get('num_features')} inputs")
        head = TrustHead(
            num_features=int(hp["num_features"]),
            latent_dim=int(hp["latent_dim"]),
            embedding_dim=int(hp["embedding_dim"]),
            hidden=tuple(hp["hidden"]),
            embedding_dropout=float(hp["embedding_dropout"]),
            trunk_dropout=tuple(hp["trunk_dropout"]),
        )
        state = {k.removeprefix("head."): v for k, v in ckpt["state_dict"].items() if k.startswith("head.")}
        head.load_state_dict(state)
        return cls(head, float(info["theta"]), str(info.get("policy", "binary")), names, info)

    @torch.no_grad()
    def predict(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """``[B]`` trust scores ``w_hat`` (inputs moved to the head's device and dtype)."""
        if latents.ndim == 2 and latents.shape[1] != 2 * self.latent_dim:
            raise TrustInputError(
                f"latents of size {latents.shape[1]} (= 2 x {latents.shape[1] / 2:g}) do not fit this gate, fitted "
                f"on 2 x {self.latent_dim}; fit a trust head for this backbone with `tracs trust fit`"
            )
        if features.ndim == 2 and features.shape[1] != len(self.feature_names):
            raise TrustInputError(
                f"{features.shape[1]} hand-crafted features do not fit this gate, fitted on "
                f"{len(self.feature_names)} ({self.feature_names[0]} ... {self.feature_names[-1]})"
            )
        param = next(self.head.parameters())
        return self.head(features.to(param), latents.to(param)).to(features.dtype)

    def trust(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """Alias of :meth:`predict` (the trust score ``w_hat``)."""
        return self.predict(features, latents)

    @property
    def use_focal_origin(self) -> bool:
        """Whether the head was fitted with endpoint displacement from the last observed position."""
        return bool(self.info.get("use_focal_origin", True))

    def gate(
        self,
        w_hat_or_features: torch.Tensor,
        latents: torch.Tensor | None = None,
        policy: str | None = None,
        theta: float | None = None,
    ) -> torch.Tensor:
        """Fusion weights ``w[B]``.

        Called with trust scores ``w_hat[B]`` it applies the threshold; called with
        ``(features, latents)`` it predicts ``w_hat`` first. ``policy`` and ``theta``
        default to the checkpoint's.
        """
        w_hat = w_hat_or_features if latents is None else self.predict(w_hat_or_features, latents)
        return apply_policy(w_hat, self.theta if theta is None else float(theta), policy or self.policy)
