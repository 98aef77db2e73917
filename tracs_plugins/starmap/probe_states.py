"""The M states a probe asks about: positions, extrapolated next positions, headings, look-ahead ends.

Computed once per query and shared by every feature type's and agent class's probe
(:mod:`.map_probe`, :mod:`.agent_probe`), each attribute on first use.
"""

from __future__ import annotations

import numpy as np

from . import compiled, kernels
from ._lazy import lazy
from .config import StarMapConfig


class _States:
    """M states: positions, next positions, look-ahead ends, unit headings, moving flags."""

    def __init__(
        self, x: np.ndarray, velocity: np.ndarray, moving: np.ndarray, config: StarMapConfig
    ) -> None:
        self.x = x
        self.velocity = velocity
        self.next = x + config.dt * velocity
        self.moving = moving
        self._faces_range = config.faces_range

    @lazy
    def heading(self) -> np.ndarray:
        """``[M, 2]`` unit direction of motion (0 when not moving)."""
        v = self.velocity
        speed = np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=True))  # np.linalg.norm's operations
        return np.where(self.moving[:, None], v / np.where(speed > 0, speed, 1.0), 0.0)

    @lazy
    def ray_end(self) -> np.ndarray:
        """``[M, 2]`` end of the look-ahead ray of ``faces``."""
        return self.x + self._faces_range * self.heading

    @lazy
    def ball_x(self) -> tuple[np.ndarray, float]:
        return kernels.ball(self.x)

    @lazy
    def ball_next(self) -> tuple[np.ndarray, float]:
        return kernels.ball(self.next)

    @lazy
    def box(self) -> tuple[list[float], list[float]]:
        """Bounding box of the positions and next positions: ``[xmin, ymin]``, ``[xmax, ymax]``."""
        x0, y0, x1, y1 = compiled.box_of_two(self.x, self.next)
        return [x0, y0], [x1, y1]
