"""Kinematics of candidate states from the trajectory joined to the observed history.

State t's velocity is the backward difference ``(x_t - x_{t-1}) / dt`` with ``x_{-1}`` the
last observed position, so the first predicted state already has a defined speed; the
transition into the next state is then extrapolated as ``x' = x + dt * x_dot``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["Kinematics", "kinematics", "KMH_PER_MS"]

log = logging.getLogger(__name__)

KMH_PER_MS = 3.6


@dataclass
class Kinematics:
    """Per state ``[K, T]`` (velocity ``[K, T, 2]``).

    Attributes:
        velocity: m/s, backward difference.
        speed: km/h.
        acceleration: (km/h)/s, signed change of speed (negative = braking).
        yaw_rate: rad/s, absolute change of the velocity heading; 0 where either of the two
            velocities is slower than ``heading_min_speed`` (heading undefined).
        moving: bool, the state's speed is at least ``heading_min_speed``.
    """

    velocity: np.ndarray
    speed: np.ndarray
    acceleration: np.ndarray
    yaw_rate: np.ndarray
    moving: np.ndarray


def _prefix(traj: np.ndarray, history: np.ndarray | None) -> np.ndarray:
    """``[K, 2, 2]`` (or ``[2, 2]``, the same for every mode) the two states before ``traj[:, 0]``:
    last two observed, else extrapolated."""
    n = 0 if history is None else len(history)
    if n >= 2 and np.logical_and.reduce(np.isfinite(history[-2:]), axis=None):
        return history[-2:]
    k = traj.shape[0]
    first = traj[:, 0]
    h1 = history[-1] if n >= 1 else np.full(2, np.nan)
    ok1 = bool(np.isfinite(h1).all())
    second = traj[:, 1] if traj.shape[1] > 1 else traj[:, 0]
    x1 = (
        np.broadcast_to(h1, (k, 2)) if ok1 else 2 * first - second
    )  # constant-velocity extrapolation backwards
    x2 = 2 * x1 - first
    log.debug("focal history lacks its last two observations; extrapolating the trajectory backwards")
    return np.stack([x2, x1], axis=1)


def kinematics(
    trajectories: np.ndarray, history: np.ndarray | None, dt: float, heading_min_speed: float
) -> Kinematics:
    """Speed, acceleration and |yaw rate| of ``trajectories [K, T, 2]`` after ``history [H, 2]``."""
    k, t = trajectories.shape[:2]
    full = np.empty((k, t + 2, 2))  # [K, T+2, 2]: the two states before, then the trajectory
    full[:, :2] = _prefix(trajectories, history)
    full[:, 2:] = trajectories
    vel = (full[:, 1:] - full[:, :-1]) / dt  # [K, T+1, 2], np.diff's operation
    sq = vel * vel
    speed_ms = np.sqrt(sq[..., 0] + sq[..., 1])  # np.linalg.norm(vel, axis=-1)'s own operations
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    turn = np.abs((heading[:, 1:] - heading[:, :-1] + np.pi) % (2 * np.pi) - np.pi) / dt
    defined = (speed_ms[:, 1:] >= heading_min_speed) & (speed_ms[:, :-1] >= heading_min_speed)
    return Kinematics(
        velocity=vel[:, 1:],
        speed=speed_ms[:, 1:] * KMH_PER_MS,
        acceleration=(speed_ms[:, 1:] - speed_ms[:, :-1]) * KMH_PER_MS / dt,
        yaw_rate=np.where(defined, turn, 0.0),
        moving=speed_ms[:, 1:] >= heading_min_speed,
    )
