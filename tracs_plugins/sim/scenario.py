"""Write one window as an AV2 scenario folder: parquet via av2's serializer, map JSON beside it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracs_plugins.files import atomic_replace_from, atomic_write_text
from tracs_plugins.sim.config import WindowConfig
from tracs_plugins.sim.mapconv import AV2Map
from tracs_plugins.sim.simulate import Trajectories
from tracs_plugins.sim.windows import Window

__all__ = ["build_scenario", "scenario_table", "write_scenario", "scenario_files", "is_complete", "WRITERS"]

#: ``fast``: the serializer's exact table built column-wise (tests compare it with av2's
#: serializer); ``av2``: av2's ``serialize_argoverse_scenario_parquet`` itself (~50x slower).
WRITERS = ("fast", "av2")


def scenario_files(directory: Path, scenario_id: str) -> tuple[Path, Path]:
    return directory / f"scenario_{scenario_id}.parquet", directory / f"log_map_archive_{scenario_id}.json"


def is_complete(directory: Path, scenario_id: str) -> bool:
    """Both files present (each is written atomically, the parquet last)."""
    parquet, map_json = scenario_files(directory, scenario_id)
    return parquet.is_file() and map_json.is_file()


def _timestamps(window: Window, episode_dt: float, cfg: WindowConfig) -> np.ndarray:
    """Float nanoseconds, as av2's loader reconstructs them (``np.linspace``) for real AV2."""
    t0 = float(round(window.start * episode_dt * 1e9))
    return t0 + np.rint(np.arange(cfg.num_steps) * cfg.dt * 1e9)


def _track_ids(traj: Trajectories, kept: np.ndarray, track_ids: np.ndarray | None) -> np.ndarray:
    """Track ids of the kept agents (``track_ids`` renames some, e.g. the ego to ``"AV"``)."""
    if track_ids is not None:
        return np.asarray(track_ids, dtype=object)
    return np.array([str(traj.agent_ids[a]) for a in kept.tolist()], dtype=object)


def scenario_table(
    traj: Trajectories,
    window: Window,
    kept: np.ndarray,
    categories: np.ndarray,
    agent_class: np.ndarray,
    cfg: WindowConfig,
    scenario_id: str,
    city_name: str,
    track_ids: np.ndarray | None = None,
):
    """The DataFrame av2's serializer writes for :func:`build_scenario`'s scenario, built column-wise.

    Same columns, order, dtypes and row order (tracks in ``kept`` order, states by
    timestep), without creating one Python object per state.
    """
    import pandas as pd

    n, h = cfg.num_steps, cfg.history_steps
    sl = slice(window.start, window.start + n)
    valid = traj.valid[kept, sl]
    rows, steps = np.nonzero(valid)  # row-major: track by track, timestep ascending
    x, y = traj.x[kept, sl][rows, steps], traj.y[kept, sl][rows, steps]
    heading = traj.heading[kept, sl][rows, steps].astype(np.float64)
    speed = traj.speed[kept, sl][rows, steps].astype(np.float64)
    ids = _track_ids(traj, kept, track_ids)
    types = np.array([str(agent_class[a]) for a in kept.tolist()], dtype=object)
    ts = _timestamps(window, traj.dt, cfg)
    df = pd.DataFrame({
        "observed": steps < h,
        "track_id": ids[rows],
        "object_type": types[rows],
        "object_category": categories.astype(np.int64)[rows],
        "timestep": steps.astype(np.int64),
        "position_x": x,
        "position_y": y,
        "heading": heading,
        "velocity_x": speed * np.cos(heading),
        "velocity_y": speed * np.sin(heading),
    })
    df["scenario_id"] = scenario_id
    df["start_timestamp"] = ts[0]
    df["end_timestamp"] = ts[-1]
    df["num_timestamps"] = len(ts)
    df["focal_track_id"] = str(traj.agent_ids[window.focal])
    df["city"] = city_name
    return df


def build_scenario(
    traj: Trajectories,
    window: Window,
    kept: np.ndarray,
    categories: np.ndarray,
    agent_class: np.ndarray,
    cfg: WindowConfig,
    scenario_id: str,
    city_name: str,
    track_ids: np.ndarray | None = None,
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
    ids = _track_ids(traj, kept, track_ids)
    for row, agent in enumerate(kept.tolist()):
        steps = np.flatnonzero(valid[row])
        rx, ry, rh = x[row, steps].tolist(), y[row, steps].tolist(), heading[row, steps].tolist()
        rvx, rvy = vx[row, steps].tolist(), vy[row, steps].tolist()
        states = [
            ObjectState(observed=t < h, timestep=t, position=(px, py), heading=hd, velocity=(ux, uy))
            for t, px, py, hd, ux, uy in zip(steps.tolist(), rx, ry, rh, rvx, rvy, strict=True)
        ]
        tracks.append(Track(
            track_id=str(ids[row]), object_states=states,
            object_type=ObjectType(str(agent_class[agent])), category=TrackCategory(int(categories[row])),
        ))
    timestamps = _timestamps(window, traj.dt, cfg)
    return ArgoverseScenario(
        scenario_id=scenario_id, timestamps_ns=timestamps, tracks=tracks,
        focal_track_id=str(traj.agent_ids[window.focal]), city_name=city_name, map_id=None, slice_id=None,
    )


def write_scenario(directory: Path, scenario_id: str, payload, av2_map: AV2Map, bbox: tuple[float, float, float, float]) -> None:
    """Map JSON (atomic), then the parquet through a temporary file and ``os.replace``.

    ``payload`` is an ``ArgoverseScenario`` (written with av2's serializer) or the
    DataFrame of :func:`scenario_table` (written with the same ``DataFrame.to_parquet``).
    """
    parquet, map_json = scenario_files(directory, scenario_id)
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write_text(map_json, av2_map.crop_json(*bbox))
    def write(tmp: Path) -> None:
        if hasattr(payload, "to_parquet"):
            payload.to_parquet(tmp)
        else:
            from av2.datasets.motion_forecasting.scenario_serialization import (
                serialize_argoverse_scenario_parquet,
            )

            serialize_argoverse_scenario_parquet(tmp, payload)

    atomic_replace_from(parquet, write)
