"""Other agents as moving features: their positions at each future step, with uncertainty.

By default each agent is extrapolated at constant velocity from its last observed state
(the AV2 velocity of that state); its position std grows linearly with the horizon. When
a backbone's :class:`~tracs_plugins.contracts.OtherAgentsForecast` is given, its
positions replace the extrapolation (same std model, counted from the last history step).
"""

from __future__ import annotations

import logging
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
_OBJECT_TYPE, _TRACK_ID, _STATES = (
    attrgetter("object_type"),
    attrgetter("track_id"),
    attrgetter("object_states"),
)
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

    last_position: dict[str, np.ndarray]  # class -> [A, 2]
    last_velocity: dict[str, np.ndarray]  # class -> [A, 2]
    lag_steps: dict[str, np.ndarray]  # class -> [A] steps from the last observation to the last history step
    forecast: dict[str, np.ndarray] | None = None  # class -> [A, T, 2] when given by a backbone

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
        valid = np.ones(pos.shape[:2], dtype=bool)
        std = config.agent_std + config.agent_std_growth * h
        return AgentSet(pos, vel, valid, std, radius)


def agent_states_from_scene(scene: Any, config: StarMapConfig) -> AgentStates:
    """Last observed state of every non-focal agent of a known class, from the history only.

    One pass over the states' timesteps (``np.fromiter``); only the chosen last states'
    positions and velocities are read.
    """
    h_last = scene.num_history_steps - 1
    focal_id = scene.scenario.focal_track_id
    all_tracks = scene.scenario.tracks
    types = list(map(_OBJECT_TYPE, all_tracks))
    class_of = {t: AV2_OBJECT_TYPE_TO_CLASS.get(t.value) for t in set(types)}  # one look-up per type
    ids = list(map(_TRACK_ID, all_tracks))
    states_of = list(map(_STATES, all_tracks))
    pick = [
        i
        for i, (t, tid, st) in enumerate(zip(types, ids, states_of, strict=True))
        if class_of[t] is not None and tid != focal_id and st
    ]
    tracks = [states_of[i] for i in pick]
    classes = [class_of[types[i]] for i in pick]
    rows = np.zeros((0, 5))
    cls_of = np.zeros(0, dtype=np.intp)
    if tracks:
        lens = np.fromiter(map(len, tracks), dtype=np.intp, count=len(tracks))
        states = list(chain.from_iterable(tracks))
        steps = _timesteps(states)
        key = np.where(steps <= h_last, steps, -np.inf)  # unobserved (future) states never count
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
        best = np.maximum.reduceat(key, starts)  # [tracks] last observed step (-inf: none)
        track_of = np.repeat(np.arange(len(tracks)), lens)
        hit = np.flatnonzero(key == best[track_of])  # states at their track's last observed step
        first = hit[np.r_[True, track_of[hit[1:]] != track_of[hit[:-1]]]]  # the first one, as max() picks
        first = first[best[track_of[first]] > -np.inf]  # tracks seen only in the future: never read
        chosen = [states[i] for i in first]
        rows = np.array([(*s.position[:2], *s.velocity[:2]) for s in chosen], dtype=np.float64).reshape(-1, 4)
        age = h_last - steps[first]
        keep = (age <= config.agent_max_staleness_steps) & np.all(np.isfinite(rows), axis=1)
        rows = np.concatenate([rows, age[:, None]], axis=1)[keep]
        cls_of = np.asarray([_CLASS_INDEX[classes[t]] for t in track_of[first]], dtype=np.intp)[keep]
    pos, vel, lag = {}, {}, {}
    for i, c in enumerate(AGENT_CLASSES):
        r = rows[cls_of == i]
        pos[c], vel[c], lag[c] = r[:, 0:2], r[:, 2:4], r[:, 4]
    return AgentStates(pos, vel, lag)


def _timesteps(states: list[Any]) -> np.ndarray:
    """``[S]`` float ``int(state.timestep)`` of av2 ``ObjectState`` objects, in one pass."""
    try:
        return np.fromiter(map(_TIMESTEP, states), dtype=np.int64, count=len(states)).astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        return np.asarray([int(s.timestep) for s in states], dtype=np.float64)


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
