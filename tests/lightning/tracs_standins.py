"""A tiny stand-in backbone for the TraCS callback tests (the scorer is always the real one).

``ToyForecaster`` is a LightningModule whose ``test_step`` returns the agreed
``{"forecast", "truth", "batch"}`` dict from an ``AV2DataModule`` batch: K
constant-velocity candidates at different speed factors, per-scenario logits from a
hash of the scenario id (so every scenario has its own metrics, which makes a
de-duplication bug visible), latents of size 2 so a trust head can be attached.
"""

from __future__ import annotations

import zlib
from typing import Any

import lightning.pytorch as pl
import torch

from tracs_plugins.contracts import Forecast, GroundTruth

SPEED_FACTORS = (0.0, 0.5, 0.8, 1.0, 1.2, 1.6)


class ToyForecaster(pl.LightningModule):
    """K = 6 constant-velocity candidates; no parameters are trained."""

    def __init__(self, latent_dim: int = 2) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.dummy = torch.nn.Parameter(torch.zeros(1))  # Lightning wants a parameter for the strategy

    def forecast(self, batch: dict[str, Any]) -> tuple[Forecast, GroundTruth]:
        hist = batch["history"].double()  # [B, H, 2] global frame (AV2DataModule keeps history/future global)
        future = batch["future"].double()
        t = future.shape[1]
        v = hist[:, -1] - hist[:, -2]  # [B, 2] per step
        steps = torch.arange(1, t + 1, dtype=torch.float64)
        factors = torch.tensor(SPEED_FACTORS, dtype=torch.float64)
        traj = hist[:, -1, None, None, :] + factors[None, :, None, None] * steps[None, None, :, None] * v[:, None, None, :]
        seeds = [zlib.crc32(s.encode()) for s in batch["scenario_id"]]
        logits = torch.stack([torch.randn(len(SPEED_FACTORS), generator=torch.Generator().manual_seed(s)) for s in seeds])
        probs = torch.softmax(logits.double(), dim=-1)
        emb = torch.stack([torch.tensor([float(s % 97) / 97.0, float(s % 13) / 13.0]) for s in seeds])
        forecast = Forecast(
            scenario_id=list(batch["scenario_id"]),
            track_id=[str(x) for x in batch["track_id"]],
            agent_class=batch["agent_class"].long(),
            trajectories=traj.float(),
            probabilities=probs.float(),
            focal_embedding=emb[:, : self.latent_dim].float(),
            scene_embedding=emb[:, : self.latent_dim].float(),
        )
        truth = GroundTruth(future.float(), batch["future_valid"].bool())
        return forecast, truth

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Any]:
        forecast, truth = self.forecast(batch)
        return {"forecast": forecast, "truth": truth, "batch": {"scenario_id": batch["scenario_id"], "split": batch["split"]}}
