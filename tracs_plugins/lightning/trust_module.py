"""Lightning training of the trust head on in-memory per-scenario features (appendix B.5).

:class:`TrustHeadModule` trains :class:`~tracs_plugins.trust.network.TrustHead` with
BCE on the soft targets w*, Adam (lr 1e-3, weight decay 1e-4) and ReduceLROnPlateau on
the validation loss. :class:`TrustDataModule` serves the training and internal
validation folds built by :func:`split_folds`. The backbone never runs here: the
features come from the prediction cache.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import lightning.pytorch as pl
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, TensorDataset
from typing_extensions import override

from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.network import TrustHead

__all__ = ["TrustTensors", "TrustHeadModule", "TrustDataModule", "split_folds"]


@dataclass
class TrustTensors:
    """Per-scenario training data: ``features[B, F]``, ``latents[B, 2D]``, ``targets[B]``."""

    features: torch.Tensor
    latents: torch.Tensor
    targets: torch.Tensor

    def __post_init__(self) -> None:
        n = {self.features.shape[0], self.latents.shape[0], self.targets.shape[0]}
        if len(n) != 1:
            raise TrustInputError(
                f"features ({self.features.shape[0]}), latents ({self.latents.shape[0]}) and targets "
                f"({self.targets.shape[0]}) must have one row per scenario"
            )

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def subset(self, index: torch.Tensor) -> TrustTensors:
        return TrustTensors(self.features[index], self.latents[index], self.targets[index])

    def dataset(self) -> TensorDataset:
        return TensorDataset(self.features.float(), self.latents.float(), self.targets.float())


def split_folds(n: int, val_fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded partition of ``n`` scenarios into (training fold, internal validation fold) indices.

    The internal fold has ``floor(n * val_fraction)`` scenarios (24,988 -> 2,498 as in
    the paper); BatchNorm needs at least two training scenarios.
    """
    n_val = int(n * val_fraction)
    n_train = n - n_val
    if n_val < 1 or n_train < 2:
        need = max(int(-(-1 // val_fraction)), 3)  # ceil(1 / val_fraction): one internal-fold scenario
        raise TrustInputError(
            f"{n} scenarios are too few for a {1 - val_fraction:.0%}/{val_fraction:.0%} split "
            f"(training fold {n_train}, internal validation fold {n_val}); the val cache needs at least "
            f"{need} scenarios"
        )
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(int(seed)))
    return perm[n_val:].sort().values, perm[:n_val].sort().values


class TrustHeadModule(pl.LightningModule):
    """Fits a :class:`TrustHead` with BCE on soft targets; hyperparameters land in the checkpoint.

    Args:
        num_features, latent_dim, embedding_dim, hidden, embedding_dropout, trunk_dropout:
            see :class:`TrustHead`.
        lr, weight_decay: Adam settings.
        plateau_factor, plateau_patience, min_lr: ReduceLROnPlateau on ``val_loss``.
    """

    def __init__(
        self,
        num_features: int = 43,
        latent_dim: int = 128,
        embedding_dim: int = 32,
        hidden: tuple[int, ...] = (128, 64),
        embedding_dropout: float = 0.5,
        trunk_dropout: tuple[float, ...] = (0.3, 0.2),
        lr: float = 1e-3,
        weight_decay: float = 1e-4,
        plateau_factor: float = 0.5,
        plateau_patience: int = 15,
        min_lr: float = 1e-6,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.head = TrustHead(
            num_features, latent_dim, embedding_dim, tuple(hidden), embedding_dropout, tuple(trunk_dropout)
        )

    @override
    def forward(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        return self.head(features, latents)

    def _loss(self, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        features, latents, targets = batch
        return F.binary_cross_entropy_with_logits(self.head.logits(features, latents), targets)

    @override
    def training_step(self, batch: tuple[torch.Tensor, ...], batch_idx: int) -> torch.Tensor:
        loss = self._loss(batch)
        self.log("train_loss", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=batch[0].shape[0])
        return loss

    @override
    def validation_step(self, batch: tuple[torch.Tensor, ...], batch_idx: int) -> torch.Tensor:
        loss = self._loss(batch)
        self.log("val_loss", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=batch[0].shape[0])
        return loss

    @override
    def predict_step(self, batch: tuple[torch.Tensor, ...], batch_idx: int, dataloader_idx: int = 0) -> torch.Tensor:
        return self.head(batch[0], batch[1])

    @override
    def configure_optimizers(self) -> dict[str, Any]:
        hp = self.hparams
        optimizer = torch.optim.Adam(self.parameters(), lr=hp.lr, weight_decay=hp.weight_decay)
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="min", factor=hp.plateau_factor, patience=hp.plateau_patience, min_lr=hp.min_lr
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "val_loss", "interval": "epoch", "frequency": 1},
        }


class TrustDataModule(pl.LightningDataModule):
    """Training and internal-validation folds as shuffled (seeded) in-memory batches.

    A last training batch of a single scenario is dropped (BatchNorm cannot train on
    one sample); validation keeps every scenario.
    """

    def __init__(
        self, train: TrustTensors, val: TrustTensors, batch_size: int = 256, seed: int = 0, num_workers: int = 0
    ) -> None:
        super().__init__()
        self.train_data = train
        self.val_data = val
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.num_workers = int(num_workers)

    @override
    def train_dataloader(self) -> DataLoader:
        drop_last = len(self.train_data) % self.batch_size == 1
        return DataLoader(
            self.train_data.dataset(),
            batch_size=self.batch_size,
            shuffle=True,
            drop_last=drop_last,
            generator=torch.Generator().manual_seed(self.seed),
            num_workers=self.num_workers,
        )

    @override
    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_data.dataset(), batch_size=self.batch_size, num_workers=self.num_workers)
