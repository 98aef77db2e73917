"""Prediction cache storage: Forecast + ground truth in chunk files, written atomically.

The cache lets rules, trust heads and reports be re-run without the backbone. It is
plain storage (no Lightning): :mod:`tracs_plugins.lightning` writes it from
``trainer.predict`` through a ``BasePredictionWriter``; :mod:`tracs_plugins.trust`
and the reports read it.

Layout::

    <cache_dir>/manifest.json          backbone, latent size, chunk list (rewritten atomically)
    <cache_dir>/chunk_00000.pt         one torch.save'd dict per chunk (see CHUNK_KEYS)

A chunk file either exists complete or not at all (write to a temporary file in the
same folder, fsync, ``os.replace``), so an interrupted run leaves no corrupt chunk and
a resumed run skips every chunk already present.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.contracts import Forecast, GroundTruth
from tracs_plugins.files import atomic_write_bytes, atomic_write_text

__all__ = [
    "CHUNK_KEYS",
    "CacheError",
    "CachedPredictions",
    "chunk_path",
    "chunk_from_forecast",
    "write_chunk",
    "read_chunk",
    "iter_chunks",
    "load_cache",
    "read_manifest",
    "write_manifest",
]

#: Keys of a chunk dict. Tensors unless noted.
CHUNK_KEYS: tuple[str, ...] = (
    "scenario_id",  # list[str]
    "track_id",  # list[str]
    "agent_class",  # long [B]
    "trajectories",  # float [B, K, T, 2]
    "probabilities",  # float [B, K]
    "focal_embedding",  # float [B, D]
    "scene_embedding",  # float [B, D]
    "gt_positions",  # float [B, T, 2]
    "gt_valid",  # bool [B, T]
)


class CacheError(ValueError):
    """A cache folder or chunk that cannot be used; the message names the file and the fix."""


def chunk_path(cache_dir: str | Path, index: int) -> Path:
    return Path(cache_dir) / f"chunk_{index:05d}.pt"


def chunk_from_forecast(forecast: Forecast, truth: GroundTruth) -> dict[str, Any]:
    """The chunk dict of one batch (tensors detached and moved to CPU)."""

    def cpu(t: torch.Tensor) -> torch.Tensor:
        return t.detach().cpu()

    return {
        "scenario_id": list(forecast.scenario_id),
        "track_id": list(forecast.track_id),
        "agent_class": cpu(forecast.agent_class).long(),
        "trajectories": cpu(forecast.trajectories).float(),
        "probabilities": cpu(forecast.probabilities).float(),
        "focal_embedding": cpu(forecast.focal_embedding).float(),
        "scene_embedding": cpu(forecast.scene_embedding).float(),
        "gt_positions": cpu(truth.positions).float(),
        "gt_valid": cpu(truth.valid).bool(),
    }


def write_chunk(cache_dir: str | Path, index: int, chunk: dict[str, Any]) -> Path:
    """Atomically write one chunk; returns its path."""
    missing = [k for k in CHUNK_KEYS if k not in chunk]
    if missing:
        raise CacheError(f"chunk {index}: missing keys {missing}; expected {list(CHUNK_KEYS)}")
    buffer = io.BytesIO()
    torch.save(chunk, buffer)
    path = chunk_path(cache_dir, index)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def read_chunk(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        chunk = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CacheError(f"{path}: not a readable cache chunk ({type(exc).__name__}: {exc}); delete it and re-run") from exc
    if not isinstance(chunk, dict):
        raise CacheError(f"{path}: expected a dict chunk, got {type(chunk).__name__}")
    missing = [k for k in CHUNK_KEYS if k not in chunk]
    if missing:
        raise CacheError(f"{path}: missing keys {missing}; was it written by another tool or version?")
    return chunk


def read_manifest(cache_dir: str | Path) -> dict[str, Any]:
    path = Path(cache_dir) / "manifest.json"
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CacheError(f"{path}: corrupt manifest ({exc}); delete it to rebuild from the chunks") from exc


def write_manifest(cache_dir: str | Path, manifest: dict[str, Any]) -> None:
    atomic_write_text(Path(cache_dir) / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True))


def iter_chunks(cache_dir: str | Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    cache_dir = Path(cache_dir)
    if not cache_dir.is_dir():
        raise CacheError(f"{cache_dir}: no such prediction cache; run `tracs predict` first")
    for path in sorted(cache_dir.glob("chunk_*.pt")):
        yield path, read_chunk(path)


@dataclass
class CachedPredictions:
    """A whole cache concatenated: a Forecast, its ground truth and the manifest."""

    forecast: Forecast
    truth: GroundTruth
    manifest: dict[str, Any]

    def __len__(self) -> int:
        return self.forecast.batch_size


def load_cache(cache_dir: str | Path, deduplicate: bool = True) -> CachedPredictions:
    """Concatenate every chunk; with ``deduplicate`` keep the first row per scenario id
    (DistributedSampler pads splits with duplicates)."""
    chunks = [c for _, c in iter_chunks(cache_dir)]
    if not chunks:
        raise CacheError(f"{cache_dir}: the prediction cache holds no chunks; run `tracs predict` first")
    ids = [s for c in chunks for s in c["scenario_id"]]
    keep = list(range(len(ids)))
    if deduplicate:
        seen: set[str] = set()
        keep = []
        for i, s in enumerate(ids):
            if s not in seen:
                seen.add(s)
                keep.append(i)
    index = torch.tensor(keep, dtype=torch.long)

    def cat(key: str) -> torch.Tensor:
        return torch.cat([c[key] for c in chunks], dim=0)[index]

    tracks = [t for c in chunks for t in c["track_id"]]
    forecast = Forecast(
        scenario_id=[ids[i] for i in keep],
        track_id=[tracks[i] for i in keep],
        agent_class=cat("agent_class"),
        trajectories=cat("trajectories"),
        probabilities=cat("probabilities"),
        focal_embedding=cat("focal_embedding"),
        scene_embedding=cat("scene_embedding"),
    )
    truth = GroundTruth(positions=cat("gt_positions"), valid=cat("gt_valid"))
    return CachedPredictions(forecast, truth, read_manifest(cache_dir))
