"""Per-scenario cache of an upstream model's own preprocessed input.

Upstream preprocessing (QCNet's map graph, DeMo / Polaris' extractor) costs far more
than a forward pass on a CPU, and the second epoch of a fit or a re-run of ``tracs
test`` should not pay it again. Items are kept in memory (bounded, least recently used
first out) and, with ``cache_dir``, on disk as one ``torch.save`` file per scenario,
written atomically. The key is the scenario folder's files (name, size, mtime) plus the
preprocessing settings, so an edited scenario or other settings never hit a stale item.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from collections import OrderedDict
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from tracs_plugins.files import atomic_write_bytes, folder_fingerprint

__all__ = ["PreprocessCache", "folder_fingerprint"]

logger = logging.getLogger(__name__)


class PreprocessCache:
    """``get(folder, build)`` returns ``build(folder)``, computed once per scenario and settings.

    Args:
        settings: what the preprocessing depends on (upstream name, checkout, steps ...);
            part of every key and of the on-disk folder name.
        cache_dir: optional folder for items on disk (``<cache_dir>/<settings digest>/``).
        max_items: items kept in memory.
    """

    def __init__(self, settings: Mapping[str, Any], cache_dir: str | Path | None = None,
                 max_items: int = 256) -> None:
        self.digest = hashlib.sha1(json.dumps(dict(settings), sort_keys=True, default=str).encode()).hexdigest()[:12]
        self.cache_dir = Path(cache_dir) / self.digest if cache_dir is not None else None
        self.max_items = max_items
        self._memory: OrderedDict[str, Any] = OrderedDict()
        self.misses = 0  # how many items were built (tests and benchmarks read it)

    def get(self, folder: str | Path, build: Callable[[Path], Any]) -> Any:
        folder = Path(folder)
        key = f"{folder.name}-{folder_fingerprint(folder)}"
        if key in self._memory:
            self._memory.move_to_end(key)
            return self._memory[key]
        item = self._read(key)
        if item is None:
            item = build(folder)
            self.misses += 1
            self._write(key, item)
        self._memory[key] = item
        while len(self._memory) > self.max_items:
            self._memory.popitem(last=False)
        return item

    def _path(self, key: str) -> Path | None:
        return self.cache_dir / f"{key}.pt" if self.cache_dir is not None else None

    def _read(self, key: str) -> Any:
        path = self._path(key)
        if path is None or not path.exists():
            return None
        try:
            return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # truncated or foreign: rebuild it
            logger.warning("%s: unreadable preprocessing cache (%s); rebuilding", path, exc)
            return None

    def _write(self, key: str, item: Any) -> None:
        path = self._path(key)
        if path is None:
            return
        buffer = io.BytesIO()
        torch.save(item, buffer)
        atomic_write_bytes(path, buffer.getvalue())
