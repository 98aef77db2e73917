"""Agent-centric tensors of one AV2 scenario folder, built with array operations.

The reference backbone (and any backbone that wants the same inputs) reads these
tensors. They come from the project's one AV2 reader (:mod:`tracs_plugins.av2io`), the
same parsed parquet columns and map JSON that :func:`tracs_plugins.scene.load_scene`
builds av2's objects from, but straight from the column arrays: av2's object model
builds one Python object per state; the arrays need none.

Frames: everything model-facing is in the focal agent's frame at the last observed
step (origin = focal position, x axis = focal heading); ``origin`` and ``rotation``
map it back (``global = local @ rotation.T + origin``, :mod:`tracs_plugins.frames`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from hashlib import sha1
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.av2io import SceneError, find_scenario_files, read_map_file, read_scenario_table
from tracs_plugins.constants import AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.contracts import class_index
from tracs_plugins.frames import to_local
from tracs_plugins.vocabulary import AV2_OBJECT_TYPE_TO_CLASS

__all__ = [
    "FeatureConfig",
    "AV2_OBJECT_TYPES",
    "LANE_TYPES",
    "extract_features",
]

logger = logging.getLogger(__name__)

#: AV2 ``ObjectType`` values in a fixed order (index = ``agent_type`` in the tensors).
AV2_OBJECT_TYPES: tuple[str, ...] = (
    "vehicle",
    "pedestrian",
    "motorcyclist",
    "cyclist",
    "bus",
    "static",
    "background",
    "construction",
    "riderless_bicycle",
    "unknown",
)
#: Polyline kinds of ``lane_type``: the three AV2 lane types, then pedestrian crossings.
LANE_TYPES: tuple[str, ...] = ("VEHICLE", "BUS", "BIKE", "CROSSING")

@dataclass(frozen=True)
class FeatureConfig:
    """What one scenario item holds.

    Attributes:
        num_history_steps: observed steps (AV2: 50); the last one is the reference frame.
        num_future_steps: predicted steps (AV2: 60); scenarios without them (AV2 test
            split) get NaN futures with ``future_valid`` False.
        max_agents: agents kept per scenario, focal first, then the nearest at the last
            observed step.
        max_lanes: polylines kept (lane centerlines and crossings), nearest first.
        lane_points: points each polyline is resampled to (uniform in arc length).
        max_lane_distance: polylines farther than this (metres) from the focal agent are dropped.
    """

    num_history_steps: int = AV2_HISTORY_STEPS
    num_future_steps: int = AV2_FUTURE_STEPS
    max_agents: int = 32
    max_lanes: int = 96
    lane_points: int = 20
    max_lane_distance: float = 120.0

    def __post_init__(self) -> None:
        for name in ("num_history_steps", "num_future_steps", "max_agents", "max_lanes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Expected `{name}` to be a positive integer but got {getattr(self, name)!r}")
        if self.num_history_steps < 2:
            raise ValueError(f"Expected `num_history_steps` >= 2 (velocity needs two steps) but got {self.num_history_steps}")
        if self.lane_points < 2:
            raise ValueError(f"Expected `lane_points` >= 2 but got {self.lane_points}")

    @property
    def digest(self) -> str:
        """Short hash of the settings; part of on-disk feature cache names."""
        return sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


def _polylines(map_json: dict[str, Any], map_path: Path) -> tuple[list[np.ndarray], list[int], list[bool]]:
    """Lane centerlines (native, from the JSON) and crossing mid-lines with their kind."""
    lines: list[np.ndarray] = []
    kinds: list[int] = []
    inter: list[bool] = []
    for lane_id, lane in map_json.get("lane_segments", {}).items():
        try:
            pts = lane.get("centerline")
            if not pts:  # older maps: mean of the two boundaries at matching arc length
                left = np.array([[p["x"], p["y"]] for p in lane["left_lane_boundary"]], dtype=float)
                right = np.array([[p["x"], p["y"]] for p in lane["right_lane_boundary"]], dtype=float)
                n = max(len(left), len(right))
                pts_xy = 0.5 * (_resample([left], n)[0] + _resample([right], n)[0])
            else:
                pts_xy = np.array([[p["x"], p["y"]] for p in pts], dtype=float)
            kind = LANE_TYPES.index(str(lane["lane_type"]))
        except (KeyError, ValueError, TypeError) as exc:
            raise SceneError(f"{map_path}: lane segment {lane_id} is malformed ({type(exc).__name__}: {exc})") from exc
        lines.append(pts_xy)
        kinds.append(kind)
        inter.append(bool(lane.get("is_intersection", False)))
    for cid, crossing in map_json.get("pedestrian_crossings", {}).items():
        try:
            e1 = np.array([[p["x"], p["y"]] for p in crossing["edge1"]], dtype=float)
            e2 = np.array([[p["x"], p["y"]] for p in crossing["edge2"]], dtype=float)
        except (KeyError, TypeError) as exc:
            raise SceneError(f"{map_path}: pedestrian crossing {cid} is malformed ({exc})") from exc
        # the crossing's walking direction: from the middle of one end to the middle of the other
        lines.append(np.stack([0.5 * (e1[0] + e2[0]), 0.5 * (e1[-1] + e2[-1])]))
        kinds.append(LANE_TYPES.index("CROSSING"))
        inter.append(False)
    return lines, kinds, inter


def _resample(lines: list[np.ndarray], num_points: int) -> np.ndarray:
    """Resample polylines of different lengths to ``num_points`` uniform in arc length, all at once."""
    n = np.array([len(p) for p in lines])
    m = int(n.max())
    padded = np.zeros((len(lines), m, 2))
    mask = np.arange(m)[None, :] < n[:, None]
    padded[mask] = np.concatenate(lines, axis=0)
    # pad with each line's last point so padded segments have length zero
    last = padded[np.arange(len(lines)), n - 1]
    padded = np.where(mask[..., None], padded, last[:, None, :])
    seg = np.linalg.norm(np.diff(padded, axis=1), axis=-1)  # [L, m-1]
    cum = np.concatenate([np.zeros((len(lines), 1)), np.cumsum(seg, axis=1)], axis=1)  # [L, m]
    total = cum[:, -1]
    target = np.linspace(0.0, 1.0, num_points)[None, :] * total[:, None]  # [L, P]
    idx = (cum[:, None, :] <= target[:, :, None]).sum(-1) - 1
    idx = np.clip(idx, 0, np.maximum(n - 2, 0)[:, None])
    rows = np.arange(len(lines))[:, None]
    c0 = cum[rows, idx]
    length = np.maximum(cum[rows, np.minimum(idx + 1, m - 1)] - c0, 1e-9)
    frac = np.clip((target - c0) / length, 0.0, 1.0)[..., None]
    p0 = padded[rows, idx]
    p1 = padded[rows, np.minimum(idx + 1, m - 1)]
    return p0 + frac * (p1 - p0)


def extract_features(scenario_dir: str | Path, config: FeatureConfig | None = None) -> dict[str, Any]:
    """One scenario's item (numpy arrays and strings); raises :class:`SceneError` with the file.

    Returns a dict with ``scenario_id``, ``track_id``, ``agent_class`` (index into
    AGENT_CLASSES, -1 for other AV2 types), ``history`` ``[H, 2]`` and ``future``
    ``[T, 2]`` (global), ``future_valid`` ``[T]``, ``origin`` ``[2]``, ``rotation``
    ``[2, 2]``, ``agent_positions`` ``[A, H, 2]`` (local, 0 where invalid),
    ``agent_valid`` ``[A, H]``, ``agent_type`` ``[A]`` (index into AV2_OBJECT_TYPES),
    ``lane_points`` ``[L, P, 2]`` (local), ``lane_type`` ``[L]``, ``lane_intersection`` ``[L]``.
    """
    config = config or FeatureConfig()
    parquet, map_path = find_scenario_files(scenario_dir)
    table = read_scenario_table(parquet)
    map_json = read_map_file(map_path).json

    h, t_future = config.num_history_steps, config.num_future_steps
    steps = h + t_future
    # agents indexed in order of first appearance in the file (the order of the tensors)
    codes = table.appearance_rank[table.row_track]
    uniques = table.tracks[np.argsort(table.appearance_rank)]
    ts = table.timestep
    keep = (ts >= 0) & (ts < steps)
    pos = np.full((len(uniques), steps, 2), np.nan)
    heading = np.full((len(uniques), steps), np.nan)
    pos[codes[keep], ts[keep]] = table.position[keep]
    heading[codes[keep], ts[keep]] = table.heading[keep]
    valid = ~np.isnan(pos[..., 0])

    focal_id = table.focal_track_id
    matches = np.flatnonzero(uniques == focal_id)
    if len(matches) == 0:
        raise SceneError(f"{parquet}: focal track {focal_id!r} has no rows; the file is corrupt")
    f = int(matches[0])
    if not valid[f, h - 1]:
        raise SceneError(
            f"{parquet}: focal track {focal_id!r} is not observed at step {h - 1}; "
            f"check `num_history_steps` ({h}) against the data"
        )
    origin = pos[f, h - 1].copy()
    theta = float(heading[f, h - 1])
    c, s = np.cos(theta), np.sin(theta)
    rotation = np.array([[c, -s], [s, c]])

    # agents: focal first, then the nearest (at their last observed history step)
    hist_valid = valid[:, :h]
    last_idx = np.where(hist_valid.any(1), h - 1 - np.argmax(hist_valid[:, ::-1], axis=1), 0)
    last_pos = pos[np.arange(len(uniques)), last_idx]
    dist = np.linalg.norm(last_pos - origin, axis=-1)
    dist[~hist_valid.any(1)] = np.inf
    dist[f] = -1.0
    order = np.argsort(dist, kind="stable")
    order = order[np.isfinite(dist[order])][: config.max_agents]
    agent_xy = to_local(np.nan_to_num(pos[order, :h]), origin, rotation)
    agent_valid = hist_valid[order]
    agent_xy[~agent_valid] = 0.0
    first_type = np.empty(len(uniques), dtype=object)  # a track's type: that of its first row
    first_type[table.appearance_rank] = table.object_type[table.track_start]
    type_names = first_type.astype(str)[order]
    type_index = {name: i for i, name in enumerate(AV2_OBJECT_TYPES)}
    agent_type = np.array([type_index.get(t, type_index["unknown"]) for t in type_names], dtype=np.int64)
    focal_type = str(type_names[0])
    focal_class = AV2_OBJECT_TYPE_TO_CLASS.get(focal_type)
    if focal_class is None:
        logger.warning("%s: focal agent type %r is not one of the agent classes; agent_class=-1", parquet, focal_type)

    # map polylines, nearest first
    lines, kinds, inter = _polylines(map_json, map_path)
    p = config.lane_points
    if lines:
        res = to_local(_resample(lines, p), origin, rotation)  # [L, P, 2]
        near = np.linalg.norm(res, axis=-1).min(axis=1)
        order_l = np.argsort(near, kind="stable")
        order_l = order_l[near[order_l] <= config.max_lane_distance][: config.max_lanes]
        lane_points = res[order_l]
        lane_type = np.asarray(kinds, dtype=np.int64)[order_l]
        lane_inter = np.asarray(inter, dtype=bool)[order_l]
    else:
        lane_points = np.zeros((0, p, 2))
        lane_type = np.zeros(0, dtype=np.int64)
        lane_inter = np.zeros(0, dtype=bool)

    future = pos[f, h:]
    return {
        "scenario_id": table.scenario_id,
        "track_id": focal_id,
        "agent_class": class_index(focal_class) if focal_class is not None else -1,
        "history": pos[f, :h].astype(np.float32),
        "future": future.astype(np.float64),  # global: float64 (city coordinates)
        "future_valid": valid[f, h:],
        "origin": origin.astype(np.float64),
        "rotation": rotation.astype(np.float32),
        "agent_positions": agent_xy.astype(np.float32),
        "agent_valid": agent_valid,
        "agent_type": agent_type,
        "lane_points": lane_points.astype(np.float32),
        "lane_type": lane_type,
        "lane_intersection": lane_inter,
    }
