"""Deprecated: the fast parquet reader is now :func:`tracs_plugins.scene.load_scene` itself.

Kept so that code importing ``load_scene_fast``/``read_scenario_parquet`` from here keeps
working; both names are the ones in :mod:`tracs_plugins.scene`.
"""

from __future__ import annotations

from tracs_plugins.scene import load_scene as load_scene_fast
from tracs_plugins.scene import read_scenario_parquet

__all__ = ["load_scene_fast", "read_scenario_parquet"]
