"""One split of an AV2-layout folder as a map-style dataset, and the batch collate.

Items are the tensors of :func:`tracs_plugins.pipeline.features.extract_features`;
:func:`collate_scenarios` pads agents and polylines to the largest scenario of the
batch (masks say what is real), so batches carry no fixed-size padding.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from tracs_plugins.files import atomic_write_bytes, folder_fingerprint
from tracs_plugins.pipeline.features import FeatureConfig, extract_features

__all__ = ["AV2ScenarioDataset", "collate_scenarios", "ChunkKey"]

logger = logging.getLogger(__name__)

#: A dataset key that also names the prediction-cache chunk its batch belongs to.
ChunkKey = tuple[int, int]

_STRING_KEYS = ("scenario_id", "track_id", "scenario_dir")
#: Variable-length per-scenario arrays, padded in the collate, and the mask key each gets.
_PADDED = {
    "agent_positions": "agent_mask",
    "agent_valid": None,
    "agent_type": None,
    "lane_points": "lane_mask",
    "lane_type": None,
    "lane_intersection": None,
}


class AV2ScenarioDataset(Dataset):
    """The scenarios ``<split_dir>/<scenario_id>/`` named by ``scenario_ids``.

    Args:
        split_dir: ``<root>/<split>``.
        scenario_ids: the folders to serve, in order.
        split: split name, copied into every item.
        config: what an item holds.
        cache_dir: optional folder for preprocessed items (one ``.pt`` per scenario,
            written atomically, keyed by the feature settings); ``None`` computes every
            item on the fly (10-16 ms a scenario).
    """

    def __init__(
        self,
        split_dir: str | Path,
        scenario_ids: Sequence[str],
        split: str,
        config: FeatureConfig | None = None,
        cache_dir: str | Path | None = None,
    ) -> None:
        self.split_dir = Path(split_dir)
        self.scenario_ids = list(scenario_ids)
        self.split = split
        self.config = config or FeatureConfig()
        self.cache_dir = Path(cache_dir) / split / self.config.digest if cache_dir is not None else None

    def __len__(self) -> int:
        return len(self.scenario_ids)

    def scenario_dir(self, index: int) -> Path:
        return self.split_dir / self.scenario_ids[index]

    def _load(self, index: int) -> dict[str, Any]:
        sid = self.scenario_ids[index]
        folder = self.split_dir / sid
        # keyed by the folder's files too: another root with the same ids, or an edited scenario, is rebuilt
        cached = self.cache_dir / f"{sid}-{folder_fingerprint(folder)}.pt" if self.cache_dir is not None else None
        if cached is not None and cached.exists():
            try:
                return torch.load(cached, map_location="cpu", weights_only=True)
            except Exception as exc:  # a foreign or truncated file: rebuild it
                logger.warning("%s: unreadable feature cache (%s); rebuilding", cached, exc)
        raw = extract_features(folder, self.config)
        item = {k: (torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v)
                for k, v in raw.items()}
        if cached is not None:
            buffer = io.BytesIO()
            torch.save(item, buffer)
            atomic_write_bytes(cached, buffer.getvalue())
        return item

    def __getitem__(self, key: int | ChunkKey) -> dict[str, Any]:
        chunk: int | None = None
        if isinstance(key, tuple):
            chunk, index = key
        else:
            index = int(key)
        item = dict(self._load(index))
        item["index"] = index
        item["split"] = self.split
        # upstream adapters (QCNet, DeMo, Polaris) run their own preprocessing on the folder
        item["scenario_dir"] = str(self.scenario_dir(index))
        if chunk is not None:
            item["chunk_index"] = chunk
        return item


def _pad(tensors: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack tensors of different first-dimension sizes; returns (padded, mask[B, N])."""
    n = max((t.shape[0] for t in tensors), default=0)
    n = max(n, 1)  # keep one (masked) slot so downstream attention never sees an empty axis
    out = tensors[0].new_zeros((len(tensors), n, *tensors[0].shape[1:]))
    mask = torch.zeros((len(tensors), n), dtype=torch.bool)
    for i, t in enumerate(tensors):
        out[i, : t.shape[0]] = t
        mask[i, : t.shape[0]] = True
    return out, mask


def collate_scenarios(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch scenario items: strings as lists, fixed-size tensors stacked, the rest padded."""
    if not items:
        raise ValueError("Expected a non-empty list of scenario items")
    batch: dict[str, Any] = {k: [it[k] for it in items] for k in _STRING_KEYS}
    splits = {it["split"] for it in items}
    batch["split"] = splits.pop() if len(splits) == 1 else [it["split"] for it in items]
    batch["index"] = torch.tensor([it["index"] for it in items], dtype=torch.long)
    batch["agent_class"] = torch.tensor([it["agent_class"] for it in items], dtype=torch.long)
    if "chunk_index" in items[0]:
        chunks = {it["chunk_index"] for it in items}
        if len(chunks) != 1:
            raise ValueError(f"Expected one chunk per batch but got chunks {sorted(chunks)}")
        batch["chunk_index"] = chunks.pop()
    for key in ("history", "future", "future_valid", "origin", "rotation"):
        batch[key] = torch.stack([it[key] for it in items])
    for key, mask_key in _PADDED.items():
        padded, mask = _pad([it[key] for it in items])
        batch[key] = padded
        if mask_key is not None:
            batch[mask_key] = mask
    return batch
