"""Shared fixtures: the real AV2 scenario in ../shared (skipped cleanly where absent)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
from synthetic_av2 import write_dataset  # tests/ is on sys.path (this conftest's folder)

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch_geometric")

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_AV2 = Path(os.environ.get("TRACS_SHARED_AV2", REPO_ROOT.parent / "shared" / "data" / "av2"))


@pytest.fixture(scope="session")
def shared_av2() -> Path:
    if not SHARED_AV2.is_dir():
        pytest.skip(f"shared AV2 data not found at {SHARED_AV2}")
    return SHARED_AV2


@pytest.fixture(scope="session")
def real_scenario_dir(shared_av2: Path) -> Path:
    dirs = sorted((shared_av2 / "forecasting_scenarios").iterdir())
    if not dirs:
        pytest.skip("no scenario folder in the shared AV2 data")
    return dirs[0]


@pytest.fixture(scope="session")
def dummy_map_dir(shared_av2: Path) -> Path:
    dirs = sorted((shared_av2 / "static_maps").iterdir())
    if not dirs:
        pytest.skip("no dummy map in the shared AV2 data")
    return dirs[0]


@pytest.fixture(scope="session")
def real_scene(real_scenario_dir: Path):
    from tracs_plugins.scene import load_scene

    return load_scene(real_scenario_dir)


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
