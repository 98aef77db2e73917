"""The two-branch trust MLP of the paper's appendix B.3 (a plain ``nn.Module``).

::

    emb:   [B, 2D] -> BN -> Linear(2D, 32) -> ReLU -> Dropout(0.5)            -> [B, 32]
    trunk: [B, F + 32] -> BN -> Linear(., 128) -> ReLU -> Dropout(0.3)
                       -> Linear(128, 64) -> ReLU -> Dropout(0.2) -> Linear(64, 1) -> sigmoid

The heavily regularised bottleneck keeps the 256-d latents from dominating the 43
hand-crafted scalars. :meth:`TrustHead.logits` exposes the pre-sigmoid output so the
BCE loss can use the numerically stable ``binary_cross_entropy_with_logits`` (the
same loss as BCE on ``sigmoid(logits)``).
"""

from __future__ import annotations

import torch
from torch import nn

from tracs_plugins.trust.features import TRUST_FEATURE_NAMES, TrustInputError

__all__ = ["TrustHead"]


class TrustHead(nn.Module):
    """Trust score ``w_hat in [0, 1]`` from hand-crafted features and backbone latents.

    Args:
        num_features: hand-crafted feature count (43 for K = 6).
        latent_dim: size D of *one* backbone latent; the branch takes focal and scene
            latents concatenated, ``2 * latent_dim`` values.
        embedding_dim: bottleneck width of the embedding branch (paper: 32).
        hidden: trunk widths (paper: 128, 64).
        embedding_dropout: dropout after the bottleneck (paper: 0.5).
        trunk_dropout: dropout after each trunk layer (paper: 0.3, 0.2).

    Example:
        >>> head = TrustHead(latent_dim=128).eval()
        >>> head(torch.zeros(4, 43), torch.zeros(4, 256)).shape
        torch.Size([4])
    """

    def __init__(
        self,
        num_features: int = len(TRUST_FEATURE_NAMES),
        latent_dim: int = 128,
        embedding_dim: int = 32,
        hidden: tuple[int, ...] = (128, 64),
        embedding_dropout: float = 0.5,
        trunk_dropout: tuple[float, ...] = (0.3, 0.2),
    ) -> None:
        super().__init__()
        if num_features < 1 or latent_dim < 1:
            raise TrustInputError(
                f"Expected `num_features` >= 1 and `latent_dim` >= 1 but got {num_features} and {latent_dim}"
            )
        if len(trunk_dropout) != len(hidden):
            raise TrustInputError(
                f"Expected one trunk dropout per hidden layer ({len(hidden)}) but got {list(trunk_dropout)}"
            )
        self.num_features = num_features
        self.latent_dim = latent_dim
        self.embedding = nn.Sequential(
            nn.BatchNorm1d(2 * latent_dim),
            nn.Linear(2 * latent_dim, embedding_dim),
            nn.ReLU(),
            nn.Dropout(embedding_dropout),
        )
        layers: list[nn.Module] = [nn.BatchNorm1d(num_features + embedding_dim)]
        width = num_features + embedding_dim
        for size, p in zip(hidden, trunk_dropout, strict=True):
            layers += [nn.Linear(width, size), nn.ReLU(), nn.Dropout(p)]
            width = size
        layers.append(nn.Linear(width, 1))
        self.trunk = nn.Sequential(*layers)

    def _check(self, features: torch.Tensor, latents: torch.Tensor) -> None:
        if features.ndim != 2 or features.shape[1] != self.num_features:
            raise TrustInputError(
                f"Expected `features` of shape [B, {self.num_features}] but got {tuple(features.shape)}"
            )
        if latents.ndim != 2 or latents.shape[1] != 2 * self.latent_dim:
            raise TrustInputError(
                f"Expected `latents` of shape [B, {2 * self.latent_dim}] (focal + scene latents of size "
                f"{self.latent_dim}) but got {tuple(latents.shape)}; was the head fitted on another backbone?"
            )
        if features.shape[0] != latents.shape[0]:
            raise TrustInputError(
                f"`features` ({features.shape[0]} rows) and `latents` ({latents.shape[0]} rows) differ in batch size"
            )

    def logits(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """``[B]`` pre-sigmoid trust scores."""
        self._check(features, latents)
        z = self.embedding(latents)
        return self.trunk(torch.cat([features, z], dim=-1)).squeeze(-1)

    def forward(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """``[B]`` trust scores ``w_hat = sigmoid(logits)``."""
        return torch.sigmoid(self.logits(features, latents))
