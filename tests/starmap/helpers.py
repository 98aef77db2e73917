"""Test trajectories that visit the interesting parts of a scene."""

from __future__ import annotations

import numpy as np


def probe_trajectories(
    starts: np.ndarray, seed: int, steps: int = 10, dt: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """``[K, T, 2]`` gently turning trajectories from ``starts [K, 2]`` and their ``[K, 2, 2]`` histories.

    Speeds span 0 (standing) to ~15 m/s so every relation, including the zero-velocity
    cases of follows/faces, is exercised.
    """
    rng = np.random.default_rng(seed)
    k = len(starts)
    speed = rng.uniform(0.0, 15.0, k)
    speed[0] = 0.0  # one standing agent
    heading = rng.uniform(-np.pi, np.pi, k)
    turn = rng.uniform(-0.5, 0.5, k)  # rad/s
    pos = np.zeros((k, steps + 2, 2))
    pos[:, 0] = starts
    for j in range(1, steps + 2):
        h = heading + turn * j * dt
        pos[:, j] = pos[:, j - 1] + dt * speed[:, None] * np.stack([np.cos(h), np.sin(h)], axis=1)
    return pos[:, 2:], pos[:, :2]
