"""``PredictionCacheWriter``: ``trainer.predict`` -> the prediction cache, resumable.

One chunk per batch, written atomically through :mod:`tracs_plugins.cache`. The chunk
index comes from the batch itself (``AV2DataModule``'s predict loader numbers its
batches as chunks), so it does not depend on which batches ran before: on a re-run the
writer tells the data module which chunks exist and those batches are neither loaded
nor recomputed. The manifest records backbone, latent size, split, settings and
progress; a cache written with other settings is refused rather than mixed.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from typing_extensions import override

from tracs_plugins.cache import (
    CacheError,
    chunk_from_forecast,
    chunk_path,
    read_manifest,
    write_chunk,
    write_manifest,
)
from tracs_plugins.contracts import Forecast, GroundTruth

__all__ = ["PredictionCacheWriter", "existing_chunks"]

logger = logging.getLogger(__name__)

_CHUNK_RE = re.compile(r"^chunk_(\d{5,})\.pt$")
#: Manifest fields that must agree between a cache and a run resuming it.
_IDENTITY = ("backbone", "split", "batch_size", "num_scenarios", "scenario_ids_digest")


def existing_chunks(cache_dir: str | Path) -> set[int]:
    """Indices of the complete chunk files in ``cache_dir`` (temporary files are ignored)."""
    cache_dir = Path(cache_dir)
    if not cache_dir.is_dir():
        return set()
    return {int(m.group(1)) for p in cache_dir.iterdir() if (m := _CHUNK_RE.match(p.name))}


def _ids_digest(ids: Sequence[str]) -> str:
    import hashlib

    return hashlib.sha1("\n".join(ids).encode()).hexdigest()[:16]


class PredictionCacheWriter(BasePredictionWriter):
    """Write each predict batch's Forecast + ground truth as one cache chunk.

    Args:
        cache_dir: the cache folder (created).
        resume: skip chunks already present (default); ``False`` refuses a non-empty folder.

    Example (YAML, under ``trainer.callbacks``)::

        - class_path: tracs_plugins.lightning.PredictionCacheWriter
          init_args: {cache_dir: runs/cache/reference-val}
    """

    def __init__(self, cache_dir: str | Path, resume: bool = True) -> None:
        super().__init__(write_interval="batch")
        self.cache_dir = Path(cache_dir)
        self.resume = resume
        self.skipped: set[int] = set()
        self.written: list[int] = []
        self._manifest: dict[str, Any] = {}

    @property
    def state_key(self) -> str:
        return self._generate_state_key(cache_dir=str(self.cache_dir))

    def _identity(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> dict[str, Any]:
        dm = trainer.datamodule
        identity: dict[str, Any] = {
            "backbone": getattr(pl_module, "backbone_class", f"{type(pl_module).__module__}.{type(pl_module).__qualname__}"),
        }
        if dm is not None and hasattr(dm, "predict_split"):
            ids = dm.scenario_ids(dm.predict_split)
            identity.update(split=dm.predict_split, batch_size=dm.batch_size, num_scenarios=len(ids),
                            scenario_ids_digest=_ids_digest(ids), data_root=str(Path(dm.root).resolve()))
        for name in ("num_history_steps", "num_future_steps", "dt"):  # the data's time axis, for later stages
            if dm is not None and getattr(dm, name, None) is not None:
                identity[name] = getattr(dm, name)
        return identity

    @override
    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if stage != "predict":
            return
        identity = self._identity(trainer, pl_module)
        if trainer.is_global_zero and self.cache_dir.is_dir():
            for stale in self.cache_dir.glob(".chunk_*.tmp"):  # a killed run's half-written temporary
                stale.unlink(missing_ok=True)
        done = existing_chunks(self.cache_dir)
        old = read_manifest(self.cache_dir)
        if done and not self.resume:
            raise CacheError(f"{self.cache_dir} already holds {len(done)} chunks and resume=False; use another folder")
        clash = {k: (old.get(k), identity.get(k)) for k in _IDENTITY if k in old and old.get(k) != identity.get(k)}
        if done and clash:
            details = ", ".join(f"{k}: cache {a!r} vs run {b!r}" for k, (a, b) in clash.items())
            raise CacheError(
                f"{self.cache_dir} was written with other settings ({details}); "
                "resuming would mix them: delete the folder or point `cache_dir` elsewhere"
            )
        self._manifest = {**identity, "complete": False, "latent_dim": old.get("latent_dim"),
                          "num_modes": old.get("num_modes"), "num_future_steps": old.get("num_future_steps")}
        self.skipped = done
        self.written = []
        dm = trainer.datamodule
        if done:
            if dm is not None and hasattr(dm, "skip_predict_chunks"):
                dm.skip_predict_chunks(done)
                logger.info("%s: resuming, %d chunks present and skipped", self.cache_dir, len(done))
            else:
                logger.warning("%s: %d chunks present but the data module cannot skip batches; "
                               "they are recomputed and kept as they are", self.cache_dir, len(done))
        if trainer.is_global_zero:
            write_manifest(self.cache_dir, self._manifest_with_chunks())

    @override
    def on_predict_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """Record where the weights came from (after Lightning restored any ``ckpt_path``)."""
        self._manifest["weights"] = getattr(pl_module, "weights_source", None)
        if trainer.is_global_zero:
            write_manifest(self.cache_dir, self._manifest_with_chunks())

    def _manifest_with_chunks(self) -> dict[str, Any]:
        chunks = sorted(existing_chunks(self.cache_dir))
        return {**self._manifest, "chunks": [chunk_path(self.cache_dir, c).name for c in chunks]}

    @override
    def write_on_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, prediction: Any,
                           batch_indices: Sequence[int] | None, batch: Any, batch_idx: int,
                           dataloader_idx: int) -> None:
        if not isinstance(prediction, dict) or not isinstance(prediction.get("forecast"), Forecast):
            raise TypeError(
                f"{type(pl_module).__name__}.predict_step must return {{'forecast': Forecast, 'truth': ..., 'batch': ...}} "
                f"for PredictionCacheWriter; got {type(prediction).__name__}"
            )
        forecast: Forecast = prediction["forecast"]
        truth: GroundTruth | None = prediction.get("truth")
        if truth is None:  # no ground truth (AV2 test split): NaN positions, nothing valid
            t = forecast.trajectories.shape[2]
            truth = GroundTruth(torch.full((forecast.batch_size, t, 2), float("nan")),
                                torch.zeros((forecast.batch_size, t), dtype=torch.bool))
        if isinstance(batch, dict) and "chunk_index" in batch:
            index = int(batch["chunk_index"])
        else:  # a foreign loader: rank-interleaved batch numbers (no skipping possible)
            index = batch_idx * trainer.world_size + trainer.global_rank
        if index in self.skipped:
            return
        write_chunk(self.cache_dir, index, chunk_from_forecast(forecast, truth))
        self.written.append(index)
        if self._manifest.get("latent_dim") is None:
            self._manifest.update(latent_dim=int(forecast.focal_embedding.shape[1]),
                                  scene_latent_dim=int(forecast.scene_embedding.shape[1]),
                                  num_modes=forecast.num_modes, num_future_steps=int(forecast.trajectories.shape[2]))
            if trainer.world_size == 1:
                write_manifest(self.cache_dir, self._manifest_with_chunks())

    @override
    def on_predict_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        trainer.strategy.barrier("prediction_cache_written")
        if not trainer.is_global_zero:
            return
        dm = trainer.datamodule
        expected = None
        if dm is not None and hasattr(dm, "predict_split"):
            n = len(dm.scenario_ids(dm.predict_split))
            expected = (n + dm.batch_size - 1) // dm.batch_size
        present = existing_chunks(self.cache_dir)
        complete = expected is not None and present >= set(range(expected))
        self._manifest.update(complete=bool(complete), num_chunks=len(present))
        write_manifest(self.cache_dir, self._manifest_with_chunks())
        logger.info("%s: %d chunks written now, %d skipped, complete=%s", self.cache_dir, len(self.written),
                    len(self.skipped), complete)
