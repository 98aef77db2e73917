"""Tiny synthetic AV2-format scenarios for the Lightning tests (av2 serializer + AV2 map JSON).

Each scenario: a curved two-lane road (constant curvature), the focal agent driving
along the right lane with constant tangential acceleration, and a few neighbours on the
other lane. Curvature varies per scenario, so a learned model that reads the lane can
beat constant velocity, which cannot turn.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

NUM_STEPS = 110
HISTORY = 50
FOCAL_CLASSES = ("vehicle", "bus", "cyclist", "motorcyclist", "pedestrian")


def _arc(start: np.ndarray, heading: float, curvature: float, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and headings at arc lengths ``s`` along a constant-curvature path."""
    if abs(curvature) < 1e-6:
        xy = start + s[:, None] * np.array([np.cos(heading), np.sin(heading)])
        return xy, np.full_like(s, heading)
    theta = heading + curvature * s
    x = start[0] + (np.sin(theta) - np.sin(heading)) / curvature
    y = start[1] - (np.cos(theta) - np.cos(heading)) / curvature
    return np.stack([x, y], axis=-1), theta


def _pts(xy: np.ndarray) -> list[dict[str, float]]:
    return [{"x": float(x), "y": float(y), "z": 0.0} for x, y in xy]


def _map_json(start: np.ndarray, heading: float, curvature: float, length: float) -> dict:
    s = np.linspace(-20.0, length, 40)
    lanes = {}
    normal_sign = {"right": 0.0, "left": 3.5}
    ids = {"right": 1001, "left": 1002}
    for side, offset in normal_sign.items():
        centre, theta = _arc(start, heading, curvature, s)
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
        c = centre + offset * normal
        lanes[str(ids[side])] = {
            "id": ids[side],
            "centerline": _pts(c),
            "is_intersection": False,
            "lane_type": "VEHICLE",
            "left_lane_boundary": _pts(c + 1.75 * normal),
            "right_lane_boundary": _pts(c - 1.75 * normal),
            "left_lane_mark_type": "DASHED_WHITE" if side == "right" else "SOLID_YELLOW",
            "right_lane_mark_type": "SOLID_WHITE" if side == "right" else "DASHED_WHITE",
            "left_neighbor_id": ids["left"] if side == "right" else None,
            "right_neighbor_id": ids["right"] if side == "left" else None,
            "predecessors": [],
            "successors": [],
        }
    centre, theta = _arc(start, heading, curvature, s)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    boundary = np.concatenate([centre - 2.0 * normal, (centre + 5.5 * normal)[::-1]])
    e = _arc(start, heading, curvature, np.array([30.0, 33.0]))[0]
    n0 = normal[0]
    crossing = {"id": 3001, "edge1": _pts(np.stack([e[0] - 2.5 * n0, e[0] + 6 * n0])),
                "edge2": _pts(np.stack([e[1] - 2.5 * n0, e[1] + 6 * n0]))}
    return {
        "drivable_areas": {"2001": {"id": 2001, "area_boundary": _pts(boundary)}},
        "lane_segments": lanes,
        "pedestrian_crossings": {"3001": crossing},
    }


def write_scenario(split_dir: Path, index: int, rng: np.random.Generator, with_future: bool = True,
                   focal_class: str | None = None) -> Path:
    """Write one synthetic scenario folder; returns it."""
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        ObjectType,
        Track,
        TrackCategory,
    )
    from av2.datasets.motion_forecasting.scenario_serialization import serialize_argoverse_scenario_parquet

    scenario_id = f"synthetic-{index:05d}"
    start = rng.uniform(-500, 500, size=2)
    heading = float(rng.uniform(-np.pi, np.pi))
    curvature = float(rng.uniform(-0.03, 0.03))
    speed = float(rng.uniform(4.0, 14.0))
    accel = float(rng.uniform(-0.6, 0.6))
    dt = 0.1
    t = np.arange(NUM_STEPS) * dt
    s = np.maximum(speed * t + 0.5 * accel * t**2, 0.0) + rng.normal(0, 0.01, NUM_STEPS).cumsum() * 0.1
    focal_xy, focal_theta = _arc(start, heading, curvature, s)
    tracks = []
    cls = focal_class or FOCAL_CLASSES[index % len(FOCAL_CLASSES)]
    num_steps = NUM_STEPS if with_future else HISTORY

    def track(track_id: str, xy: np.ndarray, theta: np.ndarray, otype: str, category: TrackCategory) -> Track:
        vel = np.gradient(xy, dt, axis=0)
        states = [ObjectState(observed=i < HISTORY, timestep=i, position=(float(xy[i, 0]), float(xy[i, 1])),
                              heading=float(theta[i]), velocity=(float(vel[i, 0]), float(vel[i, 1])))
                  for i in range(num_steps)]
        return Track(track_id, states, ObjectType(otype), category)

    tracks.append(track("focal", focal_xy, focal_theta, cls, TrackCategory.FOCAL_TRACK))
    for j in range(int(rng.integers(1, 5))):
        s0 = float(rng.uniform(-15, 40))
        sj = s0 + float(rng.uniform(3, 12)) * t
        xy, theta = _arc(start, heading, curvature, sj)
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
        tracks.append(track(f"n{j}", xy + 3.5 * normal, theta, "vehicle", TrackCategory.SCORED_TRACK))
    scenario = ArgoverseScenario(
        scenario_id=scenario_id,
        timestamps_ns=(np.arange(num_steps) * 100_000_000).astype(np.int64),
        tracks=tracks,
        focal_track_id="focal",
        city_name="synthetic",
        map_id=index,
        slice_id="synthetic",
    )
    folder = split_dir / scenario_id
    folder.mkdir(parents=True, exist_ok=True)
    serialize_argoverse_scenario_parquet(folder / f"scenario_{scenario_id}.parquet", scenario)
    length = float(s[-1]) + 30.0
    (folder / f"log_map_archive_{scenario_id}.json").write_text(
        json.dumps(_map_json(start, heading, curvature, length)), encoding="utf-8"
    )
    return folder


def write_dataset(root: Path, sizes: dict[str, int], seed: int = 0) -> Path:
    """``<root>/<split>/<id>/`` for each split in ``sizes``; ids are unique across splits."""
    rng = np.random.default_rng(seed)
    index = 0
    for split, n in sizes.items():
        for _ in range(n):
            write_scenario(root / split, index, rng)
            index += 1
    return root
