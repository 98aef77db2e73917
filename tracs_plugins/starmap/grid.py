"""A grid of free states over a scene, for pictures of relations and compliance landscapes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .features import SceneFeatures
from .kinematics import KMH_PER_MS

__all__ = ["Grid", "grid_states"]


@dataclass
class Grid:
    """``ny x nx`` states; ``positions``/``velocities`` are ``[M, 1, 2]`` (M = ny * nx, one step each)."""

    xs: np.ndarray
    ys: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.ys), len(self.xs)

    def image(self, values: np.ndarray) -> np.ndarray:
        """``[M, 1]`` (or ``[M]``) values as a ``[ny, nx]`` image."""
        return np.asarray(values).reshape(self.shape)


def grid_states(
    features: SceneFeatures,
    center: np.ndarray,
    extent: float,
    resolution: float,
    speed_kmh: float,
    heading_deg: float | None = None,
) -> Grid:
    """States on a square grid of half-width ``extent`` (m) around ``center``.

    Every state moves at ``speed_kmh``; its heading is ``heading_deg`` (0 = +x, counter-
    clockwise) or, when None, the direction of the nearest lane centerline, so ``follows``
    and the transitional relations show what an agent travelling with the traffic sees.
    """
    if not (extent > 0 and resolution > 0):
        raise ValueError(f"Expected positive `extent` and `resolution` but got {extent}, {resolution}")
    n = int(np.ceil(2 * extent / resolution)) + 1
    if n * n > 400_000:
        raise ValueError(f"a {n} x {n} grid is too large; raise `resolution` or lower `extent`")
    xs = center[0] + np.linspace(-extent, extent, n)
    ys = center[1] + np.linspace(-extent, extent, n)
    gx, gy = np.meshgrid(xs, ys)
    pos = np.stack([gx.ravel(), gy.ravel()], axis=1)
    if heading_deg is not None:
        a = np.deg2rad(heading_deg)
        direction = np.tile([np.cos(a), np.sin(a)], (len(pos), 1))
    else:
        segs = features.map_features["drivable_area"].directions  # every lane centerline
        direction = np.tile([1.0, 0.0], (len(pos), 1))
        if len(segs):
            t = kernels.nearest_tangent(pos, np.zeros((1, 2)), segs)[:, 0]
            ok = np.linalg.norm(t, axis=1) > 0
            direction[ok] = t[ok]
    vel = direction * (speed_kmh / KMH_PER_MS)
    return Grid(xs, ys, pos[:, None, :], vel[:, None, :])
