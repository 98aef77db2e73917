"""Fixtures for the Lightning tests: tiny AV2-layout roots (synthetic, and the real scenario).

Shared by engineers E and F: append new fixtures at the end, do not edit existing ones.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from synthetic_av2 import write_dataset  # noqa: E402  (tests/lightning is on sys.path)

os.environ.setdefault("WANDB_MODE", "offline")
# The CI machine is shared: with two intra-op threads competing with other processes,
# torch's OpenMP spin-waits make a training step ~30x slower than with one thread.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``train`` 24, ``val`` 8, ``test`` 8 synthetic scenarios in the AV2 layout."""
    return write_dataset(tmp_path_factory.mktemp("synthetic_av2"), {"train": 24, "val": 8, "test": 8}, seed=0)


@pytest.fixture(scope="session")
def real_root(tmp_path_factory: pytest.TempPathFactory, real_scenario_dir: Path) -> Path:
    """An AV2 root whose ``test/`` split is the one real scenario (symlinked, never copied)."""
    root = tmp_path_factory.mktemp("real_av2")
    (root / "test").mkdir()
    (root / "test" / real_scenario_dir.name).symlink_to(real_scenario_dir, target_is_directory=True)
    return root
