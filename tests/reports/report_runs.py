"""Small real runs for the report tests: a toy backbone under the TraCS callback, and a real trust fit.

Nothing here is faked: the callback scores the synthetic scenes with the shipped rules, and
the trust head is fitted (a few epochs) by ``tracs trust fit``'s own function on synthetic
prediction caches whose latents match the toy backbone's, so its checkpoint gates run B.
"""

from __future__ import annotations

import io
import zlib
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.loggers import CSVLogger, Logger

from tracs_plugins.contracts import Forecast, GroundTruth

SPEED_FACTORS = (0.0, 0.5, 0.8, 1.0, 1.2, 1.6)
LATENT_DIM = 2


class ToyBackbone(pl.LightningModule):
    """K = 6 constant-velocity candidates; probabilities seeded per scenario (``seed`` makes another backbone)."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.seed = seed
        self.dummy = torch.nn.Parameter(torch.zeros(1))

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Any]:
        hist, future = batch["history"].double(), batch["future"].double()
        t = future.shape[1]
        v = hist[:, -1] - hist[:, -2]
        steps = torch.arange(1, t + 1, dtype=torch.float64)
        factors = torch.tensor(SPEED_FACTORS, dtype=torch.float64)
        traj = hist[:, -1, None, None, :] + factors[None, :, None, None] * steps[None, None, :, None] * v[:, None, None]
        seeds = [zlib.crc32(s.encode()) + self.seed for s in batch["scenario_id"]]
        logits = torch.stack([2.0 * torch.randn(6, generator=torch.Generator().manual_seed(s)) for s in seeds])
        emb = torch.stack([torch.tensor([float(s % 97) / 97.0, float(s % 13) / 13.0]) for s in seeds]).float()
        forecast = Forecast(list(batch["scenario_id"]), [str(x) for x in batch["track_id"]],
                            batch["agent_class"].long(), traj.float(), torch.softmax(logits, -1).float(), emb, emb)
        return {"forecast": forecast, "truth": GroundTruth(future.float(), batch["future_valid"].bool()),
                "batch": {"scenario_id": batch["scenario_id"], "split": batch["split"]}}


class ImageRecorder(Logger):
    """A logger that takes pictures like wandb's (``log_image``) and records what it got."""

    def __init__(self) -> None:
        super().__init__()
        self.images: dict[str, list[Any]] = {}

    @property
    def name(self) -> str:
        return "recorder"

    @property
    def version(self) -> str:
        return "0"

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        pass

    def log_hyperparams(self, params: Any, *args: Any, **kwargs: Any) -> None:
        pass

    def log_image(self, key: str, images: list[Any], **kwargs: Any) -> None:
        self.images[key] = list(images)


def callback_run(tmp: Path, data_root: Path, name: str, seed: int, loggers: list | None = None, **callback: Any):
    """``trainer.test`` of :class:`ToyBackbone` with the TraCS callback; returns (callback, output folder)."""
    from tracs_plugins.lightning.callback import TraCSCallback
    from tracs_plugins.lightning.datamodule import AV2DataModule

    out = tmp / name / "tracs"
    cb = TraCSCallback(rules="all", output_dir=str(out), backbone_name=name, write_submission=True, **callback)
    trainer = pl.Trainer(accelerator="cpu", devices=1, callbacks=[cb], enable_progress_bar=False,
                         enable_model_summary=False, default_root_dir=tmp / name,
                         logger=loggers if loggers is not None else [CSVLogger(tmp / name / "logs", name="csv")])
    trainer.test(ToyBackbone(seed), datamodule=AV2DataModule(data_root, batch_size=4), verbose=False)
    return cb, out


def _split(n: int, seed: int, k: int = 6, t: int = 12) -> dict[str, Any]:
    g = torch.Generator().manual_seed(seed)
    agent_class = torch.randint(0, 5, (n,), generator=g)
    origin = torch.randn(n, 2, generator=g, dtype=torch.float64) * 50.0
    heading = torch.rand(n, k, generator=g, dtype=torch.float64) * 6.283
    vel = torch.stack([heading.cos(), heading.sin()], -1) * (0.5 + 2.0 * torch.rand(n, k, 1, generator=g))
    traj = origin[:, None, None] + torch.arange(1, t + 1, dtype=torch.float64)[None, None, :, None] * vel[:, :, None]
    gt = traj[torch.arange(n), torch.randint(0, k, (n,), generator=g)] + 0.3 * torch.randn(n, t, 2, generator=g)
    ade = torch.linalg.vector_norm(traj - gt[:, None], dim=-1).mean(-1)
    informative = (agent_class == 1) | (agent_class == 4)
    p_tr = torch.softmax(torch.where(informative[:, None], -ade.float(), torch.randn(n, k, generator=g)), -1)
    emb = torch.rand(n, LATENT_DIM, generator=g) + informative[:, None].float()
    return {"scenario_id": [f"t{seed}_{i:04d}" for i in range(n)], "track_id": [f"f{i}" for i in range(n)],
            "agent_class": agent_class.long(), "trajectories": traj.float(),
            "probabilities": torch.softmax(torch.randn(n, k, generator=g), -1).float(),
            "focal_embedding": emb, "scene_embedding": emb, "gt_positions": gt.float(),
            "gt_valid": torch.ones(n, t, dtype=torch.bool), "symbolic": p_tr, "origin": origin}


def trust_run(tmp: Path) -> Path:
    """A real (short) ``tracs trust fit`` on synthetic caches; returns its output folder."""
    from tracs_plugins.cache import write_chunk, write_manifest
    from tracs_plugins.files import atomic_write_bytes
    from tracs_plugins.lightning.trust_fit import run_fit
    from tracs_plugins.trust.config import TrustConfig

    files = {}
    for split, n, seed in (("val", 300, 1), ("test", 200, 2)):
        data = _split(n, seed)
        cache = tmp / f"cache_{split}"
        write_chunk(cache, 0, {k: v for k, v in data.items() if k not in ("symbolic", "origin")})
        write_manifest(cache, {"backbone": "toy", "latent_dim": LATENT_DIM})
        buffer = io.BytesIO()
        torch.save({k: data[k] for k in ("scenario_id", "symbolic", "origin")}, buffer)
        atomic_write_bytes(tmp / f"symbolic_{split}.pt", buffer.getvalue())
        files[split] = (cache, tmp / f"symbolic_{split}.pt")
    config = TrustConfig(max_epochs=6, batch_size=64, early_stop_patience=3, plateau_patience=1, grid_size=200)
    out = tmp / "trust"
    run_fit(files["val"][0], files["test"][0], out, config=config, symbolic_val=files["val"][1],
            symbolic_test=files["test"][1])
    return out
