"""AV2 data module: train/val/test scenarios from the AV2 folder layout.

``<root>/<split>/<scenario_id>/{scenario_<id>.parquet, log_map_archive_*.json}`` is the
layout of real AV2 and of :mod:`tracs_plugins.sim` output, so one code path serves both.
Subsets are deterministic (seeded permutation of the sorted ids); the TraCS callback
reaches single scenarios through :meth:`AV2DataModule.scene`.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.errors import TracsError
from tracs_plugins.pipeline.dataset import AV2ScenarioDataset, ChunkKey, collate_scenarios
from tracs_plugins.pipeline.features import FeatureConfig
from tracs_plugins.scene import Scene, SceneError, find_scenario_files, load_scene

__all__ = ["AV2DataModule", "DataRootError", "ChunkBatchSampler", "select_subset", "SPLITS"]

logger = logging.getLogger(__name__)
# ChunkBatchSampler returns every index (the last chunk may be short); Lightning cannot know that
warnings.filterwarnings("ignore", message=r".*custom batch sampler `ChunkBatchSampler`.*")

SPLITS: tuple[str, ...] = ("train", "val", "test")

Subset = int | float | list[str] | None


class DataRootError(TracsError, FileNotFoundError):
    """A data root without the AV2 layout; the message lists what was found instead."""


def _listing(path: Path, limit: int = 10) -> str:
    if not path.is_dir():
        return "(does not exist)"
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in path.iterdir())
    if not names:
        return "(empty)"
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def select_subset(ids: Sequence[str], subset: Subset, seed: int, split: str) -> list[str]:
    """Deterministic subset: ``int`` n or ``float`` fraction of a seeded permutation, or explicit ids.

    The result is sorted, so the same settings give the same scenarios in the same order
    on every machine.
    """
    ids = sorted(ids)
    if subset is None:
        return ids
    if isinstance(subset, (list, tuple)):
        missing = sorted(set(subset) - set(ids))
        if missing:
            raise DataRootError(f"split {split!r}: scenario ids not found: {missing[:5]}{' ...' if len(missing) > 5 else ''}")
        return sorted(set(subset))
    if isinstance(subset, bool) or not isinstance(subset, (int, float)):
        raise ValueError(f"Expected `{split}_subset` to be an int, a float in (0, 1], a list of ids or None but got {subset!r}")
    if isinstance(subset, float):
        if not 0.0 < subset <= 1.0:
            raise ValueError(f"Expected `{split}_subset` as a fraction in (0, 1] but got {subset}")
        n = max(1, int(round(subset * len(ids))))
    else:
        if subset < 1:
            raise ValueError(f"Expected `{split}_subset` >= 1 but got {subset}")
        n = min(int(subset), len(ids))
    perm = np.random.default_rng(seed).permutation(len(ids))[:n]
    return sorted(ids[i] for i in perm)


class ChunkBatchSampler(Sampler[list[ChunkKey]]):
    """Contiguous batches numbered as prediction-cache chunks, skipping finished ones.

    Batch ``c`` holds dataset indices ``[c * batch_size, (c + 1) * batch_size)``; with
    several processes, rank ``r`` of ``w`` takes the chunks ``c % w == r``. Keys are
    ``(c, index)`` so every item knows its chunk.
    """

    def __init__(self, num_items: int, batch_size: int, skip: set[int] | None = None,
                 rank: int = 0, world_size: int = 1) -> None:
        self.num_items = num_items
        self.batch_size = batch_size
        self.skip = set(skip or ())
        self.rank = rank
        self.world_size = world_size

    @property
    def num_chunks(self) -> int:
        return (self.num_items + self.batch_size - 1) // self.batch_size

    def chunks(self) -> list[int]:
        return [c for c in range(self.num_chunks) if c % self.world_size == self.rank and c not in self.skip]

    def __iter__(self) -> Iterator[list[ChunkKey]]:
        for c in self.chunks():
            stop = min((c + 1) * self.batch_size, self.num_items)
            yield [(c, i) for i in range(c * self.batch_size, stop)]

    def __len__(self) -> int:
        return len(self.chunks())


class AV2DataModule(pl.LightningDataModule):
    """Scenarios of an AV2-layout root for fit / validate / test / predict.

    The time axis (``num_history_steps``, ``num_future_steps``, ``dt``) is stated here
    once: the LightningCLI links it to the backbone's arguments, and the TraCS callback
    and the prediction cache read it from this module.

    Args:
        root: folder holding train/, val/, test/ (any subset of them).
        batch_size: scenarios per batch (one focal agent each).
        num_workers: DataLoader worker processes.
        train_subset: None (all), an int count, a float fraction, or a list of scenario
            ids of the train split; drawn with `seed`.
        val_subset: the same for the val split.
        test_subset: the same for the test split.
        seed: subset draw and training shuffle.
        num_history_steps: observed steps per scenario (AV2: 50).
        num_future_steps: predicted steps per scenario (AV2: 60).
        dt: seconds between steps (AV2: 0.1).
        max_agents: agents kept per scenario, focal first, then the nearest.
        max_lanes: map polylines kept per scenario, nearest first.
        lane_points: points each polyline is resampled to.
        max_lane_distance: polylines farther than this (m) from the focal agent are dropped.
        predict_split: the split `trainer.predict` runs on.
        cache_dir: optional on-disk cache of preprocessed items.

    Example:
        >>> dm = AV2DataModule("/data/av2", batch_size=32, test_subset=1000)  # doctest: +SKIP
        >>> dm.setup("test"); scene = dm.scene(dm.scenario_ids("test")[0])  # doctest: +SKIP
    """

    def __init__(
        self,
        root: str | Path,
        batch_size: int = 32,
        num_workers: int = 0,
        train_subset: Subset = None,
        val_subset: Subset = None,
        test_subset: Subset = None,
        seed: int = 0,
        num_history_steps: int = AV2_HISTORY_STEPS,
        num_future_steps: int = AV2_FUTURE_STEPS,
        dt: float = AV2_DT,
        max_agents: int = 32,
        max_lanes: int = 96,
        lane_points: int = 20,
        max_lane_distance: float = 120.0,
        predict_split: str = "test",
        cache_dir: str | Path | None = None,
    ) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"Expected `batch_size` >= 1 but got {batch_size}")
        if predict_split not in SPLITS:
            raise ValueError(f"Expected `predict_split` to be one of {list(SPLITS)} but got {predict_split!r}")
        self.save_hyperparameters()
        self.root = Path(root).expanduser()
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.subsets: dict[str, Subset] = {"train": train_subset, "val": val_subset, "test": test_subset}
        self.seed = seed
        self.predict_split = predict_split
        self.cache_dir = cache_dir
        if not dt > 0:
            raise ValueError(f"Expected `dt` > 0 seconds but got {dt!r}")
        self.dt = float(dt)
        self.features = FeatureConfig(num_history_steps, num_future_steps, max_agents, max_lanes,
                                      lane_points, max_lane_distance)
        self._ids: dict[str, list[str]] = {}
        self._datasets: dict[str, AV2ScenarioDataset] = {}
        self._predict_skip: set[int] = set()
        if not self.available_splits():  # wrong root: say so at construction, before any trainer work
            self._discover(SPLITS[0])

    @property
    def num_history_steps(self) -> int:
        return self.features.num_history_steps

    @property
    def num_future_steps(self) -> int:
        return self.features.num_future_steps

    # ---- discovery -------------------------------------------------------------------
    def available_splits(self) -> list[str]:
        return [s for s in SPLITS if (self.root / s).is_dir()]

    def _discover(self, split: str) -> list[str]:
        if not self.root.is_dir():
            raise DataRootError(
                f"data root {self.root} does not exist; expected a folder with {list(SPLITS)} "
                f"sub-folders (parent holds: {_listing(self.root.parent)})"
            )
        split_dir = self.root / split
        if not split_dir.is_dir():
            raise DataRootError(
                f"data root {self.root} has no `{split}/` folder; found: {_listing(self.root)}. "
                f"Expected <root>/{{{','.join(SPLITS)}}}/<scenario_id>/scenario_<id>.parquet"
            )
        ids = sorted(p.name for p in split_dir.iterdir() if p.is_dir())
        if not ids:
            raise DataRootError(f"{split_dir} holds no scenario folders; found: {_listing(split_dir)}")
        return ids

    def scenario_ids(self, split: str = "test") -> list[str]:
        """The (subset of) scenario ids served for ``split``, sorted."""
        if split not in self._ids:
            if split not in SPLITS:
                raise ValueError(f"Expected `split` to be one of {list(SPLITS)} but got {split!r}")
            ids = select_subset(self._discover(split), self.subsets[split], self.seed, split)
            for sid in ids:  # fail now (a glob per folder), not after an hour of inference
                find_scenario_files(self.root / split / sid)
            self._ids[split] = ids
            logger.info("%s: %d scenarios from %s", split, len(ids), self.root / split)
        return self._ids[split]

    def scenario_dir(self, scenario_id: str, split: str = "test") -> Path:
        path = self.root / split / scenario_id
        if not path.is_dir():
            raise SceneError(f"{path}: no such scenario folder in split {split!r} of {self.root}")
        return path

    def scene(self, scenario_id: str, split: str = "test") -> Scene:
        """The full :class:`Scene` (av2 objects and map) of one scenario, for scenario-level work."""
        return load_scene(self.scenario_dir(scenario_id, split), self.features.num_history_steps)

    def dataset(self, split: str) -> AV2ScenarioDataset:
        if split not in self._datasets:
            self._datasets[split] = AV2ScenarioDataset(
                self.root / split, self.scenario_ids(split), split, self.features, self.cache_dir
            )
        return self._datasets[split]

    # ---- Lightning ---------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        needed = {"fit": ["train", "val"], "validate": ["val"], "test": ["test"],
                  "predict": [self.predict_split], None: self.available_splits()}[stage]
        for split in needed:
            if stage == "fit" and split == "val" and not (self.root / "val").is_dir():
                logger.warning("%s has no val/ folder: training without validation", self.root)
                continue
            self.dataset(split)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        generator = torch.Generator().manual_seed(self.seed) if shuffle else None
        return DataLoader(
            self.dataset(split),
            batch_size=self.batch_size,
            shuffle=shuffle,
            generator=generator,
            num_workers=self.num_workers,
            collate_fn=collate_scenarios,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader | list:
        if not (self.root / "val").is_dir():
            return []
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def skip_predict_chunks(self, chunks: set[int]) -> None:
        """Called by the prediction-cache writer on resume: do not load these chunks again."""
        self._predict_skip = set(chunks)

    def predict_dataloader(self) -> DataLoader:
        trainer = self.trainer
        rank = trainer.global_rank if trainer is not None else 0
        world = trainer.world_size if trainer is not None else 1
        dataset = self.dataset(self.predict_split)
        sampler = ChunkBatchSampler(len(dataset), self.batch_size, self._predict_skip, rank, world)
        if self._predict_skip:
            logger.info("predict: %d of %d chunks already cached; %d to compute on this rank",
                        len(self._predict_skip & set(range(sampler.num_chunks))), sampler.num_chunks,
                        len(sampler))
        return DataLoader(dataset, batch_sampler=sampler, num_workers=self.num_workers,
                          collate_fn=collate_scenarios)

    def state_dict(self) -> dict[str, Any]:
        return {"seed": self.seed}
