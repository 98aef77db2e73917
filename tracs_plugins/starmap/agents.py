"""Other agents as moving features: their positions at each future step, with uncertainty.

By default each agent is extrapolated at constant velocity from its last observed state
(the AV2 velocity of that state); its position std grows linearly with the horizon. When
a backbone's :class:`~tracs_plugins.contracts.OtherAgentsForecast` is given, its
positions replace the extrapolation (same std model, counted from the last history step).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracs_plugins.vocabulary import AGENT_CLASSES, AV2_OBJECT_TYPE_TO_CLASS

from .config import StarMapConfig
from .errors import StarMapError

__all__ = ["AgentStates", "AgentSet", "agent_states_from_scene", "agent_states_from_forecast"]

log = logging.getLogger(__name__)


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
        p0 = self.last_position.get(cls, np.zeros((0, 2)))
        v0 = self.last_velocity.get(cls, np.zeros((0, 2)))
        lag = self.lag_steps.get(cls, np.zeros(0))[:, None] * config.dt  # [A, 1]
        h = horizon + lag  # [A, T]
        pos = p0[:, None, :] + v0[:, None, :] * h[..., None]
        vel = np.broadcast_to(v0[:, None, :], pos.shape).copy()
        valid = np.ones(pos.shape[:2], dtype=bool)
        std = config.agent_std + config.agent_std_growth * h
        return AgentSet(pos, vel, valid, std, radius)


def agent_states_from_scene(scene: Any, config: StarMapConfig) -> AgentStates:
    """Last observed state of every non-focal agent of a known class, from the history only."""
    h_last = scene.num_history_steps - 1
    focal_id = scene.scenario.focal_track_id
    pos: dict[str, list] = {c: [] for c in AGENT_CLASSES}
    vel: dict[str, list] = {c: [] for c in AGENT_CLASSES}
    lag: dict[str, list] = {c: [] for c in AGENT_CLASSES}
    for track in scene.scenario.tracks:
        if track.track_id == focal_id:
            continue
        cls = AV2_OBJECT_TYPE_TO_CLASS.get(track.object_type.value)
        if cls is None:
            continue
        observed = [s for s in track.object_states if int(s.timestep) <= h_last]
        if not observed:
            continue  # appears only in the future: never read ground truth
        last = max(observed, key=lambda s: int(s.timestep))
        p = np.asarray(last.position, dtype=np.float64)[:2]
        v = np.asarray(last.velocity, dtype=np.float64)[:2]
        age = h_last - int(last.timestep)
        if age > config.agent_max_staleness_steps or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            continue
        pos[cls].append(p)
        vel[cls].append(v)
        lag[cls].append(age)
    return AgentStates(
        {c: np.asarray(pos[c], dtype=np.float64).reshape(-1, 2) for c in AGENT_CLASSES},
        {c: np.asarray(vel[c], dtype=np.float64).reshape(-1, 2) for c in AGENT_CLASSES},
        {c: np.asarray(lag[c], dtype=np.float64).reshape(-1) for c in AGENT_CLASSES},
    )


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
