"""Observation frames of a stream, and the from-scratch scene of a history window.

A :class:`Frame` is what a running system has at one timestamp: every observed agent's
state and the backbone's K candidates for the focal agent made at that moment.
:func:`window_scene` turns the frames of one history window into an ordinary
:class:`~tracs_plugins.scene.Scene` (av2 objects, the map of a base scene), which is what
a caller without :class:`~tracs_plugins.stream.ComplianceStream` would hand to
:class:`~tracs_plugins.scorer.TraCSScorer` on every frame (:func:`score_from_scratch`).
:func:`frames_from_scene` replays a recorded scenario as frames.

Track order: agents are ordered by track id (string order) in both the window scene and
the stream, so the result does not depend on the order agents are listed in a frame.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from tracs_plugins.constants import AV2_DT, AV2_FUTURE_STEPS, AV2_HISTORY_STEPS
from tracs_plugins.contracts import Forecast, class_index
from tracs_plugins.errors import TracsError
from tracs_plugins.scene import Scene
from tracs_plugins.vocabulary import AV2_OBJECT_TYPE_TO_CLASS

__all__ = [
    "Frame",
    "StreamError",
    "fan_candidates",
    "recorded_candidates",
    "frames_from_scene",
    "window_frames",
    "window_scene",
    "score_from_scratch",
    "frame_forecast",
]


class StreamError(TracsError, ValueError):
    """A frame that does not fit the stream (order, shapes, missing focal agent)."""


def _array(x: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    a = np.array(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise StreamError(f"Expected `{name}` of shape {want} but got {tuple(a.shape)}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Frame:
    """One observation frame and the backbone's candidates made at it.

    Attributes:
        timestep: index of the frame on the stream's time axis (steps of ``dt``); strictly
            increasing along a stream, gaps allowed.
        track_ids: ``A`` track ids (unique within the frame); the focal agent is one of them.
        object_types: ``A`` AV2 object types (``"vehicle"``, ``"pedestrian"``, ``"static"``, ...).
        positions: ``[A, 2]`` global frame, metres.
        velocities: ``[A, 2]`` m/s.
        trajectories: ``[K, T, 2]`` the focal agent's candidates (global frame).
        probabilities: ``[K]`` the backbone's mode probabilities.
        headings: ``[A]`` radians (only carried into :func:`window_scene`; no atom reads it).
    """

    timestep: int
    track_ids: tuple[str, ...]
    object_types: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    trajectories: np.ndarray
    probabilities: np.ndarray
    headings: np.ndarray | None = None

    def __post_init__(self) -> None:
        ids = tuple(str(t) for t in self.track_ids)
        types = tuple(str(t) for t in self.object_types)
        n = len(ids)
        if len(set(ids)) != n:
            raise StreamError(f"frame {self.timestep}: track ids must be unique within a frame")
        if len(types) != n:
            raise StreamError(f"frame {self.timestep}: {n} track ids but {len(types)} object types")
        object.__setattr__(self, "timestep", int(self.timestep))
        object.__setattr__(self, "track_ids", ids)
        object.__setattr__(self, "object_types", types)
        object.__setattr__(self, "positions", _array(self.positions, "positions", (n, 2)))
        object.__setattr__(self, "velocities", _array(self.velocities, "velocities", (n, 2)))
        traj = _array(self.trajectories, "trajectories", (None, None, 2))
        object.__setattr__(self, "trajectories", traj)
        object.__setattr__(self, "probabilities", _array(self.probabilities, "probabilities", (traj.shape[0],)))
        headings = np.zeros(n) if self.headings is None else self.headings
        object.__setattr__(self, "headings", _array(headings, "headings", (n,)))
        if not np.isfinite(traj).all():
            raise StreamError(f"frame {self.timestep}: trajectories contain NaN or inf")

    def with_candidates(self, trajectories: Any, probabilities: Any) -> Frame:
        """The same observations with other candidates."""
        return Frame(self.timestep, self.track_ids, self.object_types, self.positions, self.velocities,
                     trajectories, probabilities, self.headings)


def window_frames(frames: Sequence[Frame], history_steps: int) -> list[Frame]:
    """The frames of the history window ending at the last frame (timesteps ``t - H + 1 .. t``)."""
    if not frames:
        raise StreamError("Expected at least one frame but got none")
    start = frames[-1].timestep - int(history_steps) + 1
    return [f for f in frames if f.timestep >= start]


def window_scene(frames: Sequence[Frame], base: Scene, focal_track_id: str, history_steps: int,
                 dt: float = AV2_DT) -> Scene:
    """A :class:`Scene` of one history window (``history_steps`` observed steps ending at the last frame).

    Its map is ``base``'s (same objects, same digest); its tracks are the window's
    observations, ordered by track id, each with the object type of its latest frame.
    Step ``s`` of the scene is timestep ``t - history_steps + 1 + s``; steps without a frame
    are unobserved.
    """
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        ObjectType,
        Track,
        TrackCategory,
    )

    frames = window_frames(frames, history_steps)
    start = frames[-1].timestep - int(history_steps) + 1
    states: dict[str, list[Any]] = {}
    types: dict[str, str] = {}
    for f in frames:
        step = f.timestep - start
        for i, tid in enumerate(f.track_ids):
            states.setdefault(tid, []).append(
                ObjectState(True, step, (float(f.positions[i, 0]), float(f.positions[i, 1])),
                            float(f.headings[i]), (float(f.velocities[i, 0]), float(f.velocities[i, 1])))
            )
            types[tid] = f.object_types[i]
    if focal_track_id not in states:
        raise StreamError(f"the focal track {focal_track_id!r} has no observation in the window ending at "
                          f"timestep {frames[-1].timestep}")
    tracks = []
    for tid in sorted(states):
        try:
            otype = ObjectType(types[tid])
        except ValueError:
            raise StreamError(f"track {tid!r}: unknown AV2 object type {types[tid]!r}") from None
        category = TrackCategory.FOCAL_TRACK if tid == focal_track_id else TrackCategory.TRACK_FRAGMENT
        tracks.append(Track(tid, states[tid], otype, category))
    src = base.scenario
    scenario = ArgoverseScenario(
        scenario_id=str(src.scenario_id),
        timestamps_ns=(np.arange(int(history_steps)) * int(round(dt * 1e9))).astype(np.int64),
        tracks=tracks,
        focal_track_id=focal_track_id,
        city_name=getattr(src, "city_name", ""),
        map_id=getattr(src, "map_id", None),
        slice_id=getattr(src, "slice_id", ""),
    )
    scene = Scene(scenario, base.static_map, base.map_json, base.directory, int(history_steps))
    scene.set_map_digest(base.map_digest)
    return scene


def frame_forecast(frame: Frame, scenario_id: str, focal_track_id: str, focal_class: str | None) -> Forecast:
    """The frame's candidates as a one-row :class:`Forecast` (float64)."""
    traj = torch.from_numpy(np.array(frame.trajectories))[None]
    prob = torch.from_numpy(np.array(frame.probabilities))[None]
    cls = -1 if focal_class is None else class_index(focal_class)
    return Forecast([scenario_id], [focal_track_id], torch.tensor([cls]), traj, prob,
                    torch.zeros(1, 1), torch.zeros(1, 1))


def score_from_scratch(rules: Any, frames: Sequence[Frame], base: Scene, focal_track_id: str,
                       history_steps: int, starmap: Any = None, eps: float | None = None, w: Any = None) -> Any:
    """What a caller does without a stream: a new ``TraCSScorer``, the window's scene, ``score``.

    Returns the scorer's :class:`~tracs_plugins.scorer.Scores` (batch of one).
    """
    from tracs_plugins.scorer import TraCSScorer
    from tracs_plugins.scoring import DEFAULT_EPS

    dt = getattr(starmap, "dt", AV2_DT) if starmap is not None and not isinstance(starmap, dict) else AV2_DT
    scene = window_scene(frames, base, focal_track_id, history_steps, dt=dt)
    scorer = TraCSScorer(rules, starmap, DEFAULT_EPS if eps is None else eps)
    forecast = frame_forecast(frames[-1], scene.scenario_id, focal_track_id, scene.focal_class)
    return scorer.score([scene], forecast, w=w)


def fan_candidates(history: np.ndarray, num_modes: int = 6, horizon: int = AV2_FUTURE_STEPS,
                   dt: float = AV2_DT) -> tuple[np.ndarray, np.ndarray]:
    """A stand-in backbone: K constant-turn-rate candidates from the last observed motion.

    Mode k keeps a speed factor and a yaw rate from a fixed fan (straight and at the
    observed speed first); probabilities fall off with the distance from that mode. Used by
    ``tracs stream replay`` and the benchmark where no backbone is at hand.

    Returns:
        ``[K, T, 2]`` trajectories and ``[K]`` probabilities.
    """
    hist = np.asarray(history, dtype=np.float64)
    finite = hist[np.isfinite(hist).all(axis=1)]
    if not len(finite):
        raise StreamError("Expected at least one finite focal position to extrapolate candidates from")
    p0 = finite[-1]
    v = (finite[-1] - finite[-2]) / dt if len(finite) >= 2 else np.zeros(2)
    speed = float(np.hypot(*v))
    heading = float(np.arctan2(v[1], v[0])) if speed > 1e-3 else 0.0
    fan = [(1.0, 0.0), (1.2, 0.0), (0.8, 0.0), (1.0, 0.15), (1.0, -0.15), (0.5, 0.0), (1.4, 0.0), (1.0, 0.3),
           (1.0, -0.3)]
    fan += [(1.0 + 0.1 * i, 0.0) for i in range(max(0, int(num_modes) - len(fan)))]
    factor, yaw = (np.array(c, dtype=np.float64) for c in zip(*fan[: int(num_modes)], strict=True))
    t = np.arange(1, int(horizon) + 1) * dt
    ang = heading + yaw[:, None] * t[None, :]
    step = (max(speed, 0.5) * factor)[:, None] * dt
    traj = p0 + np.cumsum(np.stack([np.cos(ang), np.sin(ang)], axis=-1) * step[..., None], axis=1)
    logits = -np.abs(factor - 1.0) * 4 - np.abs(yaw) * 6
    prob = np.exp(logits - logits.max())
    return traj, prob / prob.sum()


#: ``(timestep, focal history window [H, 2]) -> (trajectories [K, T, 2], probabilities [K])``.
CandidateFn = Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]]


def recorded_candidates(scene: Scene, num_modes: int = 6, horizon: int = AV2_FUTURE_STEPS,
                        dt: float = AV2_DT) -> CandidateFn:
    """A stand-in for a good backbone: the focal agent's recorded path after each frame, spread into K modes.

    Mode 0 is the recorded path (continued at constant velocity where the recording
    ends); the others scale its progress (0.9, 1.1, ...) and shift it sideways by up to
    ±1 m at the horizon. Falls back to :func:`fan_candidates` where the recording has no
    future positions (AV2 test split).
    """
    positions = scene.focal_positions
    k = int(num_modes)
    scale = np.array([1.0] + [1.0 + 0.1 * ((i + 1) // 2) * (1 if i % 2 else -1) for i in range(1, k)])[:k]
    side = np.array([0.0] + [(1.0 if i % 2 else -1.0) * (0.5 + 0.5 * (i % 3 == 0)) for i in range(1, k)])[:k]
    logits = -np.abs(scale - 1.0) * 8 - np.abs(side)
    prob = np.exp(logits - logits.max())
    prob = prob / prob.sum()
    tau = np.arange(1, int(horizon) + 1) / int(horizon)

    def make(t: int, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        future = positions[t + 1: t + 1 + int(horizon)]
        known = future[np.isfinite(future).all(axis=1)] if len(future) else future
        here = positions[t]
        if len(known) < 2 or not np.isfinite(here).all():
            return fan_candidates(history, k, horizon, dt)
        path = np.concatenate([here[None], known])
        if len(known) < int(horizon):  # continue at the last recorded velocity
            v = path[-1] - path[-2]
            extra = path[-1] + v * np.arange(1, int(horizon) - len(known) + 1)[:, None]
            path = np.concatenate([path, extra])
        step = path[1:] - path[:-1]  # [T, 2]
        normal = np.stack([-step[:, 1], step[:, 0]], axis=-1)
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
        traj = here + np.cumsum(step[None] * scale[:, None, None], axis=1)
        traj = traj + side[:, None, None] * tau[None, :, None] * normal[None]
        return traj, prob

    return make


def frames_from_scene(scene: Scene, candidates: CandidateFn | None = None, history_steps: int = AV2_HISTORY_STEPS,
                      steps: Sequence[int] | None = None) -> Iterator[Frame]:
    """Replay a recorded scene as frames: every track's state at each timestep the focal agent is seen.

    Args:
        scene: a loaded scene (its whole recording, history and future, is replayed).
        candidates: ``(timestep, history [H, 2]) -> (trajectories [K, T, 2], probabilities [K])``
            for the focal agent at each frame, given the last ``history_steps`` focal
            positions (default: :func:`recorded_candidates` of the scene).
        history_steps: the window handed to ``candidates``.
        steps: only these timesteps (default: all).
    """
    make = candidates or recorded_candidates(scene)
    per_step: dict[int, list[tuple[str, str, Any]]] = {}
    for track in scene.scenario.tracks:
        otype = str(track.object_type.value)
        for st in track.object_states:
            per_step.setdefault(int(st.timestep), []).append((str(track.track_id), otype, st))
    focal = str(scene.scenario.focal_track_id)
    positions = scene.focal_positions
    wanted = sorted(per_step) if steps is None else [int(s) for s in steps]
    for t in wanted:
        rows = per_step.get(t, [])
        if not any(tid == focal for tid, _, _ in rows):
            continue
        window = positions[max(0, t - int(history_steps) + 1): t + 1]
        traj, prob = make(t, window)
        yield Frame(
            t,
            tuple(r[0] for r in rows),
            tuple(r[1] for r in rows),
            np.array([r[2].position[:2] for r in rows], dtype=np.float64).reshape(-1, 2),
            np.array([r[2].velocity[:2] for r in rows], dtype=np.float64).reshape(-1, 2),
            traj,
            prob,
            np.array([r[2].heading for r in rows], dtype=np.float64),
        )


def focal_class_of(frame: Frame, focal_track_id: str) -> str | None:
    """The focal agent's class in ``frame`` (None for AV2 types outside the five classes)."""
    try:
        i = frame.track_ids.index(focal_track_id)
    except ValueError:
        raise StreamError(f"frame {frame.timestep}: the focal track {focal_track_id!r} is not in the frame") from None
    return AV2_OBJECT_TYPE_TO_CLASS.get(frame.object_types[i])
