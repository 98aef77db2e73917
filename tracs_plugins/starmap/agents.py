"""Other agents as moving features: their positions at each future step, with uncertainty.

By default each agent is extrapolated at constant velocity from its last observed state
(the AV2 velocity of that state); its position std grows linearly with the horizon. When
a backbone's :class:`~tracs_plugins.contracts.OtherAgentsForecast` is given, its
positions replace the extrapolation (same std model, counted from the last history step).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from itertools import chain
from operator import attrgetter
from typing import Any

import numpy as np

from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS

from .config import StarMapConfig
from .errors import StarMapError

__all__ = ["AgentStates", "AgentSet", "agent_states_from_scene", "agent_states_from_forecast"]

log = logging.getLogger(__name__)

_TIMESTEP = attrgetter("timestep")
_OBJECT_TYPE, _STATES = attrgetter("object_type"), attrgetter("object_states")
_CLASS_INDEX = {c: i for i, c in enumerate(AGENT_CLASSES)}


@dataclass
class AgentSet:
    """Agents of one class at T future steps (arrays over agents A and steps T).

    Attributes:
        positions: ``[A, T, 2]`` mean positions (finite where ``valid``).
        velocities: ``[A, T, 2]`` m/s, the direction of an agent's path (``follows``).
        valid: ``[A, T]`` bool.
        std: ``[A, T]`` position std per axis (m).
        radius: footprint disc radius (m).
    """

    positions: np.ndarray
    velocities: np.ndarray
    valid: np.ndarray
    std: np.ndarray
    radius: float

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])


@dataclass
class AgentStates:
    """Per-class last observed states, or per-class forecast positions, of other agents."""

    last_position: Mapping[str, np.ndarray]  # class -> [A, 2]
    last_velocity: Mapping[str, np.ndarray]  # class -> [A, 2]
    # class -> [A] steps from the last observation to the last history step
    lag_steps: Mapping[str, np.ndarray]
    forecast: dict[str, np.ndarray] | None = None  # class -> [A, T, 2] when given by a backbone

    def has(self, cls: str) -> bool:
        """Some agent of class ``cls`` may be present (False: none at all)."""
        if self.forecast is not None:
            pos = self.forecast.get(cls)
        else:
            pos = self.last_position.get(cls)
        return pos is not None and len(pos) > 0

    def at_steps(self, cls: str, num_steps: int, config: StarMapConfig) -> AgentSet:
        """The agents of class ``cls`` at future steps ``1..num_steps`` after the history."""
        radius = float(config.agent_radius[cls])
        horizon = (np.arange(1, num_steps + 1) * config.dt)[None, :]  # [1, T] seconds
        if self.forecast is not None:
            pos = self.forecast.get(cls, np.zeros((0, num_steps, 2)))
            if pos.shape[1] != num_steps:
                raise StarMapError(
                    f"OtherAgentsForecast has {pos.shape[1]} steps but the trajectories have {num_steps}; "
                    "give other-agent predictions over the same horizon"
                )
            valid = np.all(np.isfinite(pos), axis=-1)
            vel = np.gradient(pos, config.dt, axis=1) if num_steps > 1 else np.zeros_like(pos)
            vel = np.nan_to_num(vel)
            std = np.broadcast_to(config.agent_std + config.agent_std_growth * horizon, valid.shape).copy()
            return AgentSet(np.nan_to_num(pos), vel, valid, std, radius)
        p0 = self.last_position.get(cls)
        if p0 is None or not len(p0):  # no agent of the class
            empty = np.zeros((0, num_steps))
            return AgentSet(
                np.zeros((0, num_steps, 2)), np.zeros((0, num_steps, 2)), empty.astype(bool), empty, radius
            )
        v0 = self.last_velocity.get(cls, np.zeros((0, 2)))
        lag = self.lag_steps.get(cls, np.zeros(0))[:, None] * config.dt  # [A, 1]
        h = horizon + lag  # [A, T]
        pos = p0[:, None, :] + v0[:, None, :] * h[..., None]
        vel = v0[:, None, :].repeat(num_steps, axis=1)
        valid = np.empty(pos.shape[:2], dtype=bool)
        valid.fill(True)
        std = config.agent_std + config.agent_std_growth * h
        return AgentSet(pos, vel, valid, std, radius)


def agent_states_from_scene(scene: Any, config: StarMapConfig) -> AgentStates:
    """Last observed state of every non-focal agent of a known class, from the history only.

    Each class is read on first use (``AgentStates.at_steps``, or its mappings): one pass over
    the class's states' timesteps (``np.fromiter``), then only the chosen last states'
    positions and velocities; a rule set that never asks about pedestrians never reads them.
    """
    reader = _SceneAgents(scene, config)
    return AgentStates(_ClassField(reader, 0), _ClassField(reader, 1), _ClassField(reader, 2))


class _SceneAgents:
    """The tracks of a scene by agent class; each class's last observed states read on first use."""

    def __init__(self, scene: Any, config: StarMapConfig) -> None:
        self._h_last = scene.num_history_steps - 1
        self._focal_id = scene.scenario.focal_track_id
        self._max_age = config.agent_max_staleness_steps
        tracks = scene.scenario.tracks
        types = list(map(_OBJECT_TYPE, tracks))
        class_of = {t: AV2_OBJECT_TYPE_TO_CLASS.get(t.value) for t in set(types)}  # one look-up per type
        self._tracks: dict[str, list[Any]] = {c: [] for c in AGENT_CLASSES}
        for track, t in zip(tracks, types, strict=True):
            c = class_of[t]
            if c is not None:
                self._tracks[c].append(track)
        self._read: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def get(self, cls: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(last position ``[A, 2]``, velocity ``[A, 2]``, steps since observed ``[A]``) of class ``cls``."""
        out = self._read.get(cls)
        if out is None:
            focal = self._focal_id
            tracks = [st for tr in self._tracks[cls] if tr.track_id != focal and (st := _STATES(tr))]
            rows = _last_states(tracks, self._h_last, self._max_age)
            out = self._read[cls] = (rows[:, 0:2], rows[:, 2:4], rows[:, 4])
        return out


class _ClassField(Mapping):
    """Class -> one of :meth:`_SceneAgents.get`'s arrays (the ``AgentStates`` mappings of a scene)."""

    def __init__(self, reader: _SceneAgents, field: int) -> None:
        self._reader = reader
        self._field = field

    def __getitem__(self, cls: str) -> np.ndarray:
        if cls not in _CLASS_INDEX:
            raise KeyError(cls)
        return self._reader.get(cls)[self._field]

    def __iter__(self) -> Iterator[str]:
        return iter(AGENT_CLASSES)

    def __len__(self) -> int:
        return len(AGENT_CLASSES)


def _last_states(tracks: list[list[Any]], h_last: int, max_age: int) -> np.ndarray:
    """``[A, 5]`` (x, y, vx, vy, age in steps) of each track's last state at or before step ``h_last``
    (the first such if several), for the tracks with one no older than ``max_age`` steps and finite."""
    if not tracks:
        return np.zeros((0, 5))
    lens = np.fromiter(map(len, tracks), dtype=np.intp, count=len(tracks))
    starts = lens.cumsum()
    steps = _timesteps(tracks, int(starts[-1]))  # (float64)
    starts -= lens
    key = np.where(steps <= h_last, steps, -np.inf)  # unobserved (future) states never count
    best = np.maximum.reduceat(key, starts)  # [tracks] last observed step (-inf: none)
    track_of = np.arange(len(tracks)).repeat(lens)
    hit = (key == best[track_of]).nonzero()[0]  # states at their track's last observed step
    owner = track_of[hit]
    new = np.empty(len(hit), dtype=bool)
    new[:1] = True
    np.not_equal(owner[1:], owner[:-1], out=new[1:])
    first = hit[new]  # the first one of each track, as max() picks
    first = first[best[track_of[first]] > -np.inf]  # tracks seen only in the future: never read
    if not len(first):
        return np.zeros((0, 5))
    rows = np.empty((len(first), 5))
    track, at = track_of[first], first - starts[track_of[first]]
    rows[:, :4] = [
        (*s.position[:2], *s.velocity[:2])
        for s in map(list.__getitem__, map(tracks.__getitem__, track.tolist()), at.tolist())
    ]
    rows[:, 4] = h_last - steps[first]
    keep = np.logical_and.reduce(np.isfinite(rows), axis=1) & (rows[:, 4] <= max_age)
    return rows if np.logical_and.reduce(keep) else rows[keep]


def _timesteps(tracks: list[list[Any]], count: int) -> np.ndarray:
    """``[S]`` float ``int(state.timestep)`` of the tracks' av2 ``ObjectState`` objects, back to back, in one pass."""
    try:
        steps = map(_TIMESTEP, chain.from_iterable(tracks))
        return np.fromiter(steps, dtype=np.int64, count=count).astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        return np.asarray([int(s.timestep) for s in chain.from_iterable(tracks)], dtype=np.float64)


def agent_states_from_forecast(other_agents: Any, batch_index: int = 0) -> AgentStates:
    """Per-class forecast positions from an ``OtherAgentsForecast`` (one scene of the batch)."""

    def _np(x: Any) -> np.ndarray:
        return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)

    positions = _np(other_agents.positions)
    valid = _np(other_agents.valid).astype(bool)
    classes = _np(other_agents.agent_class)
    if positions.ndim != 4 or positions.shape[-1] != 2:
        raise ValueError(
            f"Expected OtherAgentsForecast.positions of shape [B, A, T, 2] but got {positions.shape}"
        )
    pos_b, valid_b, cls_b = (
        positions[batch_index].astype(np.float64),
        valid[batch_index],
        classes[batch_index],
    )
    forecast = {}
    for i, cls in enumerate(AGENT_CLASSES):
        forecast[cls] = pos_b[valid_b & (cls_b == i)]
    empty = {c: np.zeros((0, 2)) for c in AGENT_CLASSES}
    return AgentStates(empty, empty, {c: np.zeros(0) for c in AGENT_CLASSES}, forecast)
