"""Prediction cache storage: Forecast + ground truth in chunk files, written atomically.

The cache lets rules, trust heads and reports be re-run without the backbone. It is
plain storage (no Lightning): :mod:`tracs_plugins.lightning` writes it from
``trainer.predict`` through a ``BasePredictionWriter``; :mod:`tracs_plugins.trust`
and the reports read it.

Layout::

    <cache_dir>/manifest.json          backbone, latent size, chunk list (rewritten atomically)
    <cache_dir>/chunk_00000.pt         one torch.save'd dict per chunk (see CHUNK_KEYS)

A chunk of a backbone that predicts the other agents of each scene also holds the three
:data:`OTHER_AGENT_KEYS` (``Forecast.other_agents``), so the trust head is trained on the
TraCS scores the callback computes with them. Older chunks without them load as before
(``other_agents`` None); all chunks of one cache have them or none does.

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

from tracs_plugins.contracts import Forecast, GroundTruth, OtherAgentsForecast
from tracs_plugins.errors import TracsError
from tracs_plugins.files import atomic_write_bytes, atomic_write_text

__all__ = [
    "CHUNK_KEYS",
    "OTHER_AGENT_KEYS",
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

#: Optional keys of a chunk, present together or not at all: the backbone's predictions
#: of the other agents (``Forecast.other_agents``). A may differ between chunks.
OTHER_AGENT_KEYS: tuple[str, ...] = (
    "other_positions",  # float [B, A, T, 2]
    "other_valid",  # bool [B, A]
    "other_class",  # long [B, A], -1 for other types
)


class CacheError(TracsError, ValueError):
    """A cache folder or chunk that cannot be used; the message names the file and the fix."""


def chunk_path(cache_dir: str | Path, index: int) -> Path:
    return Path(cache_dir) / f"chunk_{index:05d}.pt"


def chunk_from_forecast(forecast: Forecast, truth: GroundTruth) -> dict[str, Any]:
    """The chunk dict of one batch (tensors detached and moved to CPU)."""

    def cpu(t: torch.Tensor) -> torch.Tensor:
        return t.detach().cpu()

    chunk: dict[str, Any] = {
        "scenario_id": list(forecast.scenario_id),
        "track_id": list(forecast.track_id),
        "agent_class": cpu(forecast.agent_class).long(),
        "trajectories": cpu(forecast.trajectories).double(),  # global positions: float64
        "probabilities": cpu(forecast.probabilities).float(),
        "focal_embedding": cpu(forecast.focal_embedding).float(),
        "scene_embedding": cpu(forecast.scene_embedding).float(),
        "gt_positions": cpu(truth.positions).double(),
        "gt_valid": cpu(truth.valid).bool(),
    }
    if forecast.other_agents is not None:
        oa = forecast.other_agents
        chunk["other_positions"] = cpu(oa.positions).double()
        chunk["other_valid"] = cpu(oa.valid).bool()
        chunk["other_class"] = cpu(oa.agent_class).long()
    return chunk


def _other_agents_problem(chunk: dict[str, Any]) -> str | None:
    """Why the chunk's other-agent keys cannot be used (None: fine, or absent altogether)."""
    present = [k for k in OTHER_AGENT_KEYS if k in chunk]
    if not present:
        return None
    if len(present) != len(OTHER_AGENT_KEYS):
        missing = [k for k in OTHER_AGENT_KEYS if k not in chunk]
        return (f"has other-agent keys {present} but not {missing} (the three {list(OTHER_AGENT_KEYS)} come "
                "together or not at all)")
    pos, valid, cls = (chunk[k] for k in OTHER_AGENT_KEYS)
    if not all(isinstance(t, torch.Tensor) for t in (pos, valid, cls)):
        return f"expected tensors for {list(OTHER_AGENT_KEYS)}"
    b = len(chunk["scenario_id"])
    if pos.ndim != 4 or pos.shape[0] != b or pos.shape[-1] != 2:
        return f"expected `other_positions` of shape [B={b}, A, T, 2] but got {tuple(pos.shape)}"
    if tuple(valid.shape) != tuple(pos.shape[:2]) or tuple(cls.shape) != tuple(pos.shape[:2]):
        return (f"expected `other_valid` and `other_class` of shape {tuple(pos.shape[:2])} but got "
                f"{tuple(valid.shape)} and {tuple(cls.shape)}")
    return None


def write_chunk(cache_dir: str | Path, index: int, chunk: dict[str, Any]) -> Path:
    """Atomically write one chunk; returns its path."""
    missing = [k for k in CHUNK_KEYS if k not in chunk]
    if missing:
        raise CacheError(f"chunk {index}: missing keys {missing}; expected {list(CHUNK_KEYS)}")
    problem = _other_agents_problem(chunk)
    if problem:
        raise CacheError(f"chunk {index}: {problem}")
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
    problem = _other_agents_problem(chunk)
    if problem:
        raise CacheError(f"{path}: {problem}; delete it and re-run `tracs predict`")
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
    (DistributedSampler pads splits with duplicates).

    Chunks with other agents' predictions give ``forecast.other_agents``, with A padded to
    the largest over the chunks (padding slots: invalid, class -1, positions 0).
    """
    items = list(iter_chunks(cache_dir))
    chunks = [c for _, c in items]
    if not chunks:
        raise CacheError(f"{cache_dir}: the prediction cache holds no chunks; run `tracs predict` first")
    has_others = OTHER_AGENT_KEYS[0] in chunks[0]
    for path, c in items[1:]:
        if (OTHER_AGENT_KEYS[0] in c) != has_others:
            this, first = ("has", "lacks") if not has_others else ("lacks", "has")
            raise CacheError(
                f"{path}: {this} the other agents' predictions ({', '.join(OTHER_AGENT_KEYS)}) that "
                f"{items[0][0].name} {first}: the cache mixes chunks of different runs or versions; "
                "re-run `tracs predict` into an empty folder"
            )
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

    other = None
    if has_others:
        width = max(int(c["other_valid"].shape[1]) for c in chunks)

        def pad(t: torch.Tensor, value: float | bool | int) -> torch.Tensor:
            extra = width - t.shape[1]
            if extra == 0:
                return t
            filler = torch.full((t.shape[0], extra, *t.shape[2:]), value, dtype=t.dtype)
            return torch.cat([t, filler], dim=1)

        other = OtherAgentsForecast(
            positions=torch.cat([pad(c["other_positions"], 0.0) for c in chunks], dim=0)[index],
            valid=torch.cat([pad(c["other_valid"], False) for c in chunks], dim=0)[index],
            agent_class=torch.cat([pad(c["other_class"], -1) for c in chunks], dim=0)[index],
        )

    tracks = [t for c in chunks for t in c["track_id"]]
    forecast = Forecast(
        scenario_id=[ids[i] for i in keep],
        track_id=[tracks[i] for i in keep],
        agent_class=cat("agent_class"),
        trajectories=cat("trajectories"),
        probabilities=cat("probabilities"),
        focal_embedding=cat("focal_embedding"),
        scene_embedding=cat("scene_embedding"),
        other_agents=other,
    )
    truth = GroundTruth(positions=cat("gt_positions"), valid=cat("gt_valid"))
    return CachedPredictions(forecast, truth, read_manifest(cache_dir))
