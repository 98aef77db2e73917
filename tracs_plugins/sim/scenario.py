"""Write one window as an AV2 scenario folder: parquet via av2's serializer, map JSON beside it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from tracs_plugins.cache import atomic_write_text
from tracs_plugins.sim.config import WindowConfig
from tracs_plugins.sim.mapconv import AV2Map
from tracs_plugins.sim.simulate import Trajectories
from tracs_plugins.sim.windows import Window

__all__ = ["build_scenario", "write_scenario", "scenario_files", "is_complete"]


def scenario_files(directory: Path, scenario_id: str) -> tuple[Path, Path]:
    return directory / f"scenario_{scenario_id}.parquet", directory / f"log_map_archive_{scenario_id}.json"


def is_complete(directory: Path, scenario_id: str) -> bool:
    """Both files present (each is written atomically, the parquet last)."""
    parquet, map_json = scenario_files(directory, scenario_id)
    return parquet.is_file() and map_json.is_file()


def build_scenario(
    traj: Trajectories,
    window: Window,
    kept: np.ndarray,
    categories: np.ndarray,
    agent_class: np.ndarray,
    cfg: WindowConfig,
    scenario_id: str,
    city_name: str,
):
    """The ``av2`` ``ArgoverseScenario`` of one window (timesteps relative to its start)."""
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        ObjectType,
        Track,
        TrackCategory,
    )

    n, h = cfg.num_steps, cfg.history_steps
    sl = slice(window.start, window.start + n)
    valid = traj.valid[kept, sl]
    x, y = traj.x[kept, sl], traj.y[kept, sl]
    heading = traj.heading[kept, sl].astype(np.float64)
    speed = traj.speed[kept, sl].astype(np.float64)
    vx, vy = speed * np.cos(heading), speed * np.sin(heading)
    tracks = []
    for row, agent in enumerate(kept.tolist()):
        steps = np.flatnonzero(valid[row])
        rx, ry, rh = x[row, steps].tolist(), y[row, steps].tolist(), heading[row, steps].tolist()
        rvx, rvy = vx[row, steps].tolist(), vy[row, steps].tolist()
        states = [
            ObjectState(observed=t < h, timestep=t, position=(px, py), heading=hd, velocity=(ux, uy))
            for t, px, py, hd, ux, uy in zip(steps.tolist(), rx, ry, rh, rvx, rvy, strict=True)
        ]
        tracks.append(Track(
            track_id=str(traj.agent_ids[agent]), object_states=states,
            object_type=ObjectType(str(agent_class[agent])), category=TrackCategory(int(categories[row])),
        ))
    t0 = int(round(window.start * traj.dt * 1e9))
    timestamps = t0 + np.rint(np.arange(n) * cfg.dt * 1e9).astype(np.int64)
    return ArgoverseScenario(
        scenario_id=scenario_id, timestamps_ns=timestamps, tracks=tracks,
        focal_track_id=str(traj.agent_ids[window.focal]), city_name=city_name, map_id=None, slice_id=None,
    )


def write_scenario(directory: Path, scenario, av2_map: AV2Map, bbox: tuple[float, float, float, float]) -> None:
    """Map JSON (atomic), then the parquet through a temporary file and ``os.replace``."""
    from av2.datasets.motion_forecasting.scenario_serialization import serialize_argoverse_scenario_parquet

    parquet, map_json = scenario_files(directory, scenario.scenario_id)
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write_text(map_json, av2_map.crop_json(*bbox))
    fd, tmp = tempfile.mkstemp(prefix=f".{parquet.name}.", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        serialize_argoverse_scenario_parquet(Path(tmp), scenario)
        os.replace(tmp, parquet)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
