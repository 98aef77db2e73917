"""Helpers shared by the sim tests (a uniquely named module: tests/*/conftest.py collide as `conftest`)."""

from __future__ import annotations

from pathlib import Path

from tracs_plugins.sim import SimConfig


def tiny_config(root: Path, **overrides) -> SimConfig:
    """3 short episodes (one per split), 20 scenarios: the whole pipeline in seconds."""
    data = {
        "root": str(root),
        "num_scenarios": 20,
        "seed": 7,
        "scenarios_per_episode": 12,
        "splits": {"train": 0.6, "val": 0.2, "test": 0.2},
        "workers": 1,
        "demand": {"agents_per_minute": 160, "duration_s": 60, "warmup_s": 20},
    }
    data.update(overrides)
    return SimConfig.from_dict(data)
